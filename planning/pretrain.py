"""Behaviour cloning of the passage policy from optimised demonstrations (before PPO).

``pretrain(policy, cfg, env_config)``:

1. the nominal demo: :func:`planning.demos.optimise_path` from home to the goal
   configuration of the region's centre (the attach site);
2. one demo per training target (``cfg.targets``, drawn with ``cfg.seed`` from the
   documented region): the nominal via points with that target's goal configuration as
   the last one (one passage for all, so that the labels agree between neighbouring
   targets); a target whose last leg misses 80 % of ``cfg.clearance_m`` is skipped;
3. ``cfg.rounds`` rounds of data: the copies of :class:`planning.env.PassageCore` step
   with a mix of the expert's and the learner's actions (round 0: the expert's with
   noise), every visited state labelled with :class:`planning.demos.TrackingExpert`'s
   action (DAgger); a copy stops recording when it collides or succeeds;
4. after each round the actor's mean is fitted to all labels so far (mean squared error)
   and rolled out deterministically on 64 held-out targets; the round that reached 0.10 m
   of its targets (the final approach's hand-over) most often is kept.

The learner's log-std is then set to ``cfg.log_std`` so that PPO starts from the clone
with little exploration noise. Returns the figures of each round for the training record.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from manway.planning import passage as ps
from manway.planning.demos import DemoPath, TrackingExpert, densify, optimise_path, score_path
from manway.planning.env import EnvConfig, PassageCore
from manway.twin.errors import PlanningError


@dataclass(frozen=True)
class DemoConfig:
    """Settings of the demonstration phase (see the module docstring)."""

    targets: int = 64  # training targets with a demo each
    clearance_m: float = 0.025  # demanded of every demo point (env margin 15 mm, verify 10 mm)
    max_frames: float = 240.0  # demo length at 1.19 deg/frame (episodes last 300)
    n_vias: int = 4
    generations: int = 400
    rounds: int = 3
    expert_noise: float = 0.1  # round 0: Gaussian noise on the expert's action [1.19 deg]
    beta_decay: float = 0.5  # share of expert actions in round r: beta_decay ** r
    fit_steps: int = 4000  # gradient steps (batches of 1024) after each round
    learning_rate: float = 1e-3
    log_std: float = -3.5  # sigma 0.03 x 1.19 deg: the passage leaves ~10 mm of slack
    seed: int = 11


def make_demos(cfg: DemoConfig, env_cfg: EnvConfig, log=print) -> tuple[np.ndarray, list[np.ndarray], DemoPath]:
    """Targets (T, 3) [m] in C and their dense demo paths (each (M, 6) [rad], steps of at
    most one frame), plus the nominal demo."""
    scene = ps.PassageScene.nominal()
    checker = scene.checker(0.0, holding=True)
    q_nom = ps.goal_configuration(scene, checker, ps.TARGET_SITE_C)
    t0 = time.time()
    nominal = optimise_path(checker, ps.HOME_Q, q_nom, n_vias=cfg.n_vias, clearance_m=cfg.clearance_m,
                            max_frames=cfg.max_frames, max_step_rad=env_cfg.max_step_rad,
                            generations=cfg.generations, seed=cfg.seed)
    log(f"nominal demo: clearance {nominal.min_clearance_m * 1000:.1f} mm, {nominal.frames:.0f} frames, "
        f"{time.time() - t0:.0f} s")
    if not nominal.ok(cfg.clearance_m * 0.8, cfg.max_frames * 1.05):
        raise PlanningError(f"no nominal demo with {cfg.clearance_m * 800:.0f} mm clearance in "
                            f"{cfg.max_frames:.0f} frames (best {nominal.min_clearance_m * 1000:.1f} mm, "
                            f"{nominal.frames:.0f} frames)")
    rng = np.random.default_rng(cfg.seed)
    targets, paths, skipped = [], [], 0
    inner = nominal.vias[1:-1]
    while len(targets) < cfg.targets:
        p = ps.sample_targets(rng, 1)[0]
        try:
            qg = ps.goal_configuration(scene, checker, p, seeds=np.vstack([q_nom, ps.GOAL_SEED_Q]))
        except PlanningError:
            skipped += 1
            continue
        # the same passage for every target (consistent labels); only the last leg differs
        vias = np.vstack([ps.HOME_Q, inner, qg])
        _, demo = score_path(checker, vias, cfg.clearance_m, cfg.max_frames, env_cfg.max_step_rad)
        if not demo.ok(cfg.clearance_m * 0.8, cfg.max_frames * 1.05):
            skipped += 1
            continue
        targets.append(p)
        paths.append(densify(demo.vias, env_cfg.max_step_rad))
    log(f"{len(targets)} target demos ({skipped} targets skipped: no clear last leg), {time.time() - t0:.0f} s")
    return np.array(targets), paths, nominal


def _collect(core: PassageCore, expert: TrackingExpert, targets: np.ndarray, learner, beta: float,
             noise: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict]:
    n = core.n
    core.reset_idx(np.arange(n), targets)
    expert.reset(np.arange(n))
    live = np.ones(n, bool)
    succ, coll = np.zeros(n, bool), np.zeros(n, bool)
    obs_l, act_l = [], []
    for _ in range(core.cfg.max_steps):
        obs = core.observe()
        label = expert.act(core.q)
        obs_l.append(obs[live])
        act_l.append(label[live])
        a = label + noise * rng.standard_normal(label.shape) if learner is None else learner(obs)
        if learner is not None and beta > 0:
            use_expert = rng.random(n) < beta
            a[use_expert] = label[use_expert]
        _, term, _, info = core.step(np.clip(a, -1.0, 1.0), with_reward=False)
        succ |= live & info["success"]
        coll |= live & info["collided"]
        live &= ~term
        if not live.any():
            break
    stats = {"success_rate": float(succ.mean()), "collision_rate": float(coll.mean())}
    return np.concatenate(obs_l), np.concatenate(act_l), stats


def fit_actor(policy, obs: np.ndarray, act: np.ndarray, steps: int, lr: float, rng: np.random.Generator,
              batch: int = 1024) -> float:
    """Fit the actor's mean to the labelled actions ``act`` (n, 6) at ``obs`` (n, d) by mean
    squared error (Adam, cosine schedule, ``steps`` minibatches of ``batch``), warm-started
    from the policy's weights; the mean loss of the last 100 steps. Shared by the clone
    (here) and DAgger (:mod:`planning.dagger`)."""
    import torch

    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    opt = torch.optim.Adam(params, lr=lr)
    x, y = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(act, dtype=torch.float32)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    losses = []
    for _ in range(steps):
        b = torch.as_tensor(rng.integers(0, len(x), batch))
        mean = policy.action_net(policy.mlp_extractor.forward_actor(x[b]))
        loss = torch.mean((mean - y[b]) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
    return float(np.mean(losses[-100:]))


def evaluate_clone(learner, targets: np.ndarray, env_cfg: EnvConfig) -> dict:
    """Deterministic rollouts of ``learner`` (obs -> actions) from home to ``targets``:
    success, collision rates and the mean closest approach [m]."""
    core = PassageCore(len(targets), env_cfg)
    core.reset_idx(np.arange(len(targets)), targets)
    done = np.zeros(len(targets), bool)
    coll = np.zeros(len(targets), bool)
    succ = np.zeros(len(targets), bool)
    best = np.full(len(targets), np.inf)
    for _ in range(env_cfg.max_steps):
        _, term, _, info = core.step(np.clip(learner(core.observe()), -1.0, 1.0), with_reward=False)
        live = ~done
        coll |= live & info["collided"]
        succ |= live & info["success"]
        best = np.where(live & ~info["collided"], np.minimum(best, info["distance_m"]), best)
        done |= term
        if done.all():
            break
    return {"success_rate": float(succ.mean()), "collision_rate": float(coll.mean()),
            "mean_closest_m": float(np.mean(best)), "reached_10cm": float(np.mean(best < 0.10))}


def score(ev: dict) -> tuple[float, float]:
    """How good a rollout evaluation is for the planner, which hands over to the final
    approach within 0.10 m: the share that got there before any collision, then the share
    within 10 mm."""
    return ev["reached_10cm"], ev["success_rate"]


def pretrain(policy, cfg: DemoConfig, env_cfg: EnvConfig, log=print) -> dict:
    """Clone the demos into ``policy`` (an SB3 ``ActorCriticPolicy``); see the module
    docstring. Returns the record: demo figures and each round's data size, loss and
    held-out rollout figures."""
    import torch

    from manway.planning.ppo_planner import NumpyActor

    t0 = time.time()
    targets, paths, nominal = make_demos(cfg, env_cfg, log)
    rng = np.random.default_rng(cfg.seed)
    core = PassageCore(len(targets), env_cfg, seed=cfg.seed)
    held_out = ps.sample_targets(np.random.default_rng(cfg.seed + 1), 64)
    obs_all, act_all, rounds = [], [], []
    best = (None, (-1.0, -1.0), -1)
    for r in range(cfg.rounds):
        expert = TrackingExpert(paths, env_cfg.max_step_rad)
        learner = None if r == 0 else NumpyActor(policy)
        obs, act, stats = _collect(core, expert, targets, learner, cfg.beta_decay ** r, cfg.expert_noise, rng)
        obs_all.append(obs)
        act_all.append(act)
        loss = fit_actor(policy, np.concatenate(obs_all), np.concatenate(act_all), cfg.fit_steps,
                    cfg.learning_rate, rng)
        ev = evaluate_clone(NumpyActor(policy), held_out, env_cfg)
        rounds.append({"round": r, "samples": int(sum(len(o) for o in obs_all)), "loss": loss,
                       "collect": stats, "held_out": ev, "wall_s": round(time.time() - t0, 1)})
        log(f"round {r}: {rounds[-1]['samples']} samples, loss {loss:.4f}, held-out {ev}")
        if score(ev) > best[1]:
            best = ({k: v.clone() for k, v in policy.state_dict().items()}, score(ev), r)
    policy.load_state_dict(best[0])  # the round that did best on the held-out targets
    log(f"kept round {best[2]}")
    with torch.no_grad():
        policy.log_std.fill_(cfg.log_std)
    return {"nominal_demo": {"vias_rad": np.round(nominal.vias, 5).tolist(),
                             "min_clearance_m": nominal.min_clearance_m, "frames": nominal.frames},
            "demo_targets": len(targets), "rounds": rounds, "kept_round": best[2],
            "wall_s": round(time.time() - t0, 1)}
