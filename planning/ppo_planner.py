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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from manway.planning import passage as ps
from manway.planning.env import (
    GOAL_OBS_DIM,
    NEAR_POS_M,
    NEAR_ROT,
    EnvConfig,
    PassageCore,
    tool_angle_rad,
)
from manway.planning.ik_numeric import solve_ik_numeric
from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, PlanningError

HANDOFF_RADIUS_M = 0.10
# the rollout's margin on a plant model (PolicyPlanner.set_plant): the verification's 10 mm and
# 2 mm for a re-localised base (2.5 sigma of the 40-fix mean, 0.8 mm)
PLANT_ROLLOUT_MARGIN_M = 0.012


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

    def single(self) -> Callable[[np.ndarray, np.ndarray], None]:
        """A forward pass for one observation at a time with its own buffers: ``f(obs, out)``
        writes the mean action, clipped to [-1, 1], into ``out`` (6,) float64 from ``obs``
        (obs_dim,) float32; the same arithmetic as :meth:`__call__` (matrix-vector form).
        Every ufunc writes into a buffer and meets arrays, not Python scalars (a scalar
        operand costs numpy more than the arithmetic on 256 floats). Not re-entrant: one per
        rollout."""
        wt = [(np.ascontiguousarray(w.T), b) for w, b in self.w]
        bufs = [np.empty(w.shape[0], np.float32) for w, _ in wt]
        negs = [np.empty(w.shape[0], np.float32) for w, _ in wt[:-1]]
        zeros = [np.zeros(w.shape[0], np.float32) for w, _ in wt[:-1]]
        n_out = wt[-1][0].shape[0]
        lo, hi = np.full(n_out, -1.0, np.float32), np.full(n_out, 1.0, np.float32)
        hidden = list(zip(wt[:-1], bufs[:-1], negs, zeros, strict=True))
        (w_out, b_out), head = wt[-1], bufs[-1]
        dot, add, mn, mx, expm1 = np.dot, np.add, np.minimum, np.maximum, np.expm1

        def forward(obs: np.ndarray, out: np.ndarray) -> None:
            h = obs
            for (w, b), z, ng, zero in hidden:
                dot(w, h, out=z)
                add(z, b, out=z)
                mn(z, zero, out=ng)  # ELU: max(h, expm1(min(h, 0))), as expm1(x) >= x
                expm1(ng, out=ng)
                mx(z, ng, out=z)
                h = z
            dot(w_out, h, out=head)
            add(head, b_out, out=head)
            mx(head, lo, out=head)
            mn(head, hi, out=head)
            out[:] = head

        return forward


