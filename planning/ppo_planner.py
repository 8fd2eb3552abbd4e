"""Joint paths from a trained passage policy (deterministic), and the final approach.

The policy is run deterministically on the MDP it was trained on
(:class:`planning.env.PassageCore`) for at most its ``max_steps`` frames, alone: it stops
on a collision, or once it is within ``stop_radius_m`` and ``stop_angle_deg`` of the
target (by default the task's 10 mm / 3 deg; INSERT asks for a tighter stop and then takes
the policy's best frame within the task's tolerance). :attr:`PolicyPlan.reached` says
whether the policy alone ended within 10 mm and 3 deg without a collision.

When it did not, and ``final_approach`` is on, the *final approach* is the fallback: the
path is cut at the policy's first frame within :data:`HANDOFF_RADIUS_M` of the target
(before any collision) and finished by the IK configuration of the attach pose (position
and orientation) nearest to that frame, reached along a straight joint-space line.
:attr:`PolicyPlan.method` names what the path is ("policy", "final_approach" or "none");
the whole path then goes to :func:`planning.trajectory.verify` like any other planner's.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from planning import passage as ps
from planning.env import (
    GOAL_OBS_DIM,
    NEAR_POS_M,
    NEAR_ROT,
    SEAT_AXES,
    TARGET_ROT_C,
    EnvConfig,
    PassageCore,
    tool_angle_rad,
)
from planning.ik_numeric import solve_ik_numeric
from planning.reward import OPENING_RADIUS_M, PLANE_X_M, WAYPOINT_C
from twin import constants as c
from twin.errors import InvalidInputError, PlanningError

HANDOFF_RADIUS_M = 0.10


@dataclass(frozen=True)
class PolicyPlan:
    """``path`` (K, 6) [rad] from home; the policy's closest approach [m] and its tool angle
    error there [deg]; ``reached``: the policy alone ended within 10 mm / 3 deg, no
    collision; ``method``: "policy", "final_approach" or "none" (neither gives a path to
    the target)."""

    path: np.ndarray
    tcp_c: np.ndarray  # (K, 3) TCP positions [m] in C
    collided: bool
    passed_waypoint: bool
    policy_distance_m: float
    policy_angle_deg: float
    reached: bool
    method: str
    planning_s: float
    policy_s: float  # the policy's rollout alone

    @property
    def approach(self) -> bool:
        return self.method == "final_approach"


@dataclass(frozen=True)
class Rollout:
    """The policy alone towards ``target`` (3,) [m] in C: its frames ``qs`` (K, 6) [rad],
    TCP (K, 3) [m], distance to the target (K,) [m] and tool angle error (K,) [deg] per
    frame, whether it collided (the frame that did is not in ``qs``), passed the
    waypoint, and the rollout's time [s]."""

    target: np.ndarray
    qs: np.ndarray
    tcp: np.ndarray
    dists: np.ndarray
    angles: np.ndarray
    collided: bool
    passed: bool
    policy_s: float
    policy_cpu_s: float = 0.0  # the rollout's CPU time [s]


class NumpyActor:
    """The deterministic actor (mean action) of an SB3 ``ActorCriticPolicy`` with an MLP
    extractor and ELU activations, evaluated in numpy (no torch call per frame)."""

    def __init__(self, policy):
        import torch

        layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
        acts = [m for m in policy.mlp_extractor.policy_net if not isinstance(m, torch.nn.Linear)]
        if not all(isinstance(a, torch.nn.ELU) for a in acts):
            raise InvalidInputError("NumpyActor supports ELU activations only")
        # float32, as the network was trained: half the memory traffic of float64 per frame
        self.w = [(np.ascontiguousarray(m.weight.detach().numpy().T, np.float32),
                   m.bias.detach().numpy().astype(np.float32)) for m in [*layers, policy.action_net]]
        self.wt = [(np.ascontiguousarray(w.T), b) for w, b in self.w]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Mean actions (N, 6) [float64] for observations (N, obs_dim)."""
        h = np.asarray(obs, np.float32)
        last = len(self.w) - 1
        for k, (w, b) in enumerate(self.w):
            h = h @ w
            h += b
            if k < last:  # ELU in place: max(h, expm1(min(h, 0))), as expm1(x) >= x
                neg = np.minimum(h, 0.0)
                np.expm1(neg, out=neg)
                np.maximum(h, neg, out=h)
        return h.astype(float)

    def one(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`__call__` for one observation (obs_dim,) float32: the matrix-vector form,
        a little faster per frame than a batch of one."""
        h = obs
        for k, (wt, b) in enumerate(self.wt):
            h = np.dot(wt, h)
            h += b
            if k < len(self.wt) - 1:
                neg = np.minimum(h, 0.0)
                np.expm1(neg, out=neg)
                np.maximum(h, neg, out=h)
        return h.astype(float)


