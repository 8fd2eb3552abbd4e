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


# --- the plant model over the design (the 3D view) ----------------------------------------
# calm, per ISA-101: the design in mid grey, the as-built estimate as a light grey outline
# and the collision model (the opening verified on) a thin dark grey one; nothing saturated
DESIGN_GREY, AS_BUILT_GREY, COLLISION_GREY = (130, 136, 145), (215, 218, 224), (95, 100, 108)
RING_POINTS = 72
RING_PROUD_M = 0.006  # the rings drawn this far in front of the wall (its rim flange is 3 mm proud)


def plant_label(plant) -> str:
    """The man-way as the run knows it against the design (:meth:`PlantModel.describe`)."""
    return plant.describe()


def plant_rings(plant, t_world_c: np.ndarray) -> list[tuple[str, np.ndarray, tuple[int, int, int]]]:
    """The man-way's rings to draw, ``(name, points (K, 3) [m, world] of a closed ring, colour)``:
    the design's opening, the as-built estimate (where measured) and the collision model's
    opening, on the front face of the compartment at ``t_world_c`` (4 x 4)."""
    from manway.twin import constants as c

    ang = np.linspace(0.0, 2 * np.pi, RING_POINTS + 1)

    def ring(y0, z0, r):
        pts_c = np.column_stack([np.full_like(ang, -RING_PROUD_M), y0 + r * np.cos(ang), z0 + r * np.sin(ang)])
        return transform_points(t_world_c, pts_c)

    y, z = plant.manway_y_m.value, plant.manway_z_m.value
    out = [("design", ring(0.0, float(c.MANWAY_CENTER_C[2]), c.MANWAY_DIAMETER_M / 2), DESIGN_GREY)]
    if plant.manway_diameter_m.source != "design" or plant.manway_z_m.source != "design":
        out.append(("as-built", ring(y, z, plant.manway_diameter_m.value / 2), AS_BUILT_GREY))
    out.append(("collision model", ring(y, z, plant.opening_diameter_m / 2), COLLISION_GREY))
    return out