class PolicyPlanner:
    """Runs a saved policy on single targets (see the module docstring)."""

    def __init__(self, policy, config: EnvConfig, final_approach: bool = True,
                 stop_radius_m: float = ps.SUCCESS_RADIUS_M, stop_angle_deg: float = ps.SUCCESS_ANGLE_DEG,
                 geometry: ps.PassageGeometry | None = None):
        if not (0 < stop_radius_m <= ps.SUCCESS_RADIUS_M and 0 < stop_angle_deg <= ps.SUCCESS_ANGLE_DEG):
            raise InvalidInputError(f"the stop must be within the task's tolerance ({ps.SUCCESS_RADIUS_M} m, "
                                    f"{ps.SUCCESS_ANGLE_DEG} deg), got {stop_radius_m} m, {stop_angle_deg} deg")
        self.policy, self.final_approach = policy, final_approach
        self.actor = NumpyActor(policy)
        self.config = config
        self.core = PassageCore(1, dataclasses.replace(config, success_radius_m=stop_radius_m,
                                                       success_angle_deg=stop_angle_deg), geometry=geometry)
        self.geometry = self.core.geometry
        self.scene = self.core.scene
        self._design_boxes: list | None = None  # the rollout's compartment boxes as drawn (set_plant)

    @property
    def base_pose_c(self) -> np.ndarray:
        """(3,) where the planner takes the base to stand: x [m], y [m], yaw [rad] in C."""
        return np.array(self.scene.base_pose_c)

    def set_base(self, base_pose_c) -> None:
        """Plan for the base standing at ``base_pose_c`` (x [m], y [m], yaw [rad] in C; by
        default the training pose :data:`planning.passage.BASE_POSE_C`): the rollout's
        kinematics, its collision query and the final approach's IK take the arm where it
        stands, so every entry of the goal-relative observation (the target, the tool's
        orientation error, the distances to the opening, all in C) is the robot's actual
        one. (Planning in the training pose's frame instead puts the arm's idea of the seat
        off by the base's offset: 0.5 deg of yaw is ~12 mm at the seat.) Not re-entrant:
        the caller holds one planner per plan (INSERT's lock)."""
        scene = ps.PassageScene.at(self.core.scene.world_from_c, base_pose_c, self.geometry)
        self.core.scene = self.scene = scene
        self.core.checker.set_base_pose(*scene.base_pose_world())

    def set_plant(self, plant) -> None:
        """Roll the policy out against the plant model ``plant`` (a
        :class:`twin.plant_model.PlantModel`: the front wall and man-way as this run measured
        them, the uncertainty folded in, as the verification has them); None: the design's.
        The rollout stops where it would come within :data:`PLANT_ROLLOUT_MARGIN_M` of that
        model: the verification's 10 mm (:data:`planning.trajectory.DEFAULT_MARGIN_M`) and
        2 mm for the base's localisation noise, so that a later re-verification of the same
        path from a fresh localisation (RETRACT's reversal, a resume) still passes (at 10 mm
        exactly, one as-built 0.40 m trial's RETRACT found 9.98 mm). The training's 15 mm on a
        model already made worse by 2 sigma stacked two margins (on the plant model of an
        as-built 0.40 m man-way no target planned). None: the design's geometry and the
        training's margin again. Not re-entrant (as :meth:`set_base`)."""
        import mujoco

        from manway.twin.model import lookup

        ck = self.core.checker
        if plant is None:
            if self._design_boxes is not None and ck.plant is not None:
                ck.set_boxes(self._design_boxes, c.BODY_COMPARTMENT)
                ck.plant = None
            ck.set_margin(self.core.cfg.margin_m)
            return
        ck.set_margin(PLANT_ROLLOUT_MARGIN_M)
        if self._design_boxes is None:
            m = ck.model
            self._design_boxes = [(name, m.geom_pos[g].copy(), m.geom_size[g].copy(), m.geom_quat[g].copy())
                                  for name, *_ in plant.collision_boxes(ck.segment_slots())
                                  for g in [lookup(m, mujoco.mjtObj.mjOBJ_GEOM, name)]]
        ck.apply_plant(plant)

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
        angles = np.degrees(tool_angle_rad(rots[:k], core.target_rot_c))
        return Rollout(p_target_c, qs[:k], pts[:k], dists, angles, collided, bool(core.passed[0]),
                       time.perf_counter() - t0, time.process_time() - c0)

    def _goal_map(self, target: np.ndarray) -> np.ndarray:
        """The goal-relative observation as one affine map of the rollout's state.

        The state ``s`` (32,): the world positions [m] of links 3, 5 and 6 (9), link 6's
        world rotation, row-major (9), q [rad] (6), the last action (6), waypoint passed
        (1), and a constant 1. Returns ``L`` (44, 32) with ``L @ s`` = the observation of
        :data:`planning.env.GOAL_OBS_DIM` entries (env's table) *before* its two clips and
        its three radial distances, then (6) the elbow's, wrist's and TCP's y and z minus
        the waypoint's [m], from which those distances are taken. Every entry is affine in
        ``s`` (the rotation enters linearly), so ``L`` is read off the exact function at the
        origin and the unit vectors."""
        c_w = np.linalg.inv(self.core.scene.world_from_c)
        rc, tc = c_w[:3, :3], c_w[:3, 3]
        g = self.geometry
        seat_axes, target_rot = self.core.seat_axes, self.core.target_rot_c
        wy, wz = g.waypoint_c[1], g.waypoint_c[2]
        plane_x = g.plane_x_m
        offset = seat_axes @ (target - g.target_site_c) * 10.0

        def f(s: np.ndarray) -> np.ndarray:
            one = s[31]
            p = s[:9].reshape(3, 3) @ rc.T + one * tc
            rot = rc @ s[9:18].reshape(3, 3)
            p[2] = p[2] + rot[:, 2] * c.TCP_OFFSET_M
            e = seat_axes @ (one * target - p[2])
            r = rot @ target_rot.T
            sv = seat_axes @ (0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]))
            cos = (np.trace(r) - one) / 2.0
            buf = np.zeros(6)
            buf[0::2], buf[1::2] = p[:, 0] - one * plane_x, 0.0  # radial entries: filled per frame
            return np.concatenate([s[18:24], s[24:30], p[2], one * offset, e, e / NEAR_POS_M, sv, [cos],
                                   sv / NEAR_ROT, s[30:31], buf, p[:, 1] - one * wy, p[:, 2] - one * wz])

        return np.stack([f(u) for u in np.eye(32)], axis=1)  # f(0) = 0: every term carries s

    def _rollout_goal(self, target: np.ndarray) -> Rollout:
        """:meth:`rollout` for one copy of the goal-relative MDP without the batched core's
        per-array overhead: the same frames, observation, collision query, limits, waypoint
        and stop test as :class:`planning.env.PassageCore` (``tests/planning`` checks that
        both give the same frames). The forward kinematics are read from the collision
        query's own MuJoCo pass (link frames are the DH frames) and turned into the
        observation by one affine map (:meth:`_goal_map`): a few numpy calls per frame,
        every operand an array (a Python scalar costs numpy more than the arithmetic)."""
        t0, c0 = time.perf_counter(), time.process_time()
        core, ck = self.core, self.core.checker
        cfg, m, d = core.cfg, ck.model, ck.data
        lin = self._goal_map(target)
        pick_pos = np.array([3 * m.body(f"link_{j}").id + i for j in (3, 5, 6) for i in range(3)])
        pick_rot = 9 * m.body("link_6").id + np.arange(9)
        xpos, xmat = d.xpos.reshape(-1), d.xmat.reshape(-1)  # views of MjData's own arrays
        lo, hi, step = core.lo, core.hi, np.full(6, cfg.max_step_rad)
        cos_stop, lim2 = np.cos(np.deg2rad(cfg.success_angle_deg)), cfg.success_radius_m ** 2
        n = cfg.max_steps + 1
        states = np.empty((n, 32))
        # the state at home from the closed-form kinematics, as the core starts
        p3, rot = self.scene.points_and_tool_c(ps.HOME_Q)
        c_w = np.linalg.inv(core.scene.world_from_c)
        s = np.zeros(32)
        s[:9] = ((p3[0] - c_w[:3, 3]) @ c_w[:3, :3]).reshape(-1)  # the points back in the world ...
        s[6:9] -= (c_w[:3, :3].T @ rot[0][:, 2]) * c.TCP_OFFSET_M  # ... link 6's origin, not the TCP
        s[9:18] = (c_w[:3, :3].T @ rot[0]).reshape(-1)
        s[18:24], s[31] = ps.HOME_Q, 1.0
        s_pos, s_rot, s_q, s_a = s[0:9], s[9:18], s[18:24], s[24:30]
        states[0] = s
        y = np.empty(lin.shape[0])  # the observation (float64), then the 6 radial parts
        obs = np.empty(GOAL_OBS_DIM, np.float32)
        y_e, y_r, y_rad, y_ry, y_rz = y[21:24], y[28:31], y[33:38:2], y[38:41], y[41:44]
        y_stop, y_obs = y[18:28], y[:GOAL_OBS_DIM]
        opening_r = self.geometry.opening_radius_m
        m1, p1, r_open = np.full(3, -1.0), np.full(3, 1.0), np.full(3, opening_r)
        dot, mn, mx, hypot, sub = np.dot, np.minimum, np.maximum, np.hypot, np.subtract
        act = self.actor.single()
        collides = ck.collides

        def observe() -> None:
            dot(lin, s, out=y)
            mn(mx(y_e, m1, out=y_e), p1, out=y_e)
            mn(mx(y_r, m1, out=y_r), p1, out=y_r)
            sub(hypot(y_ry, y_rz), r_open, out=y_rad)
            obs[:] = y_obs

        observe()
        passed, collided, k = False, False, 1
        for _ in range(cfg.max_steps):
            act(obs, s_a)
            q_new = s_a * step
            q_new += s_q
            if (q_new < lo).any() or (q_new > hi).any() or collides(q_new):
                collided = True
                break
            x0 = float(y[36])  # the TCP's x - man-way plane before the step
            s_pos[:], s_rot[:], s_q[:] = xpos[pick_pos], xmat[pick_rot], q_new
            observe()
            x1 = float(y[36])
            if not passed and x0 < 0.0 <= x1:  # crossed the plane: inside the opening there?
                prev = states[k - 1]
                prev_yz = (lin[[40, 43]] @ prev)  # the TCP's y, z minus the waypoint's, before
                hit = prev_yz + (-x0 / (x1 - x0)) * (y[[40, 43]] - prev_yz)
                passed = bool(np.hypot(*hit) < opening_r)
                if passed:
                    s[30] = 1.0
                    observe()
            states[k] = s
            k += 1
            e0, e1, e2, *_, cs = y_stop.tolist()
            if e0 * e0 + e1 * e1 + e2 * e2 < lim2 and cs > cos_stop:  # SEAT_AXES is orthonormal
                break
        states = states[:k]
        qs = states[:, 18:24].copy()
        tcp = states @ lin[12:15].T
        rots = np.einsum("ij,kjl->kil", c_w[:3, :3], states[:, 9:18].reshape(-1, 3, 3))
        dists = np.linalg.norm(tcp - target, axis=1)
        angles = np.degrees(tool_angle_rad(rots, core.target_rot_c))
        return Rollout(target, qs, tcp, dists, angles, collided, passed, time.perf_counter() - t0,
                       time.process_time() - c0)

    def policy_path(self, ro: Rollout, radius_m: float = ps.SUCCESS_RADIUS_M,
                    angle_deg: float = ps.SUCCESS_ANGLE_DEG) -> tuple[np.ndarray, np.ndarray, int] | None:
        """The policy's own path (K, 6) [rad], its TCP (K, 3) [m], cut at its best frame
        within ``radius_m`` / ``angle_deg`` (default the task's 10 mm / 3 deg), and that
        frame; None unless the policy alone got there without a collision."""
        inside = (ro.dists < radius_m) & (ro.angles < angle_deg)
        if ro.collided or not inside.any():
            return None
        score = ro.dists / radius_m + ro.angles / angle_deg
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
