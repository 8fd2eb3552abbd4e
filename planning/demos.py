"""Demonstrations for the passage policy: clearance-optimised joint paths and a tracking expert.

With the held dam in the collision query the man-way is a narrow passage: from home a
straight joint-space line drives the dam 10 cm into the rim, and PPO from scratch at the
paper's settings passes the waypoint and then collides in every episode (the
``ppo_waypoint_paper`` record). The policy is therefore started from demonstrations:

- :func:`optimise_path`: a path home -> goal through ``n_vias`` joint-space via points,
  found by a (mu, lambda) evolution strategy that pushes every densely sampled point to at
  least ``clearance_m`` from the compartment (MuJoCo distances from the twin's own
  :class:`twin.collision.CollisionChecker`, held dam and self-collision included) while the
  path stays within ``max_frames`` frames of 1.19 deg;
- :class:`TrackingExpert`: the action that follows such a path from a nearby state, used to
  label states the learner visits (DAgger-style), so the cloned policy knows how to return
  to the path after its own errors.

Everything is in joint space [rad]; frames are the MDP's steps of at most ``max_step_rad``
per joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.twin.collision import CollisionChecker
from manway.twin.errors import InvalidInputError, check_finite


def densify(vias: np.ndarray, step_rad: float) -> np.ndarray:
    """``(M, 6)`` points along the polyline ``vias`` (K, 6) [rad], no joint moving more
    than ``step_rad`` between neighbours; the first and last via included."""
    vias = np.asarray(vias, float)
    pts = [vias[:1]]
    for a, b in zip(vias[:-1], vias[1:], strict=True):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / step_rad)))
        pts.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.concatenate(pts)


def path_frames(vias: np.ndarray, max_step_rad: float) -> float:
    """Frames [-] a polyline takes at full speed: each segment's largest joint travel over
    ``max_step_rad``, summed."""
    return float(np.sum(np.max(np.abs(np.diff(np.asarray(vias, float), axis=0)), axis=1)) / max_step_rad)


@dataclass(frozen=True)
class DemoPath:
    """``vias`` (K, 6) [rad] from start to goal; its smallest clearance [m] to the
    compartment (sampled every 0.03 rad), frames at full speed and self-collision count."""

    vias: np.ndarray
    min_clearance_m: float
    frames: float
    collisions: int

    def ok(self, clearance_m: float, max_frames: float) -> bool:
        return self.collisions == 0 and self.min_clearance_m >= clearance_m and self.frames <= max_frames


def score_path(checker: CollisionChecker, vias: np.ndarray, clearance_m: float, max_frames: float,
           max_step_rad: float) -> tuple[float, DemoPath]:
    """The search's cost of the polyline ``vias`` and its :class:`DemoPath` figures."""
    pts = densify(vias, 0.03)
    cl = checker.clearance(pts, max_distance_m=clearance_m + 0.03)
    coll = int(checker.in_collision(pts).sum())
    frames = path_frames(vias, max_step_rad)
    cost = (1e4 * float(np.sum(np.maximum(0.0, clearance_m - cl) ** 2)) + 50.0 * coll
            + 0.01 * max(0.0, frames - max_frames) ** 2)
    return cost, DemoPath(np.asarray(vias, float), float(cl.min()), frames, coll)


def optimise_path(checker: CollisionChecker, q_start: np.ndarray, q_goal: np.ndarray, *,
                  n_vias: int = 4, clearance_m: float = 0.03, max_frames: float = 240.0,
                  max_step_rad: float = float(np.deg2rad(1.19)), generations: int = 400,
                  population: int = 32, sigma_rad: float = 0.3, seed: int = 0,
                  init: np.ndarray | None = None) -> DemoPath:
    """The best path found from ``q_start`` to ``q_goal`` (6,) [rad] through ``n_vias``
    via points (see the module docstring). ``init`` (n_vias, 6) [rad] warm-starts the
    search (default: evenly spaced on the straight line). Stops early once every point
    has ``clearance_m`` [m] and the path fits ``max_frames``. Check :meth:`DemoPath.ok`:
    the search can fail."""
    qs = check_finite("q_start", q_start, (6,))
    qg = check_finite("q_goal", q_goal, (6,))
    if n_vias < 1 or population < 4 or generations < 1:
        raise InvalidInputError("n_vias >= 1, population >= 4 and generations >= 1 are required")
    if init is None:
        init = np.array([qs + (qg - qs) * (k + 1) / (n_vias + 1) for k in range(n_vias)])
    init = check_finite("init", init, (n_vias, 6))
    rng = np.random.default_rng(seed)

    def full(x: np.ndarray) -> np.ndarray:
        return np.vstack([qs, x.reshape(n_vias, 6), qg])

    mean = init.reshape(-1).copy()
    best_cost, best = score_path(checker, full(mean), clearance_m, max_frames, max_step_rad)
    sigma = sigma_rad
    for _ in range(generations):
        if best_cost == 0.0:
            break
        xs = mean + sigma * rng.standard_normal((population, mean.size))
        scored = [score_path(checker, full(x), clearance_m, max_frames, max_step_rad) for x in xs]
        order = np.argsort([s[0] for s in scored])
        mean = xs[order[: population // 4]].mean(axis=0)
        if scored[order[0]][0] < best_cost:
            best_cost, best = scored[order[0]]
        sigma *= 0.985
    return best


class TrackingExpert:
    """Follows demo paths, one per environment copy: ``paths[i]`` (M_i, 6) [rad] sampled
    at ``speed`` x the frame limit. The action at ``q`` aims at the path point after the
    nearest one within a window ahead of the progress so far (so a perturbed state is led
    back onto the path), in units of ``max_step_rad``, clipped to [-1, 1]."""

    def __init__(self, paths: list[np.ndarray], max_step_rad: float, window: int = 12):
        self.paths = [np.asarray(p, float) for p in paths]
        self.max_step_rad, self.window = float(max_step_rad), int(window)
        self.progress = np.zeros(len(paths), int)

    def reset(self, idx) -> None:
        self.progress[np.asarray(idx, int)] = 0

    def act(self, q: np.ndarray) -> np.ndarray:
        """Actions (n, 6) for the copies' joint angles ``q`` (n, 6) [rad]."""
        q = np.asarray(q, float)
        out = np.zeros_like(q)
        for i, p in enumerate(self.paths):
            lo = self.progress[i]
            seg = p[lo: lo + self.window]
            j = lo + int(np.argmin(np.max(np.abs(seg - q[i]), axis=1)))
            self.progress[i] = j
            aim = p[min(j + 1, len(p) - 1)]
            out[i] = np.clip((aim - q[i]) / self.max_step_rad, -1.0, 1.0)
        return out
