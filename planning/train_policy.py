"""PPO training of the passage policy (stable-baselines3) at the paper's Table 1 settings.

``manway train policy [--no-waypoint] [--demos | --finetune --resume NAME] [--minutes M]
[--steps N] [--name NAME]`` trains on
the batched :class:`planning.vec_env.ManwayVecEnv`, shows a progress bar on stderr, logs
one CSV row per rollout (``planning/policies/<name>_log.csv``: steps, wall time, mean
episode return, success / collision / waypoint rates, mean final distance) and saves the
policy small (``<name>.pt``, the actor-critic weights only) beside ``<name>.json`` (every
setting, the command, the training time and the last rollout's figures).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from manway.planning import passage as ps
from manway.planning.env import EnvConfig
from manway.planning.pretrain import DemoConfig
from manway.planning.reward import RewardWeights

POLICY_DIR = Path(__file__).resolve().parent / "policies"


@dataclass(frozen=True)
class TrainConfig:
    """PPO settings; defaults are Table 1 (8 epochs, 8 mini-batches, lr 1e-3, 3 hidden
    layers, gamma 0.99, GAE lambda 0.85, clip 0.2, 200 steps/episode, 512 agents)."""

    num_envs: int = 512
    n_steps: int = 32  # rollout length per agent: 512 x 32 = 16,384 frames per update
    n_epochs: int = 8
    n_minibatches: int = 8
    learning_rate: float = 1e-3
    hidden: tuple[int, ...] = (128, 64, 64)  # Table 1 gives the depth only; narrow for speed on 2 CPU cores
    gamma: float = 0.99
    gae_lambda: float = 0.85
    clip_range: float = 0.2
    ent_coef: float = 0.0
    target_kl: float | None = None  # stop an update's epochs early past this KL (SB3); the paper has none
    total_steps: int = 20_000_000
    max_minutes: float = 12.0
    seed: int = 1
    resume_from: str | None = None  # start from a saved policy's weights (a second reward phase)
    demos: DemoConfig | None = None  # clone optimised demonstrations first (planning/pretrain.py)
    critic_warmup_steps: int = 0  # frames of PPO that fit the value function only (actor frozen)
    eval_every: int = 4  # rollouts between deterministic evaluations on 64 held-out targets
    keep_best: bool = False  # save the evaluated weights that did best, not the last ones
    normalize_reward: bool = False  # SB3 VecNormalize on the reward only (returns of ~-400 swamp the critic)
    learn_log_std: bool = True  # False: the action noise stays where it starts (the clone's)
    action_noise: float | None = None  # set the action noise sigma (units of 1.19 deg) before PPO; None: keep
    start_pool_from: str | None = None  # a saved policy whose rollouts give start states (reverse curriculum)
    start_pool_p: float = 0.5  # the share of episodes started from the pool, not home
    env: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        if self.action_noise is not None and not (np.isfinite(self.action_noise) and self.action_noise > 0):
            from manway.twin.errors import InvalidInputError

            raise InvalidInputError(f"action_noise must be a positive sigma (units of 1.19 deg), "
                                    f"got {self.action_noise}")


def _make_model(cfg: TrainConfig, venv):
    import torch
    from stable_baselines3 import PPO

    batch = cfg.num_envs * cfg.n_steps // cfg.n_minibatches
    arch = list(cfg.hidden)
    return PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps, batch_size=batch,
               n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
               ent_coef=cfg.ent_coef, target_kl=cfg.target_kl, seed=cfg.seed, device="cpu", verbose=0,
               policy_kwargs=dict(net_arch=dict(pi=arch, vf=arch), activation_fn=torch.nn.ELU))


def train(cfg: TrainConfig, name: str, out_dir: Path = POLICY_DIR, command: str = "",
          figure: Path | str | None = None) -> dict:
    """Train, save ``<name>.pt`` / ``.json`` / ``_log.csv`` under ``out_dir``; return the
    summary. With ``figure``, draw every training log's reward curves there (PNG)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    from manway.planning.vec_env import ManwayVecEnv

    torch.set_num_threads(1)
    out_dir.mkdir(parents=True, exist_ok=True)
    venv = ManwayVecEnv(cfg.num_envs, cfg.env, seed=cfg.seed)
    if cfg.start_pool_from:
        from manway.planning.env import PassageCore, record_states
        from manway.planning.ppo_planner import NumpyActor

        donor, _ = load_policy(cfg.start_pool_from, out_dir)
        rng = np.random.default_rng(cfg.seed + 700)
        pool = record_states(NumpyActor(donor), PassageCore(512, cfg.env, seed=cfg.seed + 700),
                             ps.sample_targets(rng, 512), 0.05, rng)
        venv.core.set_start_pool(pool, cfg.start_pool_p)
        print(f"start pool: {len(pool['q'])} states from {cfg.start_pool_from}", file=sys.stderr)
    if cfg.normalize_reward:
        from stable_baselines3.common.vec_env import VecNormalize

        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg.gamma)
    model = _make_model(cfg, venv)
    if cfg.resume_from:
        from stable_baselines3.common.policies import ActorCriticPolicy

        start = ActorCriticPolicy.load(str(out_dir / f"{cfg.resume_from}.pt"), device="cpu")
        model.policy.load_state_dict(start.state_dict())
    pretrain_record = None
    if cfg.demos is not None:
        from manway.planning.pretrain import pretrain

        pretrain_record = pretrain(model.policy, cfg.demos, cfg.env, log=lambda m: print(m, file=sys.stderr))
        model.policy.save(str(out_dir / f"{name}_clone.pt"))  # the clone before PPO, for comparison
        clone_meta = {"name": f"{name}_clone", "command": command, "train_config": _jsonable(asdict(cfg)),
                      "trained_steps": 0, "base_pose_c": list(ps.BASE_POSE_C), "collision_model": COLLISION_MODEL,
                      "pretrain": pretrain_record, "kept": "the clone, before PPO"}
        (out_dir / f"{name}_clone.json").write_text(json.dumps(clone_meta, indent=2) + "\n")
    if cfg.action_noise is not None:
        with torch.no_grad():
            model.policy.log_std.fill_(float(np.log(cfg.action_noise)))
    actor = [*model.policy.mlp_extractor.policy_net.parameters(), *model.policy.action_net.parameters()]
    if cfg.learn_log_std:
        actor.append(model.policy.log_std)
    else:
        model.policy.log_std.requires_grad_(False)
    for p in actor:  # frozen parameters get no gradient, so Adam leaves them as they are
        p.requires_grad_(cfg.critic_warmup_steps <= 0)
    log_path = out_dir / f"{name}_log.csv"
    t0 = time.time()
    rows: list[dict] = []
    from manway.planning.ppo_planner import NumpyActor
    from manway.planning.pretrain import evaluate_clone, score

    eval_targets = ps.sample_targets(np.random.default_rng(cfg.seed + 500), 64)  # apart from the bench's
    evals: list[dict] = []
    best: dict = {"score": (-1.0, -1.0), "state": None, "steps": 0}

    class Logger(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=cfg.total_steps, unit="step", file=sys.stderr, mininterval=5.0)
            self.eps: list[dict] = []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.eps.append(info)
            self.bar.update(cfg.num_envs)
            return (time.time() - t0) / 60 < cfg.max_minutes

        def _on_rollout_end(self) -> None:
            if self.num_timesteps >= cfg.critic_warmup_steps:
                for p in actor:
                    p.requires_grad_(True)
            self.n_roll = getattr(self, "n_roll", 0) + 1
            if self.n_roll % cfg.eval_every == 0:
                ev = evaluate_clone(NumpyActor(self.model.policy), eval_targets, cfg.env)
                evals.append({"steps": self.num_timesteps, **ev})
                if score(ev) > best["score"]:
                    best.update(score=score(ev), steps=self.num_timesteps,
                                state={k: v.clone() for k, v in self.model.policy.state_dict().items()})
            eps, self.eps = self.eps, []
            if not eps:
                return
            row = {"steps": self.num_timesteps, "wall_s": round(time.time() - t0, 1), "episodes": len(eps),
                   "mean_return": float(np.mean([e["episode"]["r"] for e in eps])),
                   "success_rate": float(np.mean([e["success"] for e in eps])),
                   "collision_rate": float(np.mean([e["collided"] for e in eps])),
                   "waypoint_rate": float(np.mean([e["passed"] for e in eps])),
                   "mean_final_distance_m": float(np.mean([e["distance_m"] for e in eps])),
                   "mean_length": float(np.mean([e["episode"]["l"] for e in eps]))}
            rows.append(row)
            self.bar.set_postfix(R=f"{row['mean_return']:.0f}", succ=f"{row['success_rate']:.2f}",
                                 col=f"{row['collision_rate']:.2f}", wp=f"{row['waypoint_rate']:.2f}",
                                 d=f"{row['mean_final_distance_m']:.3f}", best10=f"{best['score'][0]:.2f}")
            with open(log_path, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(row))
                w.writeheader()
                w.writerows(rows)

        def _on_training_end(self) -> None:
            self.bar.close()

    model.learn(total_timesteps=cfg.total_steps, callback=Logger())
    wall = time.time() - t0
    if cfg.keep_best and best["state"] is not None:
        model.policy.load_state_dict(best["state"])
    model.policy.save(str(out_dir / f"{name}.pt"))
    summary = {"name": name, "command": command, "train_config": _jsonable(asdict(cfg)),
               "trained_steps": int(model.num_timesteps), "training_wall_s": round(wall, 1),
               "steps_per_s": round(model.num_timesteps / wall, 1),
               "machine": "2-core shared CPU box, torch.set_num_threads(1)",
               "base_pose_c": list(ps.BASE_POSE_C), "collision_model": COLLISION_MODEL,
               "pretrain": pretrain_record, "evaluations": evals,
               "kept": {"steps": best["steps"], "reached_10cm": best["score"][0], "success_rate": best["score"][1]}
               if cfg.keep_best else "last",
               "last_rollout": rows[-1] if rows else None}
    (out_dir / f"{name}.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figure is not None:
        from manway.planning.figures import reward_curves

        reward_curves(training_logs(out_dir), Path(figure))
    return summary


def training_logs(out_dir: Path = POLICY_DIR) -> dict[str, tuple[Path, int]]:
    """Every training log under ``out_dir`` with its frame offset (a resumed run starts
    where the run it resumed ended)."""
    out = {}
    for p in sorted(out_dir.glob("*_log.csv")):
        name = p.stem.removesuffix("_log")
        offset, meta = 0, out_dir / f"{name}.json"
        while meta.exists():
            parent = json.loads(meta.read_text())["train_config"].get("resume_from")
            if not parent or not (out_dir / f"{parent}.json").exists():
                break
            meta = out_dir / f"{parent}.json"
            offset += json.loads(meta.read_text())["trained_steps"]
        out[name] = (p, offset)
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    return x


def load_settings(name: str, out_dir: Path = POLICY_DIR) -> dict:
    return json.loads((out_dir / f"{name}.json").read_text())


# Version of the collision query a policy was trained against. 2: the held dam is seen
# wherever it reaches (version 1 saw it only inside the gripper's own bounding volume, so
# policies trained then carry the dam through the man-way's rim). 3: the margin holds on
# every pair (version 2 grew the geom margins but not the bodies', so MuJoCo's midphase
# dropped pairs apart within the margin, e.g. the held dam over the seat plate), and the
# held dam meets the seat plate at a margin of its own (0). Policies of version 2 still
# load: what they plan is verified against the current query like every path.
COLLISION_MODEL = 3
ACCEPTED_COLLISION_MODELS = (2, 3)


def check_collision_model(name: str, meta: dict) -> None:
    """Raise StateError unless the policy was trained against an accepted collision query."""
    from manway.twin.errors import StateError

    got = meta.get("collision_model", 1)
    if got not in ACCEPTED_COLLISION_MODELS:
        raise StateError(f"the policy {name!r} was trained against collision model {got}, in which the held "
                         f"dam was invisible beyond the gripper (its paths carry the dam into the man-way's "
                         f"rim); retrain it against model {COLLISION_MODEL} (manway train policy)")


def check_base_pose(name: str, meta: dict, base_pose_c=ps.BASE_POSE_C) -> None:
    """Raise StateError unless the policy record ``meta`` was trained with the base at
    ``base_pose_c`` (default :data:`planning.passage.BASE_POSE_C`; a site's policy: its
    b_opt) within 1 mm and 0.01 deg: a policy only serves the base pose it was trained at."""
    from manway.twin.errors import StateError

    bp = meta.get("base_pose_c")
    want = np.asarray(base_pose_c, float)
    if bp is None or len(bp) != 3 or np.any(np.abs(np.asarray(bp, float) - want) > [1e-3, 1e-3, np.deg2rad(0.01)]):
        raise StateError(f"the policy {name!r} was trained with the base at {bp} (C), not at "
                         f"BASE_POSE_C {np.round(want, 4).tolist()}; retrain it (manway train policy)")


class _NoOptimizer:
    """What a loaded policy has for an optimizer: nothing to step (a policy to train is
    built by :func:`_make_model`, with its own)."""

    def __init__(self, params, **_kw) -> None:
        self.param_groups: list = []


def load_policy(name: str, out_dir: Path = POLICY_DIR, base_pose_c=ps.BASE_POSE_C):
    """The saved actor-critic (stable-baselines3 ``ActorCriticPolicy``) and its env config
    (``base_pose_c``: the base pose it must have been trained at)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    from manway.twin.errors import NotFoundError

    path = out_dir / f"{name}.pt"
    if not path.exists():
        have = sorted(p.stem for p in out_dir.glob("*.pt"))
        raise NotFoundError(f"no policy {name!r} in {out_dir}; have {have}")
    torch.set_num_threads(1)
    # as ActorCriticPolicy.load, without building the optimizer: inference has none, and
    # torch's optimizers import torch._dynamo on first use, ~1.5 s of a console's 5 s start
    saved = torch.load(str(path), map_location="cpu", weights_only=False)
    data = saved["data"]
    policy = ActorCriticPolicy(**{**data, "optimizer_class": _NoOptimizer})
    policy.optimizer_class = data.get("optimizer_class", torch.optim.Adam)  # a save() records the trained one
    policy.load_state_dict(saved["state_dict"])
    policy.set_training_mode(False)
    meta = load_settings(name, out_dir)
    check_base_pose(name, meta, base_pose_c)
    check_collision_model(name, meta)
    s = meta["train_config"]["env"]
    w = RewardWeights(**s.pop("weights"))
    return policy, EnvConfig(weights=w, **s)


# PPO fine-tuning of a cloned policy (``--demos``, or ``--finetune --resume NAME``), and why
# each setting differs from Table 1 (measured from the clone, 14-16 min runs, README):
# - whole episodes per update (256 agents x 320 frames, not 512 x 32): the agents start
#   together, so a 32-frame rollout holds one 32-frame slice of the passage; each update
#   then fitted that slice alone and the policy drifted to colliding before the man-way
#   within 1-2 M frames (lr 1e-5 and 3e-5 alike); 128 x 320 improved, then degraded after
#   ~2.5 M frames, 256 x 320 held its gain;
# - GAE lambda 1, gamma 0.995: the advantage is the episode's own return, not the critic's
#   guess 6 frames ahead (lambda 0.85), so a seat-plate contact 40 frames later still counts;
# - a success term (w4 = 1000): with the paper's terms alone reaching the target is worth
#   only the 2 x 0.01 m per frame of distance it saves;
# - a collision charged for the frames it cuts short (the collapse to crashing at once);
# - lr 1e-5 and a KL limit of 0.02 with the clone's own action noise kept (sigma 0.03 x
#   1.19 deg): at lr 2e-5 and 5e-5 the policy collapsed; a critic-only warm-up of 0.5 M
#   frames; the weights that did best on 64 held-out targets are kept.
FINETUNE = dict(num_envs=256, n_steps=320, gae_lambda=1.0, gamma=0.995, learning_rate=1e-5, target_kl=0.02,
                critic_warmup_steps=500_000, learn_log_std=False, hidden=(256, 256, 256), keep_best=True)
FINETUNE_SUCCESS_WEIGHT = 1000.0


DAGGER_ENV = dict(max_steps=300, observation="goal", success_angle_deg=ps.SUCCESS_ANGLE_DEG)


def train_dagger_policy(dcfg, name: str = "passage_dagger", out_dir: Path = POLICY_DIR, command: str = "",
                        max_minutes: float | None = None, geometry=None, warm_start: str | None = None,
                        env_overrides: dict | None = None, extra: dict | None = None,
                        budget_minutes: float | None = None) -> dict:
    """The learned passage policy in one run (:mod:`planning.dagger`): saves ``<name>.pt``,
    ``<name>.json`` (settings, command, time, load, every round) and ``<name>_log.csv`` (one
    row per round) under ``out_dir``; returns the summary. ``geometry``: the man-way and seat
    (:class:`planning.passage.PassageGeometry`; None: the testbed's); ``warm_start``: start
    from this committed policy's weights (a file stem under planning/policies/) rather than
    fresh ones; ``extra``: more entries for the record."""
    import os

    import torch

    from manway.planning.dagger import make_policy, train_dagger

    torch.set_num_threads(1)
    out_dir.mkdir(parents=True, exist_ok=True)
    env_cfg = EnvConfig(**{**DAGGER_ENV, **(env_overrides or {})})
    policy = make_policy(env_cfg, dcfg.hidden)
    if warm_start is not None:
        start, _ = load_policy(warm_start)
        policy.load_state_dict(start.state_dict())
    t0, c0, load0 = time.time(), time.process_time(), os.getloadavg()
    rec = train_dagger(policy, dcfg, env_cfg, log=lambda m: print(m, file=sys.stderr, flush=True),
                       max_minutes=max_minutes, geometry=geometry, budget_minutes=budget_minutes)
    wall = time.time() - t0
    policy.save(str(out_dir / f"{name}.pt"))
    rows = [{"round": r["round"], "wall_s": r["wall_s"], "samples": r["samples"], "loss": r["loss"],
             "targets": r["targets"], "collect_collision_rate": r["collect"]["collision_rate"],
             "validation_success_rate": r["validation"]["success_rate"],
             "validation_collision_rate": r["validation"]["collision_rate"],
             "validation_closest_median_m": r["validation"]["closest_m"]["median"]} for r in rec["rounds"]]
    with open(out_dir / f"{name}_log.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = {"name": name, "command": command,
               "train_config": {"env": _jsonable(asdict(env_cfg)), "dagger": _jsonable(asdict(dcfg))},
               "trained_steps": rec["rounds"][-1]["samples"], "training_wall_s": round(wall, 1),
               "training_cpu_s": round(time.process_time() - c0, 1),
               "machine": "2-core shared CPU box, torch.set_num_threads(1)",
               "load_1min_start_end": [round(load0[0], 2), round(os.getloadavg()[0], 2)],
               "base_pose_c": list(ps.BASE_POSE_C if geometry is None else geometry.base_pose_c),
               "collision_model": COLLISION_MODEL, "warm_start": warm_start, **(extra or {}), "dagger": rec}
    if geometry is not None:
        summary["geometry"] = geometry.summary()
    (out_dir / f"{name}.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


# A policy for a site's man-way (issue #25, ``manway train policy --dagger --site FILE``):
# DAgger on that man-way's geometry, warm-started from the committed passage_dagger. Why the
# settings differ from the testbed's run (40 min budget, 5 rounds of 1024 targets, 717 s):
# - warm start: the committed policy already carries the held dam from home through a
#   0.40-0.50 m opening to a seat below and behind it; the site's expert labels (round 0:
#   the expert alone, as from scratch) correct where its geometry differs, so fewer and
#   smaller rounds fit the <= 20 min per nozzle of the issue on the 2-core machine;
# - 512 targets a round, 2000 fit steps (3000 final): half the testbed's, for the budget;
# - 360 frames an episode: a site's passage may be longer than the testbed's ~240 (the
#   goal-relative observation has no time entry, so the committed weights serve any length);
# - the passage margin: 50 mm where the opening is the testbed's 0.45 m or more, else 40 mm
#   (0.42 m: no seed of 2 found a 50 mm passage, 40 mm gave one of 254 frames), 10 mm less
#   again when no seed finds one (never below 30 mm).
SITE_DAGGER = dict(rounds=5, envs=512, fit_steps=2000, final_fit_steps=3000)
SITE_ENV = dict(max_steps=360)
SITE_MINUTES = 15.0  # stop starting rounds past this; the final fit and saving follow (~1-3 min)
# the whole run's budget (the 20 min per nozzle, less ~1 min for the IRM and the
# verification): no round is started that, with the final fit, would end past it. Measured
# without it: two_42cm_thin hot, 4 rounds, round 3 started at 675 s and ended at 1019 s (load
# ~5 on the 2 cores), the final fit after it
SITE_BUDGET_MINUTES = 18.0


def site_passage_margin(diameter_m: float) -> float:
    return 0.05 if diameter_m >= 0.45 - 1e-9 else 0.04


def site_policy_name(manway_id: str) -> str:
    return f"passage_dagger_{manway_id}"


def train_site_policy(site_file: str, manway_id: str | None, out_dir: Path, command: str = "",
                      max_minutes: float = SITE_MINUTES, dagger_overrides: dict | None = None,
                      budget_minutes: float | None = SITE_BUDGET_MINUTES,
                      warm_start: str | None = "passage_dagger", cache_dir: Path | None = None) -> dict:
    """Train the passage policy for ``site_file``'s man-way ``manway_id`` (None: the job's)
    into ``out_dir`` (``passage_dagger_<id>.pt`` / ``.json`` / ``_log.csv``; the site's scene
    under ``out_dir/scenes``); the record names the site's sha256, the man-way, the command,
    the wall and CPU seconds and the geometry. Refuses a folder in the source tree."""
    from manway.planning.dagger import DaggerConfig
    from manway.site_prepare import _site_for, _source_root, passage_geometry
    from manway.twin.errors import InvalidInputError, PlanningError
    from manway.twin.site import load_site

    out_dir = Path(out_dir).expanduser().resolve()
    if out_dir == _source_root() or _source_root() in out_dir.parents:
        raise InvalidInputError(f"--out-dir {out_dir} is inside the source tree {_source_root()}; a site's "
                                "policy goes into its site directory (give a folder elsewhere)")
    site = load_site(site_file)
    mid = site.manway(manway_id).id
    site_m = _site_for(site, mid)
    geometry = passage_geometry(site_m, out_dir / "scenes", cache_dir)
    margin = site_passage_margin(site.manway(mid).diameter_m)
    kw = {**SITE_DAGGER, **(dagger_overrides or {})}
    extra = {"site": {"name": site.name, "file": site.path, "sha256": site.sha256, "manway": mid,
                      "seat": geometry.record["seat"]},
             "warm_start_why": ("the committed policy already passes the held dam through 0.40-0.50 m openings to "
                                "a seat behind the wall; DAgger on the site's expert labels adapts it within the "
                                "issue's 20 min per nozzle (a fresh policy took 717 s for 5 rounds of 1024 on the "
                                "testbed)") if warm_start else None,
             "limits_min": {"no_round_after": max_minutes, "budget": budget_minutes}}
    while True:
        dcfg = DaggerConfig(**{**kw, "passage_margin_m": margin})
        try:
            return train_dagger_policy(dcfg, site_policy_name(mid), out_dir, command, max_minutes, geometry,
                                       warm_start, SITE_ENV, extra, budget_minutes)
        except PlanningError as e:
            if "no passage" not in str(e) or margin <= 0.03 + 1e-9:
                raise
            print(f"{e}; the passage margin {margin * 1000:.0f} mm -> {margin * 1000 - 10:.0f} mm", file=sys.stderr)
            margin = round(margin - 0.01, 3)


def load_site_policy(site, manway_id: str | None, policy_dir: Path):
    """The policy trained for ``site``'s man-way (:func:`train_site_policy`) in ``policy_dir``,
    its env config and its :class:`planning.passage.PassageGeometry`; NotFoundError when there
    is none, StateError when it was trained for another file (sha256) or man-way."""
    from manway.planning import passage as ps
    from manway.twin.errors import NotFoundError, StateError

    mid = site.manway(manway_id).id
    name = site_policy_name(mid)
    policy_dir = Path(policy_dir)
    if not (policy_dir / f"{name}.json").is_file():
        raise NotFoundError(f"no policy {name!r} for man-way {mid!r} in {policy_dir}")
    meta = load_settings(name, policy_dir)
    rec = meta.get("site") or {}
    if rec.get("sha256") != site.sha256 or rec.get("manway") != mid:
        raise StateError(f"the policy {policy_dir / name} was trained for site {rec.get('name')!r} (sha256 "
                         f"{str(rec.get('sha256'))[:12]}) man-way {rec.get('manway')!r}, not {site.name!r} "
                         f"(sha256 {site.sha256[:12]}) man-way {mid!r}: prepare the site again")
    from manway.site_prepare import _site_for

    geometry = ps.PassageGeometry.from_site(_site_for(site, mid), mid, meta["base_pose_c"],
                                            workdir=policy_dir / "scenes")
    policy, cfg = load_policy(name, policy_dir, base_pose_c=geometry.base_pose_c)
    return policy, cfg, geometry


def config_from_args(args) -> TrainConfig:
    from manway.twin.errors import InvalidInputError

    demos, finetune = bool(getattr(args, "demos", False)), bool(getattr(args, "finetune", False))
    if finetune and not getattr(args, "resume", None):
        raise InvalidInputError("--finetune needs --resume NAME: the saved policy to fine-tune")
    # from demonstrations a collision also pays the distance term for the steps it cuts
    # short: with the paper's weights an early crash (-80) is cheaper than a long episode's
    # distance penalty, and fine-tuning the clone collapsed to colliding at once (twice)
    charge = bool(getattr(args, "charge_remaining", False) or demos or finetune)
    bonus = getattr(args, "success_bonus", None)
    if bonus is None:
        bonus = FINETUNE_SUCCESS_WEIGHT if (demos or finetune) else 0.0
    w = RewardWeights(collision_charges_remaining=charge, success=float(bonus))
    kw: dict = {}
    env_kw: dict = {}
    if demos or finetune:
        # the held dam's passage takes ~240 frames of 1.19 deg (the wrist alone turns 175
        # deg), so episodes get 300
        env_kw["max_steps"] = 300
        kw.update(FINETUNE)
    if demos:
        kw["demos"] = DemoConfig()
    # the ablation of the paper's conditions (README): the robot alone in the collision
    # query, another margin, the five fixed targets
    if getattr(args, "robot_alone", False):
        env_kw["holding"] = False
    if getattr(args, "margin", None) is not None:
        env_kw["margin_m"] = float(args.margin)
    if getattr(args, "paper_targets", False):
        env_kw["target_set"] = "paper5"
    env = EnvConfig(use_waypoint=not args.no_waypoint, weights=w, **env_kw)
    if getattr(args, "minutes", None) is not None:
        kw["max_minutes"] = float(args.minutes)
    if getattr(args, "steps", None) is not None:
        kw["total_steps"] = int(args.steps)
    if getattr(args, "lr", None) is not None:
        kw["learning_rate"] = float(args.lr)
    if getattr(args, "seed", None) is not None:
        kw["seed"] = int(args.seed)
    if getattr(args, "resume", None):
        kw["resume_from"] = str(args.resume)
    return TrainConfig(env=env, **kw)
