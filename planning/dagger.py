"""DAgger for the passage policy: a goal-relative learner taught by the path expert.

``train_dagger(cfg)`` (``manway train policy --dagger``):

1. the shared wide-clearance passage (:func:`planning.expert.plan_passage`, windowed
   RRTConnect at 50 mm, shortened);
2. ``cfg.rounds`` rounds, each on ``cfg.envs`` *new* targets drawn from the region (a
   stream of its own, ``cfg.seed``): every target gets its expert path
   (:func:`planning.expert.target_path`); the environment copies
   (:class:`planning.env.PassageCore`, goal-relative observation, 15 mm margin) step with
   the expert's action with probability ``beta_decay ** r`` per frame and the learner's
   otherwise, plus Gaussian noise of a per-episode sigma drawn from [0, ``noise``]; every
   visited state is labelled with the expert's action (:class:`planning.expert.PathExpert`).
   Collection episodes end on a collision or within ``collect_radius_m`` /
   ``collect_angle_deg`` of the target (tighter than success, so that the settling on
   the target is taught as well);
3. after each round the actor's mean is fitted to every label so far (mean squared error,
   warm-started) and the learner alone is rolled out deterministically on
   ``cfg.val_targets`` validation targets (their own seed, never trained on) with the
   success test of the task (10 mm and 3 deg, no collision at 15 mm); the round that
   does best is kept.

Returns the record of every round for the policy's JSON.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from manway.planning import passage as ps
from manway.planning.env import EnvConfig, PassageCore
from manway.planning.expert import PASSAGE_MARGIN_M, PathExpert, plan_passage, target_path
from manway.planning.pretrain import fit_actor
from manway.twin.errors import PlanningError


@dataclass(frozen=True)
class DaggerConfig:
    """Settings of :func:`train_dagger` (see the module docstring)."""

    rounds: int = 5
    envs: int = 1024  # new targets (and episodes) per round
    beta_decay: float = 0.5  # share of expert actions in round r: beta_decay ** r
    noise: float = 0.3  # per-episode action noise sigma drawn from [0, noise] (units of 1.19 deg)
    collect_radius_m: float = 0.002
    collect_angle_deg: float = 0.5
    fit_steps: int = 3000  # gradient steps per round (warm-started)
    final_fit_steps: int = 6000  # after the last round, on all data, from the best weights
    batch: int = 2048
    learning_rate: float = 1e-3
    hidden: tuple[int, ...] = (256, 256, 256)
    val_targets: int = 100
    passage_margin_m: float = PASSAGE_MARGIN_M
    passage_seeds: int = 4
    seed: int = 21


def make_policy(env_cfg: EnvConfig, hidden: tuple[int, ...], log_std: float = -3.5):
    """A fresh SB3 ``ActorCriticPolicy`` (ELU MLP) for ``env_cfg``'s observation."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    from manway.planning.env import action_space, observation_space

    arch = list(hidden)
    return ActorCriticPolicy(observation_space(env_cfg), action_space(), lambda _: 1e-4,
                             net_arch=dict(pi=arch, vf=arch), activation_fn=torch.nn.ELU, log_std_init=log_std)


def rollout_alone(actor, targets: np.ndarray, env_cfg: EnvConfig, geometry: ps.PassageGeometry | None = None
                  ) -> dict:
    """Deterministic rollouts of ``actor`` (obs -> actions) from home to ``targets`` (k, 3)
    [m] on ``env_cfg``'s MDP (on ``geometry``, the testbed's by default): success, collision
    and waypoint-passed rates, and the closest approach [m] (median, max)."""
    core = PassageCore(len(targets), env_cfg, geometry=geometry)
    core.reset_idx(np.arange(len(targets)), targets)
    n = len(targets)
    done, coll, succ = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    best = np.full(n, np.inf)
    for _ in range(env_cfg.max_steps):
        _, term, trunc, info = core.step(np.clip(actor(core.observe()), -1.0, 1.0), with_reward=False)
        live = ~done
        coll |= live & info["collided"]
        succ |= live & info["success"]
        best = np.where(live & ~info["collided"], np.minimum(best, info["distance_m"]), best)
        done |= term | trunc
        if done.all():
            break
    return {"success_rate": float(succ.mean()), "collision_rate": float(coll.mean()),
            "waypoint_rate": float(core.passed.mean()),
            "closest_m": {"median": float(np.median(best)), "max": float(np.max(best))}}


def _collect(core: PassageCore, expert: PathExpert, targets: np.ndarray, learner, beta: float,
             noise_max: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, dict]:
    n = core.n
    core.reset_idx(np.arange(n), targets)
    expert.reset(np.arange(n))
    sigma = rng.uniform(0.0, noise_max, (n, 1))
    live = np.ones(n, bool)
    succ, coll = np.zeros(n, bool), np.zeros(n, bool)
    obs_l, act_l = [], []
    for _ in range(core.cfg.max_steps):
        obs = core.observe()
        label = expert.act(core.q)
        obs_l.append(obs[live])
        act_l.append(label[live].astype(np.float32))
        a = label.copy() if learner is None else learner(obs)
        if learner is not None and beta > 0:
            use = rng.random(n) < beta
            a[use] = label[use]
        a = np.clip(a + sigma * rng.standard_normal(a.shape), -1.0, 1.0)
        _, term, trunc, info = core.step(a, with_reward=False)
        succ |= live & info["success"]
        coll |= live & info["collided"]
        live &= ~(term | trunc)
        if not live.any():
            break
    return (np.concatenate(obs_l), np.concatenate(act_l),
            {"settled_rate": float(succ.mean()), "collision_rate": float(coll.mean())})