class PolicyPlanner:
    """Runs a saved policy on single targets (see the module docstring)."""

    def __init__(self, policy, config: EnvConfig, final_approach: bool = True,
                 stop_radius_m: float = ps.SUCCESS_RADIUS_M, stop_angle_deg: float = ps.SUCCESS_ANGLE_DEG):
        if not (0 < stop_radius_m <= ps.SUCCESS_RADIUS_M and 0 < stop_angle_deg <= ps.SUCCESS_ANGLE_DEG):
            raise InvalidInputError(f"the stop must be within the task's tolerance ({ps.SUCCESS_RADIUS_M} m, "
                                    f"{ps.SUCCESS_ANGLE_DEG} deg), got {stop_radius_m} m, {stop_angle_deg} deg")
        self.policy, self.final_approach = policy, final_approach
        self.actor = NumpyActor(policy)
        self.config = config
        self.core = PassageCore(1, dataclasses.replace(config, success_radius_m=stop_radius_m,
                                                       success_angle_deg=stop_angle_deg))
        self.scene = self.core.scene

    def rollout(self, p_target_c: np.ndarray) -> Rollout:
        """The policy alone from home towards the target (3,) [m] in C (module docstring)."""
        if self.config.observation == "goal":
            return self._rollout_goal(np.asarray(p_target_c, float))
        return self._rollout_core(p_target_c)

    def _rollout_core(self, p_target_c: np.ndarray) -> Rollout:
        """:meth:`rollout` on the batched core (one copy), for any observation."""
        t0, c0 = time.perf_counter(), time.process_time()
        p_target_c = np.asarray(p_target_c, float)
        core = self.core
        core.reset_idx(np.array([0]), p_target_c.reshape(1, 3))
        n = core.cfg.max_steps + 1
        qs, pts, rots = np.empty((n, 6)), np.empty((n, 3)), np.empty((n, 3, 3))
        qs[0], pts[0], rots[0] = core.q[0], core.pts[0, 2], core.rot[0]
        k, collided = 1, False
        for _ in range(core.cfg.max_steps):
            a = np.clip(self.actor(core.observe()), -1.0, 1.0)  # SB3 clips to the box the same way
            _, term, trunc, info = core.step(a, with_reward=False)
            if info["collided"][0]:
                collided = True
                break
            qs[k], pts[k], rots[k] = core.q[0], core.pts[0, 2], core.rot[0]
            k += 1
            if term[0] or trunc[0]:
                break
        dists = np.linalg.norm(pts[:k] - p_target_c, axis=1)
        angles = np.degrees(tool_angle_rad(rots[:k]))
        return Rollout(p_target_c, qs[:k], pts[:k], dists, angles, collided, bool(core.passed[0]),
                       time.perf_counter() - t0, time.process_time() - c0)

    def _rollout_goal(self, target: np.ndarray) -> Rollout:
        """:meth:`rollout` for one copy of the goal-relative MDP without the batched core's
        per-array overhead: the same frames, observation, collision query, limits, waypoint
        and stop test as :class:`planning.env.PassageCore` (``tests/planning`` checks that
        both give the same frames); the forward kinematics are read from the collision
        query's own MuJoCo pass (link frames are the DH frames)."""
        t0, c0 = time.perf_counter(), time.process_time()
        core, ck = self.core, self.core.checker
        cfg = core.cfg
        m, d = ck.model, ck.data
        b3, b5, b6 = (m.body(f"link_{i}").id for i in (3, 5, 6))
        c_w = np.linalg.inv(core.scene.world_from_c)
        rc, tc = c_w[:3, :3], c_w[:3, 3]
        lo, hi, step = core.lo, core.hi, cfg.max_step_rad
        axes, t_rot = SEAT_AXES, TARGET_ROT_C
        r_open, plane, wy, wz = OPENING_RADIUS_M, PLANE_X_M, WAYPOINT_C[1], WAYPOINT_C[2]
        cos_stop = np.cos(np.deg2rad(cfg.success_angle_deg))
        n = cfg.max_steps + 1
        qs, pts, rots = np.empty((n, 6)), np.empty((n, 3)), np.empty((n, 3, 3))
        p3, rot = self.scene.points_and_tool_c(ps.HOME_Q)
        p3, rot = p3[0], rot[0]
        q, a = ps.HOME_Q.copy(), np.zeros(6)
        qs[0], pts[0], rots[0] = q, p3[2], rot
        o = np.empty(GOAL_OBS_DIM, np.float32)
        o[15:18] = axes @ (target - ps.TARGET_SITE_C) * 10.0
        passed, collided, k = False, False, 1
        bodies, lim2 = [b3, b5, b6], cfg.success_radius_m ** 2
        mn, mx = np.minimum, np.maximum
        for _ in range(cfg.max_steps):  # every step a few numpy calls on small arrays: keep them few
            o[0:6], o[6:12], o[12:15] = q, a, p3[2]
            e = axes @ (target - p3[2])
            o[18:21] = e
            o[21:24] = mn(mx(e / NEAR_POS_M, -1.0), 1.0)
            r = rot @ t_rot.T
            sv = axes @ (0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]))
            o[24:27], o[27] = sv, (r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0
            o[28:31] = mn(mx(sv / NEAR_ROT, -1.0), 1.0)
            o[31] = passed
            o[32:37:2] = p3[:, 0] - plane
            o[33:38:2] = np.hypot(p3[:, 1] - wy, p3[:, 2] - wz) - r_open
            a = mn(mx(self.actor.one(o), -1.0), 1.0)
            q_new = q + a * step
            if ((q_new < lo) | (q_new > hi)).any() or ck.collides(q_new):
                collided = True
                break
            p_new = d.xpos[bodies] @ rc.T + tc
            rot = rc @ d.xmat[b6].reshape(3, 3)
            p_new[2] += rot[:, 2] * c.TCP_OFFSET_M
            x0, x1 = p3[2, 0] - plane, p_new[2, 0] - plane
            if not passed and x0 < 0.0 <= x1:
                hit = p3[2] + (-x0 / (x1 - x0)) * (p_new[2] - p3[2])
                passed = bool(np.hypot(hit[1] - wy, hit[2] - wz) < r_open)
            q, p3 = q_new, p_new
            qs[k], pts[k], rots[k] = q, p3[2], rot
            k += 1
            diff = target - p3[2]
            if diff @ diff < lim2 and (np.vdot(t_rot, rot) - 1.0) / 2.0 > cos_stop:
                break
        dists = np.linalg.norm(pts[:k] - target, axis=1)
        angles = np.degrees(tool_angle_rad(rots[:k]))
        return Rollout(target, qs[:k], pts[:k], dists, angles, collided, passed, time.perf_counter() - t0,
                       time.process_time() - c0)

    def policy_path(self, ro: Rollout) -> tuple[np.ndarray, np.ndarray, int] | None:
        """The policy's own path (K, 6) [rad], its TCP (K, 3) [m], cut at its best frame
        within 10 mm / 3 deg, and that frame; None unless the policy alone got there
        without a collision."""
        inside = (ro.dists < ps.SUCCESS_RADIUS_M) & (ro.angles < ps.SUCCESS_ANGLE_DEG)
        if ro.collided or not inside.any():
            return None
        score = ro.dists / ps.SUCCESS_RADIUS_M + ro.angles / ps.SUCCESS_ANGLE_DEG
        j = int(np.flatnonzero(inside)[np.argmin(score[inside])])
        return ro.qs[: j + 1], ro.tcp[: j + 1], j

    def approach_path(self, ro: Rollout) -> tuple[np.ndarray, np.ndarray] | None:
        """The final approach: the policy's path to its first frame within
        :data:`HANDOFF_RADIUS_M` (before any collision), then the straight joint line to
        the attach pose's IK nearest that frame; None when the policy never came that
        close. Raises PlanningError when no IK solution is found."""
        within = np.flatnonzero(ro.dists <= HANDOFF_RADIUS_M)
        if not within.size:
            return None
        h = int(within[0])
        path, tcp = ro.qs[: h + 1], ro.tcp[: h + 1]
        q_goal = self._goal_near(path[-1], ro.target)
        m = max(2, int(np.ceil(np.max(np.abs(q_goal - path[-1])) / self.core.cfg.max_step_rad)) + 1)
        line = path[-1] + np.linspace(0, 1, m)[1:, None] * (q_goal - path[-1])
        return np.concatenate([path, line]), np.concatenate([tcp, self.scene.tcp_c(line)])

    def plan(self, p_target_c: np.ndarray) -> PolicyPlan:
        """Plan from home to the target (3,) [m] in C: the policy alone where it reaches,
        else (with ``final_approach``) the final approach; raises PlanningError when the
        final approach finds no IK solution near the policy's path."""
        t0 = time.perf_counter()
        ro = self.rollout(p_target_c)
        j = int(np.argmin(ro.dists))
        best, best_angle = float(ro.dists[j]), float(ro.angles[j])
        own = self.policy_path(ro)
        if own is not None:
            path, tcp, j = own
            return PolicyPlan(path, tcp, False, ro.passed, float(ro.dists[j]), float(ro.angles[j]), True,
                              "policy", time.perf_counter() - t0, ro.policy_s)
        fallback = self.approach_path(ro) if self.final_approach else None
        if fallback is None:
            return PolicyPlan(ro.qs, ro.tcp, ro.collided, ro.passed, best, best_angle, False, "none",
                              time.perf_counter() - t0, ro.policy_s)
        return PolicyPlan(*fallback, ro.collided, ro.passed, best, best_angle, False, "final_approach",
                          time.perf_counter() - t0, ro.policy_s)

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
