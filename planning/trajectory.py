"""Verification and time parameterisation of joint paths before they reach the robot.

A path (K, 6) [rad] from any planner is (1) checked against the joint limits, (2) densely
interpolated (no joint moves more than ``max_step_rad`` between checked points) and every
point collision-checked with the safety margin by the twin's :class:`CollisionChecker`
(:meth:`~CollisionChecker.check_path`: the whole path at once, the same first colliding point
and minimum clearance as the point-by-point queries, ~10x faster),
(3) time-parameterised within the M1013 velocity limits (``VELOCITY_LIMITS_RAD_S`` times
``speed``) with a trapezoidal speed profile along the path, and (4) checked again on
the timed samples. Any failure raises :class:`twin.errors.VerificationError`; only a
:class:`VerifiedTrajectory` can be handed to :func:`execute`. The return trip is
:meth:`VerifiedTrajectory.reversed`, the same points in the reverse order, re-timed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.twin import constants as c
from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, VerificationError, check_finite

DEFAULT_MARGIN_M = 0.010
DEFAULT_MAX_STEP_RAD = 0.005
RAMP_S = 0.25  # time to reach full path speed (and to stop)


@dataclass(frozen=True)
class VerifiedTrajectory:
    """A verified, timed joint trajectory: ``times`` (K,) [s] from 0, ``qs`` (K, 6) [rad]."""

    times: np.ndarray
    qs: np.ndarray
    margin_m: float
    min_clearance_m: float
    path_length_rad: float

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def reversed(self, speed: float = 1.0) -> VerifiedTrajectory:
        """The return trip: the same verified points in reverse order, re-timed."""
        times = time_parameterize(self.qs[::-1], speed)
        return VerifiedTrajectory(times, self.qs[::-1].copy(), self.margin_m, self.min_clearance_m,
                                  self.path_length_rad)


def densify(path: np.ndarray, max_step_rad: float = DEFAULT_MAX_STEP_RAD) -> np.ndarray:
    """Linear joint-space interpolation of ``path`` (K, 6) [rad] so that consecutive points
    differ by at most ``max_step_rad`` in every joint; repeated points are dropped."""
    path = check_finite("path", path)
    if path.ndim != 2 or path.shape[1] != 6 or len(path) < 1:
        raise InvalidInputError(f"path must have shape (K, 6) with K >= 1, got {path.shape}")
    if not (0 < max_step_rad <= 0.1):
        raise InvalidInputError(f"max_step_rad must be in (0, 0.1] rad, got {max_step_rad}")
    keep = np.concatenate([[True], np.any(np.abs(np.diff(path, axis=0)) > 1e-12, axis=1)])
    path = path[keep]
    step = np.diff(path, axis=0)
    n = np.maximum(1, np.ceil(np.max(np.abs(step), axis=1, initial=0.0) / max_step_rad)).astype(int)
    seg = np.repeat(np.arange(len(step)), n)  # segment a -> b split into n steps: a + (k / n) (b - a)
    k = np.arange(1, len(seg) + 1) - np.repeat(np.cumsum(n) - n, n)
    s = (k / n[seg])[:, None]
    return np.concatenate([path[:1], path[:-1][seg] + s * step[seg]])


def time_parameterize(qs: np.ndarray, speed: float = 1.0, ramp_s: float = RAMP_S) -> np.ndarray:
    """Times (K,) [s] for the points ``qs`` (K, 6): each segment no faster than ``speed``
    (0, 1] of the velocity limits, with a linear ramp of the path speed over ``ramp_s`` at
    both ends (so the arm starts and stops smoothly)."""
    from manway.twin.twin import check_speed

    check_speed(speed)
    if len(qs) < 2:
        raise InvalidInputError("a trajectory needs at least 2 points")
    h = np.max(np.abs(np.diff(qs, axis=0)) / (c.VELOCITY_LIMITS_RAD_S * speed), axis=1)
    tau = np.concatenate([[0.0], np.cumsum(h)])  # time at full speed along the path
    total = tau[-1]
    if total <= 0:
        raise InvalidInputError("the trajectory does not move")
    ta = ramp_s
    if total >= ta:  # trapezoid in path speed: ramp up over ta, cruise, ramp down over ta
        t_end = total + ta
        up = tau <= ta / 2
        down = tau >= total - ta / 2
        t = tau + ta / 2
        t[up] = np.sqrt(2 * tau[up] * ta)
        t[down] = t_end - np.sqrt(2 * (total - tau[down]) * ta)
    else:  # triangle: peak path speed sqrt(total / ta)
        tp = np.sqrt(total * ta)
        t = np.where(tau <= total / 2, np.sqrt(2 * tau * ta), 2 * tp - np.sqrt(2 * np.clip(total - tau, 0, None) * ta))
    t[0] = 0.0
    return t


def verify(path: np.ndarray, checker: CollisionChecker, margin_m: float = DEFAULT_MARGIN_M,
           speed: float = 1.0, max_step_rad: float = DEFAULT_MAX_STEP_RAD) -> VerifiedTrajectory:
    """Verify and time a joint path (K, 6) [rad]; raises VerificationError naming the first
    point that is out of limits or in collision (within ``margin_m`` [m])."""
    path = check_finite("path", path)
    if path.ndim != 2 or path.shape[1] != 6 or len(path) < 2:
        raise InvalidInputError(f"path must have shape (K, 6) with K >= 2, got {path.shape}")
    lo, hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
    bad = np.argwhere((path < lo) | (path > hi))
    if bad.size:
        k, i = map(int, bad[0])
        raise VerificationError(f"point {k}: {c.ARM_JOINTS[i]} = {path[k, i]:.4f} rad is outside "
                                f"[{lo[i]:.4f}, {hi[i]:.4f}] rad")
    dense = densify(path, max_step_rad)
    saved = checker.margin_m
    checker.set_margin(margin_m)
    try:
        found = checker.check_path(dense)  # in_collision and min_clearance of the whole path at once
        if found.first_collision is not None:
            k = found.first_collision
            pairs = checker.contacts(dense[k])
            raise VerificationError(f"dense point {k} of {len(dense)} collides within {margin_m} m: "
                                    f"{pairs[:3]}")
        clearance = float(found.min_clearance_m)
    finally:
        checker.set_margin(saved)
    times = time_parameterize(dense, speed)
    vel = np.abs(np.diff(dense, axis=0)) / np.diff(times)[:, None]
    if np.any(vel > c.VELOCITY_LIMITS_RAD_S * speed * (1 + 1e-9)) or np.any(np.diff(times) <= 0):
        raise VerificationError("time parameterisation broke the velocity limits")  # defensive
    length = float(np.sum(np.linalg.norm(np.diff(dense, axis=0), axis=1)))
    return VerifiedTrajectory(times, dense, float(margin_m), clearance, length)


def execute(twin, traj: VerifiedTrajectory) -> float:
    """Hand a verified trajectory to the twin (``Twin.follow_trajectory``); its duration [s]."""
    if not isinstance(traj, VerifiedTrajectory):
        raise InvalidInputError(f"execute needs a VerifiedTrajectory, got {type(traj).__name__}")
    twin.follow_trajectory(traj.times, traj.qs)
    return traj.duration_s
