"""Damped-least-squares inverse kinematics on the DH model (local, one solution).

Used to polish closed-form solutions and by tests that need the tool at a given pose.
Poses are 4 x 4 transforms of the TCP in the arm base frame [m].
"""

from __future__ import annotations

import numpy as np

from manway.twin import constants as c
from manway.twin.kinematics import TOOL_FROM_FLANGE, link_transforms


def tcp_jacobian(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP pose (4 x 4) and its geometric Jacobian (6 x 6: linear rows first) at ``q``."""
    frames = link_transforms(q)[0]
    tcp = frames[5] @ TOOL_FROM_FLANGE
    p = tcp[:3, 3]
    jac = np.zeros((6, 6))
    for i in range(6):
        z, o = frames[i][:3, 2], frames[i][:3, 3]
        jac[:3, i] = np.cross(z, p - o)
        jac[3:, i] = z
    return tcp, jac


def pose_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """6-vector (position [m], rotation vector [rad]) taking ``current`` to ``target``."""
    dp = target[:3, 3] - current[:3, 3]
    r = target[:3, :3] @ current[:3, :3].T
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    n = np.linalg.norm(axis)  # 2 sin(angle)
    # atan2, not arccos of the trace: arccos cannot resolve angles below ~2e-8 rad, which
    # kept the solver from its 1e-9 tolerance for targets in rotated frames
    angle = np.arctan2(n / 2, (np.trace(r) - 1) / 2)
    if n < 1e-15 and angle < 1.0:
        w = np.zeros(3)
    else:
        if n < 1e-9 and angle > 1.0:  # angle near pi: the axis from the symmetric part
            vals, vecs = np.linalg.eigh((r + np.eye(3)) / 2)
            axis = vecs[:, np.argmax(vals)]
            n = 1.0
        w = axis / n * angle
    return np.concatenate([dp, w])


def solve_ik_numeric(target: np.ndarray, q0: np.ndarray, iters: int = 200,
                     tol: float = 1e-9, damping: float = 1e-3) -> np.ndarray | None:
    """Joint angles [rad] putting the TCP at ``target`` (arm base frame), starting from
    ``q0``; None when it does not converge to ``tol`` or leaves the joint limits."""
    q = np.asarray(q0, float).copy()
    for _ in range(iters):
        tcp, jac = tcp_jacobian(q)
        e = pose_error(tcp, target)
        if np.linalg.norm(e) < tol:
            lo, hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
            return q if np.all((q >= lo) & (q <= hi)) else None
        dq = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), e)
        step = np.linalg.norm(dq)
        if step > 0.3:
            dq *= 0.3 / step
        q += dq
    return None
