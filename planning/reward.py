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
early crash never costs less than staying alive. ``success`` (0 in the paper) pays
``r4 = +1`` on the step that ends an episode within the success radius: with the paper's
terms alone, reaching the target is worth only the distance penalty it saves
(2 x 0.01 m per remaining frame near it), so a policy that stops 15 mm short loses almost
nothing against one that risks the last centimetres. ``orientation`` (0 in the paper)
adds potential-based shaping on the tool's orientation near the target,
``w5 (phi(s') - phi(s))`` with ``phi = -theta * ramp(d)``: ``theta`` [rad] the angle
between the tool's rotation and the attach orientation, ``ramp`` rising from 0 at
:data:`ORIENT_RAMP_M` from the target to 1 at it. The position-only terms leave the held
dam's orientation free over the last centimetres, where it meets the seat plate; a
potential difference rewards turning it right without changing which policies are best.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.twin import constants as c

PLANE_X_M = float(c.MANWAY_CENTER_C[0])
OPENING_RADIUS_M = c.MANWAY_DIAMETER_M / 2
WAYPOINT_C = np.asarray(c.MANWAY_CENTER_C, float)
ORIENT_RAMP_M = 0.15


@dataclass(frozen=True)
class RewardWeights:
    distance: float = 2.0
    collision: float = 80.0
    waypoint: float = 100.0
    collision_charges_remaining: bool = False
    success: float = 0.0
    orientation: float = 0.0


def passes_waypoint(p_prev: np.ndarray, p_next: np.ndarray, waypoint_c: np.ndarray = WAYPOINT_C,
                    opening_radius_m: float = OPENING_RADIUS_M) -> np.ndarray:
    """``(N,)`` bool: the TCP segment ``p_prev`` -> ``p_next`` ((N, 3) [m] in C) crosses
    the man-way plane (x of ``waypoint_c``, the testbed's by default) inwards, inside the
    opening (``opening_radius_m`` of the man-way's axis)."""
    x0, x1 = p_prev[:, 0] - waypoint_c[0], p_next[:, 0] - waypoint_c[0]
    crosses = (x0 < 0.0) & (x1 >= 0.0)
    s = np.where(crosses, -x0 / np.where(crosses, x1 - x0, 1.0), 0.0)
    hit = p_prev + s[:, None] * (p_next - p_prev)
    radial = np.hypot(hit[:, 1] - waypoint_c[1], hit[:, 2] - waypoint_c[2])
    return crosses & (radial < opening_radius_m)


def orientation_potential(theta: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``phi = -theta * ramp(dist)``: ``theta`` (N,) [rad] the tool's angle from the attach
    orientation, ``dist`` (N,) [m] the TCP's distance to the target; 0 beyond
    :data:`ORIENT_RAMP_M`."""
    return -theta * np.clip(1.0 - dist / ORIENT_RAMP_M, 0.0, 1.0)


@dataclass(frozen=True)
class RewardTerms:
    r1: np.ndarray  # (N,) -distance [m]
    r2: np.ndarray  # (N,) -1 where collided
    r3: np.ndarray  # (N,) +1 where the waypoint is passed for the first time
    r4: np.ndarray  # (N,) +1 where the episode ends in success (weighted by ``success``)
    r5: np.ndarray  # (N,) orientation shaping phi(s') - phi(s) (weighted by ``orientation``)
    total: np.ndarray  # (N,)


def reward(p_tcp: np.ndarray, p_target: np.ndarray, collided: np.ndarray, first_pass: np.ndarray,
           steps_left: np.ndarray, w: RewardWeights = RewardWeights(), use_waypoint: bool = True,
           succeeded: np.ndarray | None = None, shaping: np.ndarray | None = None) -> RewardTerms:
    """Reward terms for a batch: ``p_tcp``, ``p_target`` (N, 3) [m]; ``collided`` and
    ``first_pass`` (N,) bool; ``steps_left`` (N,) steps the episode would still have had
    after this one (used only with ``collision_charges_remaining``); ``succeeded`` (N,)
    bool, the steps that end in success (None: none do); ``shaping`` (N,) the potential
    difference phi(s') - phi(s) of :func:`orientation_potential` (None: 0)."""
    dist = np.linalg.norm(p_target - p_tcp, axis=1)
    r1 = -dist
    r2 = -collided.astype(float)
    r3 = (first_pass & use_waypoint).astype(float)
    r4 = np.zeros_like(r1) if succeeded is None else succeeded.astype(float)
    r5 = np.zeros_like(r1) if shaping is None else np.asarray(shaping, float)
    total = w.distance * r1 + w.collision * r2 + w.waypoint * r3 + w.success * r4 + w.orientation * r5
    if w.collision_charges_remaining:
        total = total - collided * w.distance * dist * steps_left
    return RewardTerms(r1, r2, r3, r4, r5, total)
