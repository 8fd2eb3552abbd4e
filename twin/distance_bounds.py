"""Lower bounds on the distances between MuJoCo primitive geoms, vectorised over many pairs.

Each function takes arrays of M geom frames (centres ``(M, 3)`` [m], rotations ``(M, 3, 3)``
whose columns are the geom's axes, MuJoCo ``geom_size`` rows ``(M, 3)`` [m]) and returns
``(M,)`` numbers [m] that are never above the true signed distance (``mj_geomDistance``):
what :mod:`twin.path_collision` needs to rule pairs out before it measures the rest exactly.
Where a shape is only bounded (a cylinder as its capsule, a mesh as its bounding sphere) the
bound stays valid and is looser.
"""

from __future__ import annotations

import mujoco
import numpy as np

G = mujoco.mjtGeom
PLANE, SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX = (int(G.mjGEOM_PLANE), int(G.mjGEOM_SPHERE),
                                                    int(G.mjGEOM_CAPSULE), int(G.mjGEOM_ELLIPSOID),
                                                    int(G.mjGEOM_CYLINDER), int(G.mjGEOM_BOX))
AXIAL = (CAPSULE, CYLINDER)  # a segment along z (half-length size[1]) grown by size[0]
COVER_SPACING_M = 0.04  # sphere centres along an axial geom's segment at most this far apart


def bounding_radius(gtype: np.ndarray, size: np.ndarray, rbound: np.ndarray) -> np.ndarray:
    """``(M,)`` radius [m] of a sphere about each geom's centre that holds it, from its size
    (so a resized geom is bounded as it is now); MuJoCo's ``geom_rbound`` for meshes and the
    like, ``inf`` for planes."""
    r = np.asarray(rbound, float).copy()
    s = np.asarray(size, float)
    r[gtype == SPHERE] = s[gtype == SPHERE, 0]
    cap = gtype == CAPSULE
    r[cap] = s[cap, 0] + s[cap, 1]
    cyl = gtype == CYLINDER
    r[cyl] = np.hypot(s[cyl, 0], s[cyl, 1])
    box = gtype == BOX
    r[box] = np.linalg.norm(s[box], axis=1)
    ell = gtype == ELLIPSOID
    r[ell] = s[ell].max(axis=1)
    r[gtype == PLANE] = np.inf
    return r


def cover(gtype: int, size: np.ndarray, spacing_m: float = COVER_SPACING_M) -> tuple[np.ndarray, float]:
    """Spheres that hold an axial geom (capsule, cylinder): centres ``(n, 3)`` [m] in the geom's
    frame, both ends of its segment included and at most ``spacing_m`` apart, and their common
    radius [m], sqrt(r^2 + (s/2)^2) for a spacing s (a point of the geom is within r of the
    segment, and the segment's points within s/2 of a centre along it). A sphere is its own
    cover."""
    if gtype == SPHERE:
        return np.zeros((1, 3)), float(size[0])
    if gtype not in AXIAL:
        raise ValueError(f"no sphere cover for geom type {gtype}")
    r, h = float(size[0]), float(size[1])
    n = max(2, int(np.ceil(2.0 * h / spacing_m)) + 1)
    step = 2.0 * h / (n - 1)
    centres = np.zeros((n, 3))
    centres[:, 2] = np.linspace(-h, h, n)
    return centres, float(np.hypot(r, step / 2.0))


