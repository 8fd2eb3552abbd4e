"""The perceived compartment drawn over the camera's colour image (the hold after PERCEIVE).

The compartment's model points (its box surfaces, frame C) are placed at the perceived pose,
projected with the colour camera's intrinsics and pose, and drawn as dots: where they miss
the compartment in the image, the estimate is off. Points behind the camera or outside the
image are left out.
"""

from __future__ import annotations

import functools

import numpy as np

from manway.twin.camera import Intrinsics, transform_points

COLOR = (60, 230, 110)  # the 3D view's "model after ICP" green
SPACING_M = 0.02


@functools.lru_cache(maxsize=1)
def _model_points_c() -> np.ndarray:
    from manway.perception.estimator import default_model
    from manway.perception.icp import sample_compartment_model

    return np.asarray(sample_compartment_model(default_model(), SPACING_M).points)


def draw_model(color: np.ndarray, k: Intrinsics, t_world_cam: np.ndarray, t_world_c: np.ndarray,
               pts_c: np.ndarray | None = None, radius_px: int = 2) -> np.ndarray:
    """A copy of ``color`` (H, W, 3) uint8 with the model points ``pts_c`` (N, 3) [m, frame
    C] drawn at the compartment pose ``t_world_c`` (4 x 4), seen by the camera ``k`` at
    ``t_world_cam`` (4 x 4, OpenCV convention)."""
    from manway.perception.pnp import project_points

    pts_w = transform_points(t_world_c, _model_points_c() if pts_c is None else pts_c)
    uv, z = project_points(k, t_world_cam, pts_w)
    h, w = color.shape[:2]
    keep = (z > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    out = color.copy()
    u, v = uv[keep, 0].astype(int), uv[keep, 1].astype(int)
    for du in range(-radius_px + 1, radius_px):
        for dv in range(-radius_px + 1, radius_px):
            out[np.clip(v + dv, 0, h - 1), np.clip(u + du, 0, w - 1)] = COLOR
    return out
