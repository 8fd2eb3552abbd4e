"""The paper's MDP for the man-way passage (Eqs. 15-21), as a Gymnasium environment.

The arm stands on its fixed base pose (:data:`planning.passage.BASE_POSE_C`) holding the
dam; every episode starts at the ``home`` configuration with a target drawn from the
documented region (:func:`planning.passage.sample_targets`). One frame:

- **action** ``a`` in [-1, 1]^6, scaled to ``dq = a * 1.19 deg`` per joint; ``q_{t+1} =
  q_t + dq`` (an action outside the box raises; nothing is clipped);
- **collision**: the twin's own :class:`twin.collision.CollisionChecker` at ``q_{t+1}``
  (robot, held dam and arm self-collision) with ``margin_m`` (15 mm in training, 5 mm
  more than the 10 mm that verification of the executed path uses); leaving the joint
  limits counts as a collision;
- **reward** :func:`planning.reward.reward` (2 r1 + 80 r2 + 100 r3, plus this project's
  optional success term w4 r4 and orientation shaping w5 r5);
- **end**: terminated on success (TCP within 10 mm of the target) or collision,
  truncated after ``max_steps`` frames (200 in the paper; 300 for the policy started from
  demonstrations, whose passage with the held dam takes ~240 frames).

The observation (29 floats, Eq. 15), positions in the compartment frame C [m]:

| index | symbol | meaning |
|---|---|---|
| 0 | t | frame index / ``max_steps`` |
| 1-6 | q | joint angles [rad] |
| 7-12 | qdot | joint rates as a fraction of 1.19 deg/frame (the last action) |
| 13-15 | p_TCP | tool centre point |
| 16-18 | p_target | target position |
| 19-25 | C_o | the collision buffer (below) |
| 26-28 | p_waypoint | the centroidal waypoint (man-way centre) |

The *collision buffer* C_o (7) says how far the arm is from the man-way's rim without a
second collision query: [waypoint passed (0/1); then for the elbow (DH frame 3), the
wrist centre (frame 5) and the TCP: the signed distance to the man-way plane (+ inside)
[m] and the radial distance from the man-way axis minus the opening radius (- inside
the opening) [m]].

``EnvConfig(observation="goal")`` replaces Eq. 15 by a goal-relative observation (38
floats, :data:`GOAL_OBS_DIM`; the learned passage policy's), in C [m] unless stated:

| index | meaning |
|---|---|
| 0-5 | q [rad] |
| 6-11 | the last action (units of 1.19 deg/frame) |
| 12-14 | p_TCP |
| 15-17 | the target's offset from the attach site along the seat axes (u, v, w) x 10 |
| 18-20 | p_target - p_TCP along the seat axes (u, v, w) [m] |
| 21-23 | the same divided by 50 mm, clipped to [-1, 1] (fine near the seat) |
| 24-26 | the tool's orientation error ``vee(R_e - R_e^T) / 2`` (sin(angle) x axis) along the seat axes |
| 27 | cos of that angle (R_e = R_tool R_target^T) |
| 28-30 | 24-26 divided by 0.1, clipped to [-1, 1] |
| 31-37 | the collision buffer C_o (as in Eq. 15) |

Options for the ablations (paper's settings by default): ``success_angle_deg`` (also
demand the tool within this angle of the attach orientation to succeed; the twin's seat
lock needs 3 deg), ``holding`` (False: the collision query sees the robot alone, not the
held dam) and ``target_set`` ("paper5": the five fixed targets of
:data:`planning.passage.FIXED_TARGETS_UVW` instead of the region).

The batched core :class:`PassageCore` is shared with :class:`planning.vec_env.ManwayVecEnv`
so that both step exactly alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from manway.planning import passage as ps
from manway.planning.reward import (
    RewardWeights,
    orientation_potential,
    passes_waypoint,
    reward,
)
from manway.twin import constants as c
from manway.twin.errors import InvalidInputError
from manway.twin.transforms import quat_to_mat

OBS_DIM = 29
GOAL_OBS_DIM = 38
OBSERVATIONS = ("paper", "goal")
TARGET_SETS = ("region", "paper5")
MAX_STEP_RAD = np.deg2rad(1.19)
TARGET_ROT_C = quat_to_mat(ps.TARGET_QUAT_C)
SEAT_AXES = ps.region_axes()  # rows: u, v (seat plane), w (out of the seat)
NEAR_POS_M, NEAR_ROT = 0.05, 0.1


def tool_angle_rad(rot_c: np.ndarray, target_rot_c: np.ndarray = TARGET_ROT_C) -> np.ndarray:
    """``(N,)`` angle [rad] between tool rotations ``rot_c`` (N, 3, 3) in C and the attach
    orientation ``target_rot_c`` (default :data:`planning.passage.TARGET_QUAT_C`'s)."""
    cos = (np.einsum("ij,nij->n", target_rot_c, rot_c) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def orientation_error(rot_c: np.ndarray, target_rot_c: np.ndarray = TARGET_ROT_C,
                      seat_axes: np.ndarray = SEAT_AXES) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 3)`` sin(angle) x axis of ``R_e = R_tool R_target^T`` along the seat axes, and
    ``(N,)`` cos(angle), for tool rotations ``rot_c`` (N, 3, 3) in C (the testbed's attach
    orientation and seat axes by default)."""
    r = rot_c @ target_rot_c.T
    s = 0.5 * np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    return s @ seat_axes.T, (np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0


@dataclass(frozen=True)
class EnvConfig:
    """Task parameters; the defaults reproduce the paper (Table 1, Eqs. 15-21)."""

    max_steps: int = 200
    max_step_rad: float = float(MAX_STEP_RAD)
    margin_m: float = 0.015
    success_radius_m: float = ps.SUCCESS_RADIUS_M
    use_waypoint: bool = True
    weights: RewardWeights = field(default_factory=RewardWeights)
    observation: str = "paper"  # "paper": Eq. 15 (29 floats); "goal": goal-relative (38)
    success_angle_deg: float | None = None  # also demand the tool within this angle [deg]
    holding: bool = True  # False: the collision query sees the robot alone (ablation)
    target_set: str = "region"  # "paper5": the five fixed targets (ablation)

    def __post_init__(self) -> None:
        if self.observation not in OBSERVATIONS:
            raise InvalidInputError(f"observation must be one of {list(OBSERVATIONS)}, got {self.observation!r}")
        if self.target_set not in TARGET_SETS:
            raise InvalidInputError(f"target_set must be one of {list(TARGET_SETS)}, got {self.target_set!r}")
        a = self.success_angle_deg
        if a is not None and not (np.isfinite(a) and 0 < a <= 180):
            raise InvalidInputError(f"success_angle_deg must be in (0, 180] deg or None, got {a}")

    @property
    def obs_dim(self) -> int:
        return OBS_DIM if self.observation == "paper" else GOAL_OBS_DIM


class PassageCore:
    """``n`` copies of the MDP stepped together with numpy; no per-copy Python work except
    the collision query."""

    def __init__(self, n: int, config: EnvConfig = EnvConfig(), seed: int | None = None,
                 geometry: ps.PassageGeometry | None = None):
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise InvalidInputError(f"n must be a positive integer, got {n!r}")
        self.n, self.cfg = int(n), config
        g = self.geometry = ps.PassageGeometry.testbed() if geometry is None else geometry
        self.scene = ps.PassageScene.nominal(geometry=g)
        self.target_rot_c = quat_to_mat(g.target_quat_c)
        self.seat_axes = g.axes_c
        self.checker = self.scene.checker(config.margin_m, holding=config.holding)
        self.rng = np.random.default_rng(seed)
        self.lo, self.hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
        self.t = np.zeros(n, int)
        self.q = np.tile(ps.HOME_Q, (n, 1))
        self.a = np.zeros((n, 6))
        self.target = np.tile(g.target_site_c, (n, 1))
        self.passed = np.zeros(n, bool)
        self.pts, self.rot = self.scene.points_and_tool_c(self.q)
        self._pool: dict | None = None
        self._cos_limit = (None if config.success_angle_deg is None
                           else float(np.cos(np.deg2rad(config.success_angle_deg))))

    def set_start_pool(self, pool: dict | None, p: float = 0.5) -> None:
        """Start a share ``p`` of episodes from recorded states instead of home (a reverse
        curriculum: the far end of the passage is learnt before it is reached from home).
        ``pool``: arrays ``q`` (K, 6) [rad], ``a`` (K, 6), ``t`` (K,) frames, ``passed`` (K,)
        and ``target`` (K, 3) [m] in C, e.g. from :func:`record_states`; None: home only."""
        if pool is not None:
            k = len(pool["q"])
            if k == 0 or any(len(pool[f]) != k for f in ("a", "t", "passed", "target")):
                raise InvalidInputError("a start pool needs q, a, t, passed and target of one non-zero length")
            if not 0.0 <= p <= 1.0:
                raise InvalidInputError(f"p must be within [0, 1], got {p}")
        self._pool = None if pool is None else {**pool, "p": float(p)}

    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset_idx(self, idx: np.ndarray, targets: np.ndarray | None = None) -> None:
        """Restart the copies ``idx`` at home; new targets (k, 3) [m] in C, else sampled."""
        idx = np.asarray(idx, int)
        targets_given = targets is not None
        if targets is None:
            targets = (self.geometry.sample_targets(self.rng, len(idx)) if self.cfg.target_set == "region"
                       else self.geometry.fixed_targets()[self.rng.integers(0, len(ps.FIXED_TARGETS_UVW),
                                                                            len(idx))])
        self.t[idx] = 0
        self.q[idx] = ps.HOME_Q
        self.a[idx] = 0.0
        self.target[idx] = targets
        self.passed[idx] = False
        if self._pool is not None and targets_given is False:
            pick = idx[self.rng.random(len(idx)) < self._pool["p"]]
            if pick.size:
                j = self.rng.integers(0, len(self._pool["q"]), pick.size)
                for f in ("q", "a", "t", "passed", "target"):
                    getattr(self, f)[pick] = self._pool[f][j]
        self.pts[idx], self.rot[idx] = self.scene.points_and_tool_c(self.q[idx])

    def observe(self) -> np.ndarray:
        """``(n, obs_dim)`` float32 observations (see the module docstring)."""
        if self.cfg.observation == "goal":
            return self._observe_goal()
        pts = self.pts
        obs = np.empty((self.n, OBS_DIM), np.float32)
        obs[:, 0] = self.t / self.cfg.max_steps
        obs[:, 1:7] = self.q
        obs[:, 7:13] = self.a
        obs[:, 13:16] = pts[:, 2]
        obs[:, 16:19] = self.target
        g = self.geometry
        wp = g.waypoint_c
        obs[:, 19] = self.passed
        obs[:, 20:26:2] = pts[:, :, 0] - wp[0]
        obs[:, 21:26:2] = np.hypot(pts[:, :, 1] - wp[1], pts[:, :, 2] - wp[2]) - g.opening_radius_m
        obs[:, 26:29] = wp
        return obs

    def _observe_goal(self) -> np.ndarray:
        pts = self.pts
        obs = np.empty((self.n, GOAL_OBS_DIM), np.float32)
        obs[:, 0:6] = self.q
        obs[:, 6:12] = self.a
        obs[:, 12:15] = pts[:, 2]
        g = self.geometry
        wp = g.waypoint_c
        obs[:, 15:18] = (self.target - g.target_site_c) @ self.seat_axes.T * 10.0
        e = (self.target - pts[:, 2]) @ self.seat_axes.T
        obs[:, 18:21] = e
        obs[:, 21:24] = np.clip(e / NEAR_POS_M, -1.0, 1.0)
        s, cos = orientation_error(self.rot, self.target_rot_c, self.seat_axes)
        obs[:, 24:27] = s
        obs[:, 27] = cos
        obs[:, 28:31] = np.clip(s / NEAR_ROT, -1.0, 1.0)
        obs[:, 31] = self.passed
        obs[:, 32:37:2] = pts[:, :, 0] - wp[0]
        obs[:, 33:38:2] = np.hypot(pts[:, :, 1] - wp[1], pts[:, :, 2] - wp[2]) - g.opening_radius_m
        return obs

    def succeeded(self, dist: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: within the success radius [m] (and angle, when set) of the target."""
        ok = dist < self.cfg.success_radius_m
        if self._cos_limit is not None:
            ok &= (np.einsum("ij,nij->n", self.target_rot_c, rot) - 1.0) / 2.0 > self._cos_limit
        return ok

    def step(self, actions: np.ndarray, with_reward: bool = True
             ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, dict]:
        """Advance every copy by one frame. Returns reward (n,), terminated (n,),
        truncated (n,) and per-batch info arrays (collided, success, distance [m], r1-r5).
        ``with_reward=False`` (a planner's rollout) skips the reward: None, and no r terms."""
        a = np.asarray(actions, float).reshape(self.n, 6)
        if not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1.0 + 1e-6):
            raise InvalidInputError("actions must be finite and within [-1, 1] (units of 1.19 deg)")
        q_new = self.q + a * self.cfg.max_step_rad
        out = np.any((q_new < self.lo) | (q_new > self.hi), axis=1)
        collided = out.copy()
        ok = ~out
        collided[ok] = self.checker.in_collision(q_new[ok])
        pts_new, rot_new = self.scene.points_and_tool_c(q_new)
        first = (passes_waypoint(self.pts[:, 2], pts_new[:, 2], self.geometry.waypoint_c,
                                 self.geometry.opening_radius_m) & ~self.passed)
        self.t = self.t + 1
        steps_left = self.cfg.max_steps - self.t
        dist = np.linalg.norm(self.target - pts_new[:, 2], axis=1)
        success = self.succeeded(dist, rot_new) & ~collided
        shaping = terms = None
        if with_reward and self.cfg.weights.orientation:
            _, rot_old = self.scene.points_and_tool_c(self.q)
            d_old = np.linalg.norm(self.target - self.pts[:, 2], axis=1)
            shaping = (orientation_potential(tool_angle_rad(rot_new, self.target_rot_c), dist)
                       - orientation_potential(tool_angle_rad(rot_old, self.target_rot_c), d_old))
        if with_reward:
            terms = reward(pts_new[:, 2], self.target, collided, first, steps_left, self.cfg.weights,
                           self.cfg.use_waypoint, success, shaping)
        self.q, self.a, self.pts, self.rot = q_new, a, pts_new, rot_new
        self.passed = self.passed | first
        terminated = success | collided
        truncated = (self.t >= self.cfg.max_steps) & ~terminated
        info = {"collided": collided, "success": success, "distance_m": dist, "passed": self.passed.copy()}
        if terms is None:
            return None, terminated, truncated, info
        info.update(r1=terms.r1, r2=terms.r2, r3=terms.r3, r4=terms.r4, r5=terms.r5)
        return terms.total, terminated, truncated, info


