"""Joint paths near contact for the whole-path query's tests: the committed passage policy's
passages to sampled targets, jittered by smooth offsets, and cut at a frame and stepped in
5 mrad steps in a random joint direction (into the rim, the wall or the seat, or away)."""

from __future__ import annotations

import numpy as np

from manway.planning import passage as ps
from manway.twin import constants as c


def passages(n: int, seed: int) -> list[np.ndarray]:
    """The policy's own frames (K, 6) [rad] from home to ``n`` targets of the documented region."""
    from manway.planning.ppo_planner import PolicyPlanner
    from manway.planning.train_policy import load_policy

    policy, cfg = load_policy("passage_dagger")
    planner = PolicyPlanner(policy, cfg, final_approach=False)
    return [planner.rollout(t).qs for t in ps.sample_targets(np.random.default_rng(seed), n)]


def jittered(path: np.ndarray, rng: np.random.Generator, amplitude_rad: float) -> np.ndarray:
    """``path`` plus an offset that varies smoothly along it (6 knots, each joint ~N(0, a))."""
    knots = rng.normal(0.0, amplitude_rad, (6, 6))
    s = np.linspace(0.0, 1.0, len(path))
    offset = np.stack([np.interp(s, np.linspace(0.0, 1.0, 6), knots[:, j]) for j in range(6)], axis=1)
    return _within_limits(path + offset)


def stepped(path: np.ndarray, rng: np.random.Generator, steps: int = 60) -> np.ndarray:
    """``path`` up to a frame in its middle, then ``steps`` steps of 5 mrad along a random
    joint direction."""
    j = int(rng.integers(len(path) // 3, 2 * len(path) // 3))
    u = rng.normal(size=6)
    u *= 0.005 / np.abs(u).max()
    return _within_limits(np.concatenate([path[: j + 1], path[j] + np.arange(1, steps + 1)[:, None] * u]))


def _within_limits(path: np.ndarray) -> np.ndarray:
    return np.clip(path, c.JOINT_LIMITS_RAD[:, 0] + 1e-6, c.JOINT_LIMITS_RAD[:, 1] - 1e-6)


def near_contact(paths: list[np.ndarray], seed: int) -> list[np.ndarray]:
    """For each passage: two jittered copies (10-40 mrad) and one stepped one."""
    rng = np.random.default_rng(seed)
    out = []
    for p in paths:
        out += [jittered(p, rng, rng.uniform(0.01, 0.04)), jittered(p, rng, rng.uniform(0.01, 0.04)),
                stepped(p, rng)]
    return out
