"""Forward kinematics of the M1013 from its modified-DH table, vectorised over configurations.

All transforms are 4 x 4 homogeneous matrices in metres, in the arm base frame unless
stated. ``q`` is in radians, shape ``(6,)`` or ``(N, 6)``.
"""

from __future__ import annotations

import numpy as np

from manway.twin import constants as c

TOOL_FROM_FLANGE = np.eye(4)
TOOL_FROM_FLANGE[2, 3] = c.TCP_OFFSET_M


def _batch(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 6 or q.ndim not in (1, 2):
        raise ValueError(f"q must have shape (6,) or (N, 6), got {q.shape}")
    return q.reshape(-1, 6)


def link_transforms(q: np.ndarray) -> np.ndarray:
    """Frames 1..6 in the arm base frame: shape ``(N, 6, 4, 4)`` for ``q`` of shape (N, 6)."""
    qb = _batch(q)
    n = qb.shape[0]
    out = np.empty((n, 6, 4, 4))
    t = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    for i, (alpha, a, d, offset) in enumerate(c.DH_TABLE):
        th = qb[:, i] + offset
        ca, sa = np.cos(alpha), np.sin(alpha)
        ct, st = np.cos(th), np.sin(th)
        step = np.zeros((n, 4, 4))
        # Craig: RotX(alpha) TransX(a) RotZ(theta) TransZ(d)
        step[:, 0, 0], step[:, 0, 1], step[:, 0, 3] = ct, -st, a
        step[:, 1, 0], step[:, 1, 1], step[:, 1, 2], step[:, 1, 3] = st * ca, ct * ca, -sa, -sa * d
        step[:, 2, 0], step[:, 2, 1], step[:, 2, 2], step[:, 2, 3] = st * sa, ct * sa, ca, ca * d
        step[:, 3, 3] = 1.0
        t = t @ step
        out[:, i] = t
    return out


def flange_pose(q: np.ndarray) -> np.ndarray:
    """Flange frame (DH frame 6) in the arm base frame, ``(N, 4, 4)``."""
    return link_transforms(q)[:, 5]


def tcp_pose(q: np.ndarray) -> np.ndarray:
    """Tool centre point (suction cup faces) in the arm base frame, ``(N, 4, 4)``."""
    return flange_pose(q) @ TOOL_FROM_FLANGE