def record_states(actor, core: PassageCore, targets: np.ndarray, noise: float, rng: np.random.Generator,
                  every: int = 4) -> dict:
    """Roll ``actor`` (obs -> actions) from home to ``targets`` (k, 3) [m] on ``core`` (k
    copies) with Gaussian action noise ``noise``; every ``every``-th state before an
    episode's end (success, collision, time) as a start pool (see
    :meth:`PassageCore.set_start_pool`)."""
    n = len(targets)
    core.reset_idx(np.arange(n), targets)
    live = np.ones(n, bool)
    out: dict[str, list] = {f: [] for f in ("q", "a", "t", "passed", "target")}
    for step in range(core.cfg.max_steps):
        if step % every == 0:
            for f in out:
                out[f].append(getattr(core, f)[live].copy())
        a = np.clip(actor(core.observe()) + noise * rng.standard_normal((n, 6)), -1.0, 1.0)
        _, term, trunc, _ = core.step(a, with_reward=False)
        live &= ~(term | trunc)
        if not live.any():
            break
    return {f: np.concatenate(v) for f, v in out.items()}


def observation_space(config: EnvConfig | None = None) -> gym.spaces.Box:
    dim = OBS_DIM if config is None else config.obs_dim
    return gym.spaces.Box(-10.0, 10.0, (dim,), np.float32)


def action_space() -> gym.spaces.Box:
    return gym.spaces.Box(-1.0, 1.0, (6,), np.float32)


class ManwayEnv(gym.Env):
    """One copy of the passage MDP. ``reset(options={"target": p})`` fixes the target
    (3,) [m] in C; otherwise it is drawn from the region with the env's generator."""

    metadata = {"render_modes": []}

    def __init__(self, config: EnvConfig = EnvConfig()):
        self.config = config
        self.core = PassageCore(1, config)
        self.observation_space = observation_space(config)
        self.action_space = action_space()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.core.seed(seed)
        target = None
        if options and "target" in options:
            target = np.asarray(options["target"], float).reshape(1, 3)
        self.core.reset_idx(np.array([0]), target)
        return self.core.observe()[0], {}

    def step(self, action):
        rew, term, trunc, info = self.core.step(np.asarray(action, float)[None])
        obs = self.core.observe()[0]
        return obs, float(rew[0]), bool(term[0]), bool(trunc[0]), {k: v[0].item() for k, v in info.items()}
