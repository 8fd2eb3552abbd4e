"""Temporal depth fusion: the per-pixel median of frames from a camera standing still.

The D435i's depth error is mostly per-frame stereo noise (the twin models it as
independent per pixel and frame, :func:`twin.camera.apply_depth_noise`), so the median
of N frames taken from one pose cuts it by about sqrt(2 N / pi); on the real camera a
spatially correlated part would remain, so the gain in the twin is an upper bound. Holes
(0) are left out of each pixel's median; a pixel valid in fewer than half the frames
stays a hole.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from manway.twin.camera import RGBDFrame
from manway.twin.errors import InvalidInputError

# The frames' depth-camera poses may differ by no more than this: a camera standing still
# on a servoed arm and a parked base still trembles by micrometres (the running twin shows
# it too); 0.5 mm and 0.5 mrad move a point at 4 m by at most 2.5 mm, a tenth of the stereo
# noise there, while any real motion between frames is far larger.
POSE_TOL_M = 5e-4  # [m]
POSE_TOL_RAD = 5e-4  # [rad]


def fuse_depth(frames: list[RGBDFrame]) -> RGBDFrame:
    """One frame whose depth [m] is the per-pixel median of ``frames``' valid depths;
    colour, intrinsics and poses of the last frame. Raises InvalidInputError unless there
    are >= 2 frames of one shape taken from the same camera pose (within
    :data:`POSE_TOL_M` and :data:`POSE_TOL_RAD`)."""
    if len(frames) < 2:
        raise InvalidInputError(f"depth fusion needs at least 2 frames, got {len(frames)}")
    ref = frames[-1]
    for f in frames:
        if f.depth.shape != ref.depth.shape:
            raise InvalidInputError(f"depth frames differ in shape: {f.depth.shape} vs {ref.depth.shape}")
        moved_m = float(np.linalg.norm(f.t_world_depth[:3, 3] - ref.t_world_depth[:3, 3]))
        rel = f.t_world_depth[:3, :3].T @ ref.t_world_depth[:3, :3]
        turned_rad = float(np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)))
        if moved_m > POSE_TOL_M or turned_rad > POSE_TOL_RAD:
            raise InvalidInputError(f"depth fusion needs a camera standing still: the frames' poses differ by "
                                    f"{moved_m * 1000:.2f} mm and {np.degrees(turned_rad):.3f} deg (at most "
                                    f"{POSE_TOL_M * 1000:.1f} mm and {np.degrees(POSE_TOL_RAD):.3f} deg)")
    stack = np.stack([f.depth for f in frames]).astype(np.float32)
    valid = stack > 0
    n = valid.sum(0)
    keep = n * 2 >= len(frames)
    depth = np.where(keep, valid_median(stack, valid, n), 0.0).astype(np.float32)
    return dataclasses.replace(ref, depth=depth)


def valid_median(stack: np.ndarray, valid: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Per-pixel median over axis 0 of ``stack`` (K x H x W) of the entries where ``valid``
    (``n`` = ``valid.sum(0)`` of them, >= 1 where the result is used; 0 gives an undefined
    value): ``np.nanmedian`` of the masked stack, the same values, about five times faster
    (one sort with the invalid entries last, then the middle one or the mean of the two)."""
    k = stack.shape[0]
    ordered = np.sort(np.where(valid, stack, np.inf), axis=0)
    lo = np.clip((n - 1) // 2, 0, k - 1)[None]
    hi = np.clip(n // 2, 0, k - 1)[None]
    a = np.take_along_axis(ordered, lo, 0)[0]
    b = np.take_along_axis(ordered, hi, 0)[0]
    return np.where(n > 0, (a + b) / np.float32(2.0), 0.0)
