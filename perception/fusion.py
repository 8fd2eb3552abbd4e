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

from twin.camera import RGBDFrame
from twin.errors import InvalidInputError

POSE_TOL_M = 1e-6  # the frames' depth-camera poses may differ by no more than this [m]


def fuse_depth(frames: list[RGBDFrame]) -> RGBDFrame:
    """One frame whose depth [m] is the per-pixel median of ``frames``' valid depths;
    colour, intrinsics and poses of the last frame. Raises InvalidInputError unless there
    are >= 2 frames of one shape taken from the same camera pose (within 1 um)."""
    if len(frames) < 2:
        raise InvalidInputError(f"depth fusion needs at least 2 frames, got {len(frames)}")
    ref = frames[-1]
    for f in frames:
        if f.depth.shape != ref.depth.shape:
            raise InvalidInputError(f"depth frames differ in shape: {f.depth.shape} vs {ref.depth.shape}")
        if np.max(np.abs(f.t_world_depth - ref.t_world_depth)) > POSE_TOL_M:
            raise InvalidInputError("depth fusion needs a camera standing still: the frames' poses differ")
    stack = np.stack([f.depth for f in frames]).astype(np.float32)
    valid = stack > 0
    masked = np.where(valid, stack, np.nan)
    with np.errstate(all="ignore"):
        med = np.nanmedian(masked, axis=0)
    keep = valid.sum(0) * 2 >= len(frames)
    depth = np.where(keep & np.isfinite(med), med, 0.0).astype(np.float32)
    return dataclasses.replace(ref, depth=depth)
