"""Where the 3D view's camera stands: fitted so the robot and what the phase works on are in
the picture, wherever the base has driven.

A framing is a viewing direction (set in the compartment's frame, so it turns with the
compartment) and the points that must be seen: the robot's bodies (each padded to a sphere)
and the phase's focus (the man-way, the dam's stand, the compartment's front). :func:`fit`
puts the camera on that direction just far enough back for every point to lie inside the
view's field, with a margin; :func:`in_view` says whether points are still inside a view,
which is how the view follows the base (:mod:`server.view.feed`: re-fitted once the robot
nears the edge).

Units: metres, radians; world frame, +z up (viser's up direction for this scene).
"""

from __future__ import annotations

import numpy as np

FOV_Y_RAD = np.radians(50.0)  # the view's vertical field (set on viser's initial camera)
ASPECT = 1.5  # width / height assumed when no browser has reported its own (the 1024 px layout: ~1.67)
MARGIN = 0.15  # of the half-field kept free at each edge
PAD_M = 0.18  # radius around each robot body's origin that must be in view (the links' bulk)
MIN_DISTANCE_M = 1.6
UP = np.array([0.0, 0.0, 1.0])

# the direction the camera looks along, in (into the compartment x_C, across the wall y_C, up z)
DIRECTIONS = {"cell": (0.75, 0.9, -0.9), "perceive": (0.6, 1.8, -1.0), "stand": (1.3, 0.9, -0.9),
              "manway": (1.7, 1.5, -0.8)}
NAMES = tuple(DIRECTIONS)


def _basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) unit vectors of a camera looking along ``direction`` (3,) with +z up."""
    f = np.asarray(direction, float)
    f = f / np.linalg.norm(f)
    r = np.cross(f, UP)
    if np.linalg.norm(r) < 1e-6:  # straight down or up: any right will do
        r = np.array([1.0, 0.0, 0.0])
    r = r / np.linalg.norm(r)
    return f, r, np.cross(r, f)


def view_direction(name: str, t_world_c: np.ndarray) -> np.ndarray:
    """The unit direction [world] a framing looks along, for a compartment at ``t_world_c`` (4 x 4)."""
    if name not in DIRECTIONS:
        raise ValueError(f"framing {name!r}: expected one of {', '.join(NAMES)}")
    a, b, z = DIRECTIONS[name]
    d = a * t_world_c[:3, 0] + b * t_world_c[:3, 1] + np.array([0.0, 0.0, z])
    return d / np.linalg.norm(d)


def fit(points_w: np.ndarray, direction: np.ndarray, pad_m: np.ndarray | float = 0.0, fov_y_rad: float = FOV_Y_RAD,
        aspect: float = ASPECT, margin: float = MARGIN,
        min_distance_m: float = MIN_DISTANCE_M) -> tuple[np.ndarray, np.ndarray]:
    """Camera (position, look-at) [m, world] looking along ``direction`` at the middle of
    ``points_w`` (N, 3) [m], back just far enough that every point, grown by its ``pad_m``
    (scalar or (N,)) [m], lies inside ``1 - margin`` of the half-field of a view of vertical
    field ``fov_y_rad`` and width/height ``aspect``."""
    p = np.asarray(points_w, float).reshape(-1, 3)
    if not len(p) or not np.all(np.isfinite(p)):
        raise ValueError("points_w: expected finite (N, 3) points, N >= 1")
    pad = np.broadcast_to(np.asarray(pad_m, float), (len(p),))
    f, r, u = _basis(direction)
    centre = (p.min(0) + p.max(0)) / 2
    rel = p - centre
    ty = np.tan(fov_y_rad / 2) * (1 - margin)
    tx = np.tan(fov_y_rad / 2) * aspect * (1 - margin)
    # a point at depth z = dist + rel.f is inside when |rel.r| + pad <= tx z (and the same in y)
    need = np.maximum((np.abs(rel @ r) + pad) / tx, (np.abs(rel @ u) + pad) / ty) - rel @ f + pad
    dist = max(min_distance_m, float(need.max()))
    return centre - dist * f, centre


def project(position: np.ndarray, look_at: np.ndarray, points_w: np.ndarray, fov_y_rad: float = FOV_Y_RAD,
            aspect: float = ASPECT) -> tuple[np.ndarray, np.ndarray]:
    """Normalised view coordinates (N, 2) of ``points_w`` (N, 3) [m] (-1..1 across the
    width and the height, +y up) and their depth (N,) [m] in front of the camera."""
    f, r, u = _basis(np.asarray(look_at, float) - np.asarray(position, float))
    rel = np.asarray(points_w, float).reshape(-1, 3) - np.asarray(position, float)
    z = rel @ f
    safe = np.where(z > 1e-9, z, 1e-9)
    t = np.tan(fov_y_rad / 2)
    return np.stack([(rel @ r) / (safe * t * aspect), (rel @ u) / (safe * t)], 1), z


def in_view(position: np.ndarray, look_at: np.ndarray, points_w: np.ndarray, inset: float = 0.0,
            fov_y_rad: float = FOV_Y_RAD, aspect: float = ASPECT) -> np.ndarray:
    """Whether each point (N,) is in front of the camera and inside ``1 - inset`` of the view."""
    uv, z = project(position, look_at, points_w, fov_y_rad, aspect)
    return (z > 0.05) & np.all(np.abs(uv) <= 1 - inset, axis=1)


def focus_points(name: str, t_world_c: np.ndarray) -> np.ndarray:
    """What a framing shows besides the robot (K, 3) [m, world]: ``cell`` and ``perceive`` the
    man-way and the compartment's front, ``stand`` the dam's stand, ``manway`` the man-way."""
    from manway.twin import constants as c

    def w(p_c) -> np.ndarray:
        return t_world_c[:3, :3] @ np.asarray(p_c, float) + t_world_c[:3, 3]

    manway = w(c.MANWAY_CENTER_C)
    if name == "stand":
        return np.array([w([*c.STAND_CENTER_C, c.STAND_SIZE_M[2]]), w([*c.STAND_CENTER_C, 0.0])])
    if name == "manway":
        return np.array([manway, w(c.MANWAY_CENTER_C + [0.3, 0.0, 0.0])])
    if name in ("cell", "perceive"):
        return np.array([manway, w([0.0, -0.6, 0.2]), w([0.0, 0.6, 0.2])])
    raise ValueError(f"framing {name!r}: expected one of {', '.join(NAMES)}")
