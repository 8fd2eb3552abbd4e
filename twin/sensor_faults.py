"""Sensor faults of the D435i that no residual of a fit can see, for tests, benchmarks and
the campaign: a depth bias and scale error, and a camera mounted off its calibrated pose
(the frame reports the kinematic pose while the image comes from the true one).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from manway.twin.camera import RGBDFrame
from manway.twin.errors import check_finite
from manway.twin.transforms import quat_to_mat


def biased_depth(frame: RGBDFrame, bias_m: float = 0.0, scale: float = 0.0) -> RGBDFrame:
    """``frame`` with every valid depth ``z`` read as ``(1 + scale) z + bias_m`` [m]."""
    bias_m, scale = check_finite("bias_m, scale", [bias_m, scale], (2,))
    d = np.where(frame.depth > 0, frame.depth * (1.0 + scale) + bias_m, 0.0).astype(np.float32)
    return dataclasses.replace(frame, depth=d)


def mount_error(rotation_deg: float, translation_m: float, rng: np.random.Generator) -> np.ndarray:
    """A mounting error (4 x 4, in the depth camera's frame) of the given size about a random
    axis and along a random direction."""
    ax = rng.normal(size=3)
    ax /= np.linalg.norm(ax)
    ang = np.radians(rotation_deg)
    t = np.eye(4)
    t[:3, :3] = quat_to_mat(np.array([np.cos(ang / 2), *(np.sin(ang / 2) * ax)]))
    d = rng.normal(size=3)
    t[:3, 3] = translation_m * d / np.linalg.norm(d)
    return t


def misreported_pose(frame: RGBDFrame, delta: np.ndarray) -> RGBDFrame:
    """``frame`` as a robot with a camera mounted off by ``delta`` (4 x 4, the true depth
    camera in the calibrated one's frame: ``T_true = T_reported @ delta``) sees it: the
    image from the true pose, the poses that the kinematics report."""
    delta = check_finite("delta", delta, (4, 4))
    t_d = frame.t_world_depth @ np.linalg.inv(delta)
    t_c = t_d @ np.linalg.inv(frame.t_world_depth) @ frame.t_world_color
    return dataclasses.replace(frame, t_world_depth=t_d, t_world_color=t_c)
