"""Joint paths from a trained passage policy (deterministic), with the final precise approach.

The policy carries the tool from home through the man-way (the hard part); it is run
deterministically on the same MDP it was trained on (:class:`planning.env.PassageCore`)
for at most its ``max_steps`` frames (300 for the committed policy), stopping early on
success, collision or (with the final approach on) once within :data:`STOP_RADIUS_M` of
the target. If it has not come within 10 mm,
the path is cut at its frame of closest approach and, when that is within
:data:`HANDOFF_RADIUS_M` of the target, finished by the *final approach*: the IK
configuration of the attach pose (position and orientation) nearest to that frame,
reached along a straight joint-space line. The whole path then goes to
:func:`planning.trajectory.verify` like any other planner's; nothing here checks less.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planning import passage as ps
from planning.env import EnvConfig, PassageCore
from planning.ik_numeric import solve_ik_numeric
from twin.errors import InvalidInputError, PlanningError

HANDOFF_RADIUS_M = 0.10
STOP_RADIUS_M = 0.10  # with the final approach on, the rollout stops once this close


@dataclass(frozen=True)
class PolicyPlan:
    """``path`` (K, 6) [rad] from home; ``policy_distance_m`` the policy's closest approach."""

    path: np.ndarray
    tcp_c: np.ndarray  # (K, 3) TCP positions [m] in C
    collided: bool
    passed_waypoint: bool
    policy_distance_m: float
    approach: bool
    planning_s: float


class NumpyActor:
    """The deterministic actor (mean action) of an SB3 ``ActorCriticPolicy`` with an MLP
    extractor and ELU activations, evaluated in numpy (no torch call per frame)."""

    def __init__(self, policy):
        import torch

        layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
        acts = [m for m in policy.mlp_extractor.policy_net if not isinstance(m, torch.nn.Linear)]
        if not all(isinstance(a, torch.nn.ELU) for a in acts):
            raise InvalidInputError("NumpyActor supports ELU activations only")
        self.w = [(m.weight.detach().numpy().astype(float).T, m.bias.detach().numpy().astype(float))
                  for m in [*layers, policy.action_net]]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Mean actions (N, 6) for observations (N, 29)."""
        h = np.asarray(obs, float)
        for k, (w, b) in enumerate(self.w):
            h = h @ w + b
            if k < len(self.w) - 1:
                h = np.where(h > 0, h, np.expm1(np.minimum(h, 0.0)))
        return h


class PolicyPlanner:
    """Runs a saved policy on single targets (see the module docstring)."""

    def __init__(self, policy, config: EnvConfig, final_approach: bool = True,
                 stop_radius_m: float = STOP_RADIUS_M):
        self.policy, self.final_approach, self.stop_radius_m = policy, final_approach, stop_radius_m
        self.actor = NumpyActor(policy)
        self.core = PassageCore(1, config)
        self.scene = self.core.scene

    def plan(self, p_target_c: np.ndarray) -> PolicyPlan:
        """Plan from home to the target (3,) [m] in C; raises PlanningError on a failed
        final approach (no IK near the policy's path)."""
        t0 = time.perf_counter()
        core = self.core
        core.reset_idx(np.array([0]), np.asarray(p_target_c, float).reshape(1, 3))
        qs, pts, dists = [core.q[0].copy()], [core.pts[0, 2].copy()], [np.linalg.norm(core.pts[0, 2] - p_target_c)]
        collided = False
        for _ in range(core.cfg.max_steps):
            a = np.clip(self.actor(core.observe()), -1.0, 1.0)  # SB3 clips to the box the same way
            _, term, trunc, info = core.step(a, with_reward=False)
            if info["collided"][0]:
                collided = True
                break
            qs.append(core.q[0].copy())
            pts.append(core.pts[0, 2].copy())
            dists.append(float(info["distance_m"][0]))
            if term[0] or trunc[0]:
                break
            if self.final_approach and dists[-1] <= self.stop_radius_m:
                break
        passed = bool(core.passed[0])
        path, tcp, dists = np.array(qs), np.array(pts), np.array(dists)
        k = int(np.argmin(dists))
        best = float(dists[k])
        approach = False
        if not collided and best >= ps.SUCCESS_RADIUS_M and self.final_approach and best <= HANDOFF_RADIUS_M:
            path, tcp = path[: k + 1], tcp[: k + 1]
            q_goal = self._goal_near(path[-1], p_target_c)
            n = max(2, int(np.ceil(np.max(np.abs(q_goal - path[-1])) / core.cfg.max_step_rad)) + 1)
            line = path[-1] + np.linspace(0, 1, n)[1:, None] * (q_goal - path[-1])
            path = np.concatenate([path, line])
            tcp = np.concatenate([tcp, self.scene.tcp_c(line)])
            approach = True
        return PolicyPlan(path, tcp, collided, passed, best, approach, time.perf_counter() - t0)

    def _goal_near(self, q_near: np.ndarray, p_target_c: np.ndarray) -> np.ndarray:
        target = self.scene.target_pose_arm(np.asarray(p_target_c, float))
        best = None
        for seed in (q_near, ps.GOAL_SEED_Q):
            q = solve_ik_numeric(target, seed)
            if q is None:
                continue
            # the +-360 deg joints: take the 2 pi turn of each joint nearest the policy's pose
            turns = np.round((q_near - q) / (2 * np.pi))
            turns[2] = 0
            q2 = q + 2 * np.pi * turns
            if np.all(np.abs(q2) <= np.deg2rad(360)):
                q = q2
            if best is None or np.max(np.abs(q - q_near)) < np.max(np.abs(best - q_near)):
                best = q
            if np.max(np.abs(best - q_near)) <= np.pi / 2:  # near enough: skip the second seed
                break
        if best is None:
            raise PlanningError(f"no IK solution for the final approach to {np.round(p_target_c, 4).tolist()}")
        return best
