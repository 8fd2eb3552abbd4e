"""Pose helpers: one convention, position [m] + unit quaternion wxyz, scalar first."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` in wxyz order."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion wxyz (w >= 0) of a rotation matrix ``(3, 3)``."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).reshape(9))
    return q if q[0] >= 0 else -q


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion wxyz of a rotation by ``yaw`` [rad] about +z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def planar(x: float, y: float, yaw: float) -> np.ndarray:
    """4 x 4 transform of a planar pose (x [m], y [m], yaw [rad])."""
    t = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    t[:2, :2] = [[c, -s], [s, c]]
    t[:2, 3] = x, y
    return t


def make_transform(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = quat_to_mat(quat_wxyz)
    t[:3, 3] = pos
    return t


def rotation_angle_deg(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Angle [deg] of the rotation taking ``r_a`` to ``r_b``."""
    cos = (np.trace(r_a.T @ r_b) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def yaw_of(rot: np.ndarray) -> float:
    """Heading [rad] of a rotation ``(3, 3)``: the angle of its x axis about +z, from +x."""
    r = np.asarray(rot, dtype=float)
    return float(np.arctan2(r[1, 0], r[0, 0]))


def planar_of(transform: np.ndarray) -> np.ndarray:
    """The planar pose (x [m], y [m], yaw [rad]) of a 4 x 4 pose: its translation on the
    floor and the heading of its x axis."""
    t = np.asarray(transform, dtype=float)
    return np.array([t[0, 3], t[1, 3], yaw_of(t[:3, :3])])


class PlanarError(NamedTuple):
    """How far apart two planar poses are: distance [m] on the floor and the absolute
    heading difference [deg], wrapped (never more than 180)."""

    translation_m: float
    yaw_deg: float


def planar_error(a, b) -> PlanarError:
    """The error between planar poses ``a`` and ``b`` (x [m], y [m], yaw [rad]), each
    ``(3,)``: ``|a_xy - b_xy|`` and ``|wrap(a_yaw - b_yaw)|`` in degrees, so that headings
    on either side of +-180 deg are close."""
    pa, pb = np.asarray(a, dtype=float).reshape(3), np.asarray(b, dtype=float).reshape(3)
    return PlanarError(float(np.hypot(*(pa[:2] - pb[:2]))), float(np.degrees(abs(wrap_angle(pa[2] - pb[2])))))
