"""The paper's reward (Eqs. 18-21): r = w1 r1 + w2 r2 + w3 r3, batched over environments.

- ``r1 = -|p_target - p_TCP|`` [m], every step (the distance term);
- ``r2 = -1`` on the step that collides (or leaves the joint limits), else 0;
- ``r3 = +1`` on the one step of an episode where the TCP first *passes the waypoint*:
  its straight segment from ``p_TCP(t)`` to ``p_TCP(t+1)`` crosses the man-way plane
  (C frame x = :data:`PLANE_X_M`, the mid-plane of the front wall, through the
  centroidal waypoint) going inwards (+x), and the crossing point lies inside the
  opening (within :data:`OPENING_RADIUS_M` of the man-way axis). Later crossings earn
  nothing, so the policy cannot farm the waypoint.

Weights (Table 1 / Eq. 18): w1 = 2, w2 = 80, w3 = 100. ``collision_charges_remaining``
is this project's option against the collapse to colliding at once: when set, a collision
also charges the distance term for every step the episode would still have had, so an
early crash never costs less than staying alive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin import constants as c

PLANE_X_M = float(c.MANWAY_CENTER_C[0])
OPENING_RADIUS_M = c.MANWAY_DIAMETER_M / 2
WAYPOINT_C = np.asarray(c.MANWAY_CENTER_C, float)


@dataclass(frozen=True)
class RewardWeights:
    distance: float = 2.0
    collision: float = 80.0
    waypoint: float = 100.0
    collision_charges_remaining: bool = False


def passes_waypoint(p_prev: np.ndarray, p_next: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the TCP segment ``p_prev`` -> ``p_next`` ((N, 3) [m] in C) crosses
    the man-way plane inwards, inside the opening."""
    x0, x1 = p_prev[:, 0] - PLANE_X_M, p_next[:, 0] - PLANE_X_M
    crosses = (x0 < 0.0) & (x1 >= 0.0)
    s = np.where(crosses, -x0 / np.where(crosses, x1 - x0, 1.0), 0.0)
    hit = p_prev + s[:, None] * (p_next - p_prev)
    radial = np.hypot(hit[:, 1] - WAYPOINT_C[1], hit[:, 2] - WAYPOINT_C[2])
    return crosses & (radial < OPENING_RADIUS_M)


@dataclass(frozen=True)
class RewardTerms:
    r1: np.ndarray  # (N,) -distance [m]
    r2: np.ndarray  # (N,) -1 where collided
    r3: np.ndarray  # (N,) +1 where the waypoint is passed for the first time
    total: np.ndarray  # (N,)


def reward(p_tcp: np.ndarray, p_target: np.ndarray, collided: np.ndarray, first_pass: np.ndarray,
           steps_left: np.ndarray, w: RewardWeights = RewardWeights(), use_waypoint: bool = True
           ) -> RewardTerms:
    """Reward terms for a batch: ``p_tcp``, ``p_target`` (N, 3) [m]; ``collided`` and
    ``first_pass`` (N,) bool; ``steps_left`` (N,) steps the episode would still have had
    after this one (used only with ``collision_charges_remaining``)."""
    dist = np.linalg.norm(p_target - p_tcp, axis=1)
    r1 = -dist
    r2 = -collided.astype(float)
    r3 = (first_pass & use_waypoint).astype(float)
    total = w.distance * r1 + w.collision * r2 + w.waypoint * r3
    if w.collision_charges_remaining:
        total = total - collided * w.distance * dist * steps_left
    return RewardTerms(r1, r2, r3, total)