def _expert_paths(passage_vias, scene, checker0, targets, q_seed):
    keep, paths = [], []
    for p in targets:
        path = target_path(passage_vias, scene, checker0, p, q_seed)
        if path is not None:
            keep.append(p)
            paths.append(path)
    return np.array(keep), paths


def train_dagger(policy, cfg: DaggerConfig, env_cfg: EnvConfig, log=print, max_minutes: float | None = None,
                 geometry: ps.PassageGeometry | None = None, budget_minutes: float | None = None) -> dict:
    """Teach ``policy`` (SB3 ``ActorCriticPolicy`` for ``env_cfg``, goal-relative
    observation) the passage to ``geometry``'s seat through its man-way (None: the
    testbed's); see the module docstring. Stops starting new rounds past ``max_minutes``,
    and (``budget_minutes``, the whole run's) before a round that, as long as the longest so
    far and followed by the final fit (its steps at the last fit's pace), would end past it.
    Returns the record."""
    import dataclasses

    import torch

    from manway.planning.ppo_planner import NumpyActor

    t0 = time.time()
    scene = ps.PassageScene.nominal(geometry=geometry)
    g = scene.geometry
    passage = plan_passage(scene, cfg.passage_margin_m, seeds=range(cfg.passage_seeds), log=log)
    checker0 = scene.checker(0.0)
    q_seed = np.vstack([ps.goal_configuration(scene, checker0, g.target_site_c), ps.GOAL_SEED_Q])
    collect_cfg = dataclasses.replace(env_cfg, success_radius_m=cfg.collect_radius_m,
                                      success_angle_deg=cfg.collect_angle_deg)
    rng = np.random.default_rng(cfg.seed)
    val = g.sample_targets(np.random.default_rng(cfg.seed + 100_000), cfg.val_targets)
    obs_all, act_all, rounds = [], [], []
    best = {"score": (-1.0, -1.0, -1.0), "state": None, "round": -1}
    core = None
    longest_s = fit_s = 0.0
    for r in range(cfg.rounds):
        if max_minutes is not None and r > 0 and (time.time() - t0) / 60 > max_minutes:
            log(f"time limit: stopping after {r} rounds")
            break
        if budget_minutes is not None and r > 0:
            final_s = fit_s * cfg.final_fit_steps / max(cfg.fit_steps, 1)
            if time.time() - t0 + longest_s + final_s > budget_minutes * 60:
                log(f"budget: stopping after {r} rounds (another of {longest_s:.0f} s and the final fit "
                    f"~{final_s:.0f} s would end past {budget_minutes:g} min)")
                break
        t_round = time.time()
        targets, paths = _expert_paths(passage.vias, scene, checker0, g.sample_targets(rng, cfg.envs), q_seed)
        if not len(targets):
            raise PlanningError(f"round {r}: the expert found a path to none of {cfg.envs} targets")
        if core is None or core.n != len(targets):
            core = PassageCore(len(targets), collect_cfg, seed=cfg.seed + r, geometry=g)
        expert = PathExpert(paths, env_cfg.max_step_rad)
        learner = None if r == 0 else NumpyActor(policy)
        obs, act, stats = _collect(core, expert, targets, learner, cfg.beta_decay ** r, cfg.noise, rng)
        obs_all.append(obs)
        act_all.append(act)
        t_fit = time.time()
        loss = fit_actor(policy, np.concatenate(obs_all), np.concatenate(act_all), cfg.fit_steps,
                         cfg.learning_rate, rng, batch=cfg.batch)
        fit_s = time.time() - t_fit
        ev = rollout_alone(NumpyActor(policy), val, env_cfg, g)
        longest_s = max(longest_s, time.time() - t_round)
        rec = {"round": r, "targets": len(targets), "refused_targets": cfg.envs - len(targets),
               "samples": int(sum(len(o) for o in obs_all)), "loss": loss, "collect": stats,
               "validation": ev, "wall_s": round(time.time() - t0, 1)}
        rounds.append(rec)
        log(f"round {r}: {rec['samples']} samples, loss {loss:.5f}, collect {stats}, validation {ev}, "
            f"{rec['wall_s']:.0f} s")
        score = (ev["success_rate"], -ev["collision_rate"], -ev["closest_m"]["median"])
        if score >= best["score"]:  # ties: the later round, taught on more of the learner's states
            best = {"score": score, "round": r,
                    "state": {k: v.clone() for k, v in policy.state_dict().items()}}
    policy.load_state_dict(best["state"])
    final = None
    if cfg.final_fit_steps > 0:
        loss = fit_actor(policy, np.concatenate(obs_all), np.concatenate(act_all), cfg.final_fit_steps,
                         cfg.learning_rate * 0.3, rng, batch=cfg.batch)
        ev = rollout_alone(NumpyActor(policy), val, env_cfg, g)
        final = {"loss": loss, "validation": ev, "wall_s": round(time.time() - t0, 1)}
        log(f"final fit: loss {loss:.5f}, validation {ev}")
        if (ev["success_rate"], -ev["collision_rate"], -ev["closest_m"]["median"]) < best["score"]:
            policy.load_state_dict(best["state"])
            final["kept"] = False
        else:
            final["kept"] = True
    with torch.no_grad():
        policy.log_std.fill_(-3.5)
    return {"passage": passage.record, "rounds": rounds, "kept_round": best["round"], "final_fit": final,
            "wall_s": round(time.time() - t0, 1)}
