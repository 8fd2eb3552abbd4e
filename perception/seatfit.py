"""The nozzle seat measured at close range: its face plane and two of its edges, from depth.

ATTACH backs the held dam off the seat a few centimetres and looks with the D435i in its
close-range mode (:func:`twin.camera.close_range_camera`, depth from 0.12 m). Beside the
dam the camera sees a band of the seat plate's face (0.34 x 0.28 m, :data:`twin.constants.SEAT_PLATE_HALF_M`)
and, beyond it, a drop of tens of centimetres to the floor: the plate's edges are depth edges.
:func:`fit_seat` fits, in the camera frame:

1. the face plane (least squares over the points within 1 cm of the prior's plane, inside
   its outline grown by 2 cm and outside the nozzle mouth's marking at its centre, refit
   twice on those within 2 mm);
2. the plate's outline in that plane: for each of the four edges the outermost face point
   in 5 mm bins along it; an edge counts where those extremes lie within 15 mm of the prior's
   edge over at least :data:`MIN_EDGE_SPAN_M`; a line fit to them (two passes, 1.5 mm
   rejection), moved outward by the pixels a surface loses beside a depth edge
   (:data:`twin.camera.EDGE_LOSS_PX`, plus half a pixel: the edge lies between the last
   surface pixel's centre and the next) at the edge's own scale;
3. the turn about the face normal from the longest of the long edges seen (``+y``/``-y``),
   the position across the long side from them, along it from a short edge where one is
   seen, else the prior's (ATTACH's prior is the pose chain: along the seat's long side it
   is the compartment's depth, which PERCEIVE fits on the front wall's plane, ~1 mm).

The seat's pose (4 x 4, camera frame; z the face normal out of the plate, x its long side)
comes back with what it rests on (points, plane rms, the edges and their spans). Raises
NotFoundError when the face or a long edge is not seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from manway.twin import constants as c
from manway.twin.camera import EDGE_LOSS_PX, Intrinsics
from manway.twin.errors import NotFoundError, check_finite

MIN_FACE_POINTS = 2000
# The nozzle's mouth is marked on the face's centre, 1 mm proud, 70 mm in radius: points within
# this of the prior's centre stay out of the plane (an off-centre view of it tilted the plane 0.22 deg)
MOUTH_EXCLUDE_M = 0.085
MIN_EDGE_SPAN_M = 0.04
BIN_M = 0.005


@dataclass(frozen=True)
class SeatFit:
    """The seat face's pose ``t_cam_seat`` (4 x 4, camera frame), the face points used and
    their rms from the plane [m], and per edge seen its span [m] (``"+x"`` ... ``"-y"``)."""

    t_cam_seat: np.ndarray
    points: int
    plane_rms_m: float
    edges: dict[str, float]


def _plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = pts.mean(axis=0)
    n = np.linalg.svd(pts - centre, full_matrices=False)[2][2]
    return centre, n


def _edge_shift_m(p_cam: np.ndarray, out_cam: np.ndarray, k: Intrinsics) -> float:
    """How far [m] the outermost surface point lies inside a depth edge at ``p_cam`` (3,)
    whose outward in-plane direction is ``out_cam`` (3,): the lost pixels for the side the
    surface lies on, plus half a pixel, at the local scale of the image."""
    def pix(p):
        return np.array([k.fx * p[0] / p[2], k.fy * p[1] / p[2]])

    g = (pix(p_cam + 1e-3 * out_cam) - pix(p_cam)) / 1e-3  # pixels per metre along the outward direction
    size = float(np.linalg.norm(g))
    if size < 1e-6:
        return 0.0
    gu, gv = g / size
    left, right, above, below = EDGE_LOSS_PX
    # the surface lies opposite the outward direction: outward +u -> surface on the left
    lost = abs(gu) * (left if gu > 0 else right) + abs(gv) * (above if gv > 0 else below)
    return (lost + 0.5) / size


def _line(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """b = slope a + intercept, least squares, refit without residuals beyond 1.5 mm."""
    keep = np.ones(len(a), bool)
    for _ in range(2):
        slope, icpt = np.polyfit(a[keep], b[keep], 1)
        keep = np.abs(b - (slope * a + icpt)) < 0.0015
        if keep.sum() < 4:
            break
    return float(slope), float(icpt)


def fit_seat(points_cam: np.ndarray, k: Intrinsics, prior_cam: np.ndarray) -> SeatFit:
    """The seat face's pose in the camera frame from depth points ``points_cam`` (N, 3) [m]
    of a frame with intrinsics ``k``, near the ``prior_cam`` pose (4 x 4: within ~1 cm and
    a few degrees); see the module docstring."""
    pts = check_finite("points_cam", points_cam)
    prior = check_finite("prior_cam", prior_cam, (4, 4))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise NotFoundError(f"points_cam must have shape (N, 3), got {pts.shape}")
    hx, hy = c.SEAT_PLATE_HALF_M
    r0, p0 = prior[:3, :3], prior[:3, 3]
    loc = (pts - p0) @ r0
    sel = pts[(np.abs(loc[:, 2]) < 0.010) & (np.abs(loc[:, 0]) < hx + 0.02) & (np.abs(loc[:, 1]) < hy + 0.02)
              & (np.hypot(loc[:, 0], loc[:, 1]) > MOUTH_EXCLUDE_M)]
    if len(sel) < MIN_FACE_POINTS:
        raise NotFoundError(f"the seat's face is not seen: {len(sel)} depth points near it, at least "
                            f"{MIN_FACE_POINTS} needed")
    face = sel
    for _ in range(3):
        centre, n = _plane(face)
        d = (sel - centre) @ n
        face = sel[np.abs(d) < 0.002]
    centre, n = _plane(face)
    if n @ r0[:, 2] < 0:
        n = -n
    rms = float(np.sqrt(np.mean(((face - centre) @ n) ** 2)))
    x = r0[:, 0] - (r0[:, 0] @ n) * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    origin = p0 + ((centre - p0) @ n) * n
    uv = (face - origin) @ np.stack([x, y], axis=1)
    axes = np.stack([x, y], axis=1)
    u_px, v_px = k.fx * face[:, 0] / face[:, 2] + k.cx, k.fy * face[:, 1] / face[:, 2] + k.cy
    inner = (u_px > 2) & (u_px < k.width - 3) & (v_px > 2) & (v_px < k.height - 3)  # not cut by the image's border
    found: dict[str, tuple[float, float, float]] = {}  # edge: (slope, intercept, span)
    for name, across, sign, half, half_along in (("+x", 0, 1, hx, hy), ("-x", 0, -1, hx, hy),
                                                 ("+y", 1, 1, hy, hx), ("-y", 1, -1, hy, hx)):
        along = 1 - across
        near = (sign * uv[:, across] > half - 0.02) & (np.abs(uv[:, along]) < half_along - 0.01)
        if near.sum() < 20:
            continue
        a, b = uv[near, along], sign * uv[near, across]
        bins = np.floor(a / BIN_M).astype(int)
        order = np.lexsort((b, bins))
        last = np.r_[np.flatnonzero(np.diff(bins[order])), len(order) - 1]
        ea, eb = a[order][last], b[order][last]  # the outermost point per bin
        ok = (np.abs(eb - half) < 0.015) & inner[near][order][last]
        ea, eb = ea[ok], eb[ok]
        if len(ea) < 6 or ea.max() - ea.min() < MIN_EDGE_SPAN_M:
            continue
        slope, icpt = _line(ea, eb)
        mid = origin + axes @ np.where(np.arange(2) == across, sign * icpt, float(np.median(ea)))
        out = sign * axes[:, across]
        icpt += _edge_shift_m(mid, out, k)
        found[name] = (slope, icpt, float(ea.max() - ea.min()))
    xs = [e for e in found if e[1] == "x"]
    ys = [e for e in found if e[1] == "y"]
    if not ys:
        raise NotFoundError(f"the seat plate's long edge is not seen (edges seen: {sorted(found) or 'none'})")
    # the turn about the normal: the +y edge (b = hy + theta a), the -y edge (-b = -hy + theta a,
    # so b = hy - theta a), the +x edge (b = hx - theta a), the -x edge (b = hx + theta a)
    turn_sign = {"+y": 1.0, "-y": -1.0, "+x": -1.0, "-x": 1.0}
    best = max(ys, key=lambda e: found[e][2])
    theta = turn_sign[best] * found[best][0]
    # the offsets: an edge's intercept is half + sign * offset; along the long side the
    # prior's where no short edge is seen
    off = {"x": 0.0}
    for axis, names in (("x", xs), ("y", ys)):
        if not names:
            continue
        vals = [(1.0 if e[0] == "+" else -1.0) * (found[e][1] - (hx if axis == "x" else hy)) for e in names]
        off[axis] = float(np.average(vals, weights=[found[e][2] for e in names]))
    ct, st = np.cos(theta), np.sin(theta)
    xr, yr = ct * x + st * y, -st * x + ct * y
    t = np.eye(4)
    t[:3, :3] = np.stack([xr, yr, n], axis=1)
    t[:3, 3] = origin + off["x"] * x + off["y"] * y
    return SeatFit(t, int(len(face)), rms, {e: round(found[e][2], 4) for e in found})