def point_box(points: np.ndarray, pos: np.ndarray, rot: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``(M,)`` distance [m] from points ``(M, 3)`` to boxes (centres ``pos``, rotations ``rot``,
    half-sizes ``half``), 0 inside."""
    local = np.abs(np.einsum("mi,mij->mj", points - pos, rot)) - half
    np.maximum(local, 0.0, out=local)
    return np.sqrt(np.einsum("mj,mj->m", local, local))


def segment_box(centre: np.ndarray, axis: np.ndarray, half_length: np.ndarray, pos: np.ndarray, rot: np.ndarray,
                half: np.ndarray) -> np.ndarray:
    """``(M,)`` distance [m] from segments (centres ``(M, 3)``, unit ``axis`` ``(M, 3)``,
    ``half_length`` ``(M,)``) to boxes, 0 where they meet, exact: in the box's frame each
    coordinate of the point at ``t`` along the segment is above its slab, below it or inside
    over pieces of ``t`` split where it crosses a face, so on each piece the squared distance is
    a quadratic in ``t``; the least of its clamped minima over the (at most 7) pieces is the
    distance (the distance is convex in ``t``)."""
    c = np.einsum("mi,mij->mj", centre - pos, rot)  # in the boxes' frames
    u = np.einsum("mi,mij->mj", axis, rot)
    h = np.asarray(half_length, float)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.concatenate([(half - c) / u, (-half - c) / u], axis=1)  # where a coordinate meets a face
    cross = np.clip(np.where(np.isfinite(cross), cross, -h), -h, h)
    knots = np.sort(np.concatenate([-h, cross, h], axis=1), axis=1)  # (M, 8)
    lo, hi = knots[:, :-1], knots[:, 1:]
    mid = c[:, None, :] + (0.5 * (lo + hi))[..., None] * u[:, None, :]  # (M, 7, 3)
    side = (mid > half[:, None, :]).astype(float) - (mid < -half[:, None, :])  # +1 above, -1 below, 0 inside
    a = side * c[:, None, :] - np.abs(side) * half[:, None, :]  # outside distance a + b t on the piece
    b = side * u[:, None, :]
    num, den = -np.einsum("mki,mki->mk", a, b), np.einsum("mki,mki->mk", b, b)
    t = np.clip(np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), lo), lo, hi)
    out = np.abs(c[:, None, :] + t[..., None] * u[:, None, :]) - half[:, None, :]
    np.maximum(out, 0.0, out=out)
    return np.sqrt(np.einsum("mki,mki->mk", out, out)).min(axis=1)


def box_box(pa: np.ndarray, ra: np.ndarray, ha: np.ndarray,
            pb: np.ndarray, rb: np.ndarray, hb: np.ndarray) -> np.ndarray:
    """``(M,)`` the largest gap [m] between two boxes along the 15 axes of the separating-axis
    test (the faces of both, the cross products of their edges): a lower bound on their
    distance when apart (the projection onto a unit axis shortens every segment), equal to
    it when the nearest features are a face or two edges, and minus the depth of the
    overlap when they overlap (the least overlap over those axes is the penetration depth
    of two boxes). Axes from near-parallel edges are left out, which only lowers the bound."""
    c = np.einsum("mki,mkj->mij", ra, rb)  # a_i . b_j
    ac = np.abs(c) + 1e-12
    t = np.einsum("mk,mki->mi", pb - pa, ra)  # centre offset in A's frame
    gaps = [np.abs(t) - ha - np.einsum("mij,mj->mi", ac, hb),  # A's faces
            np.abs(np.einsum("mi,mij->mj", t, c)) - np.einsum("mi,mij->mj", ha, ac) - hb]  # B's faces
    best = np.maximum(gaps[0].max(axis=1), gaps[1].max(axis=1))
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            norm = np.sqrt(np.maximum(1.0 - c[:, i, j] ** 2, 0.0))
            proj = np.abs(t[:, i2] * c[:, i1, j] - t[:, i1] * c[:, i2, j])
            rad = (ha[:, i1] * ac[:, i2, j] + ha[:, i2] * ac[:, i1, j]
                   + hb[:, j1] * ac[:, i, j2] + hb[:, j2] * ac[:, i, j1])
            ok = norm > 1e-6
            gap = np.where(ok, (proj - rad) / np.where(ok, norm, 1.0), -np.inf)
            np.maximum(best, gap, out=best)
    return best


def segment_segment(c1: np.ndarray, u1: np.ndarray, h1: np.ndarray,
                    c2: np.ndarray, u2: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """``(M,)`` distance [m] between segments (centres ``c``, unit directions ``u``, half-lengths
    ``h``), exact: the clamped closest points (Ericson, Real-Time Collision Detection 5.1.9)."""
    r = c1 - c2
    b = np.einsum("mi,mi->m", u1, u2)
    cc = np.einsum("mi,mi->m", u1, r)
    f = np.einsum("mi,mi->m", u2, r)
    denom = 1.0 - b * b
    par = denom < 1e-12
    s = np.clip(np.where(par, 0.0, (b * f - cc) / np.where(par, 1.0, denom)), -h1, h1)
    t = b * s + f
    tc = np.clip(t, -h2, h2)
    s = np.where(t != tc, np.clip(b * tc - cc, -h1, h1), s)
    gap = r + s[:, None] * u1 - tc[:, None] * u2
    return np.sqrt(np.einsum("mi,mi->m", gap, gap))


def half_space(pos: np.ndarray, rot: np.ndarray, gtype: np.ndarray, size: np.ndarray, radius: np.ndarray,
               plane_pos: np.ndarray, plane_normal: np.ndarray) -> np.ndarray:
    """``(M,)`` signed distance [m] of geoms above MuJoCo planes (the half-space under a plane
    is solid): exact for spheres, capsules, cylinders and boxes, the bounding sphere
    (``radius``) for the rest."""
    n = plane_normal
    height = np.einsum("mi,mi->m", pos - plane_pos, n)
    along = np.abs(np.einsum("mi,mij->mj", n, rot))  # |n . axis_k|
    out = height - radius
    box = gtype == BOX
    out[box] = height[box] - np.einsum("mj,mj->m", along[box], size[box])
    cap = gtype == CAPSULE
    out[cap] = height[cap] - along[cap, 2] * size[cap, 1] - size[cap, 0]
    cyl = gtype == CYLINDER
    out[cyl] = (height[cyl] - along[cyl, 2] * size[cyl, 1]
                - size[cyl, 0] * np.sqrt(np.maximum(1.0 - along[cyl, 2] ** 2, 0.0)))
    sph = gtype == SPHERE
    out[sph] = height[sph] - size[sph, 0]
    return out
