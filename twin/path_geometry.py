"""A path's geometry for :mod:`twin.path_collision`: the moving robot geoms' frames at every
point, their cover spheres and the spheres that hold those over chunks of points, the
obstacles as they stand, and the lower bounds on pair distances built from them
(:mod:`twin.distance_bounds`). Everything is read from the checker's model and data at each
query (covers are kept while the robot's geom sizes stay the same)."""

from __future__ import annotations

import mujoco
import numpy as np

from manway.twin import distance_bounds as db
from manway.twin.path_pairs import Pairs, kinematics_for

LEVELS = (64, 8)  # chunk sizes [points] above single points
BOX_SPACING_M = 0.06  # grid of a box's cover spheres
NONE, SAT, PLANE, SEGMENT = 0, 1, 2, 3  # the finer bound of an environment pair at a point


def _box_cover(size: np.ndarray) -> tuple[np.ndarray, float]:
    """Spheres holding a box: centres of a grid of cells at most :data:`BOX_SPACING_M` wide, the
    radius half a cell's diagonal."""
    n = np.maximum(1, np.ceil(2.0 * size / BOX_SPACING_M)).astype(int)
    cell = 2.0 * size / n
    axes = [-size[k] + cell[k] * (np.arange(n[k]) + 0.5) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid, float(0.5 * np.linalg.norm(cell))


def _chunk_spheres(centres: np.ndarray, radius: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (N, S, 3), radii (S,) or (N, S)) over chunks of ``size`` consecutive
    points: one sphere per chunk holding all of them, centred on their mean: ``(C, S, 3)``,
    ``(C, S)``."""
    n = len(centres)
    c = -(-n // size)
    if c * size != n:
        centres = np.concatenate([centres, np.repeat(centres[-1:], c * size - n, axis=0)])
        if radius.ndim == 2:
            radius = np.concatenate([radius, np.repeat(radius[-1:], c * size - n, axis=0)])
    pad = centres.reshape(c, size, -1, 3)
    mid = pad.mean(axis=1)
    dev = pad - mid[:, None]
    dist = np.sqrt(np.einsum("cksi,cksi->cks", dev, dev))
    if radius.ndim == 2:
        return mid, (dist + radius.reshape(c, size, -1)).max(axis=1)
    return mid, dist.max(axis=1) + radius[None, :]


def _covers(ck, moving: np.ndarray, gtype: np.ndarray, size: np.ndarray, rad: np.ndarray) -> dict:
    """Each moving robot geom's cover spheres (centres in its frame, radius), kept while the
    robot's geom sizes stay as they are."""
    key = (size.tobytes(), moving.tobytes())
    cached = ck.__dict__.get("_path_covers")
    if cached is not None and cached[0] == key:
        return cached[1]
    covers = {}
    for i in np.flatnonzero(moving):
        if gtype[i] in (db.SPHERE, *db.AXIAL):
            covers[int(i)] = db.cover(int(gtype[i]), size[i])
        elif gtype[i] == db.BOX:
            covers[int(i)] = _box_cover(size[i])
        else:
            covers[int(i)] = (np.zeros((1, 3)), float(rad[i]))
    ck._path_covers = (key, covers)
    return covers


def _geom_chunks(x: np.ndarray, rot: np.ndarray, size: int):
    """Per chunk of ``size`` points and geom: the frame at the chunk's middle point, centre
    (C, R, 3) and rotation (C, R, 3, 3), and how far the others are from it: the largest centre
    distance (C, R) and rotation difference (C, R, Frobenius). A point at offset ``l`` in a geom
    is then within ``dx + dr |l|`` of where it is at the middle point."""
    n = len(x)
    c = -(-n // size)
    if c * size != n:  # the last chunk padded with the last point
        x = np.concatenate([x, np.repeat(x[-1:], c * size - n, axis=0)])
        rot = np.concatenate([rot, np.repeat(rot[-1:], c * size - n, axis=0)])
    xr = x.reshape(c, size, -1, 3)
    rr = rot.reshape(c, size, -1, 9)
    mx, mr = xr[:, size // 2], rr[:, size // 2]
    dev, rdev = xr - mx[:, None], rr - mr[:, None]
    dx = np.sqrt(np.einsum("cksi,cksi->cks", dev, dev).max(axis=1))
    dr = np.sqrt(np.einsum("cksi,cksi->cks", rdev, rdev).max(axis=1))
    return mx, mr.reshape(c, -1, 3, 3), dx, dr


class PathGeometry:
    """The path's robot geom frames, their cover spheres and the obstacles, read at this query."""

    def __init__(self, ck, q: np.ndarray, pairs: Pairs):
        m, d = ck.model, ck.data
        d.qpos[ck._arm] = q[0]
        mujoco.mj_kinematics(m, d)
        side, others = ck._side, pairs.others
        self.n = len(q)
        self.x, self.rot = kinematics_for(ck).geom_frames(d, q, side)  # (N, R, 3), (N, R, 3, 3)
        self.type = m.geom_type[side].astype(int)
        self.size = m.geom_size[side].copy()
        self.rad = db.bounding_radius(self.type, self.size, m.geom_rbound[side])
        self.ox = d.geom_xpos[others].copy()  # (O, 3): the obstacles stand still along the path
        self.orot = d.geom_xmat[others].reshape(-1, 3, 3).copy()
        self.otype = m.geom_type[others].astype(int)
        self.osize = m.geom_size[others].copy()
        self.orad = db.bounding_radius(self.otype, self.osize, m.geom_rbound[others])
        self.axial = np.isin(self.type, (db.SPHERE, *db.AXIAL))
        self.box = self.type == db.BOX
        covers = _covers(ck, pairs.moving, self.type, self.size, self.rad)
        self.owner = np.array([i for i, (c, _) in covers.items() for _ in c], dtype=np.intp)  # (S,) each's geom
        self.local = np.concatenate([c for c, _ in covers.values()]) if covers else np.zeros((0, 3))  # (S, 3)
        self.rho = np.array([r for c, r in covers.values() for _ in c])
        obox, oplane = self.otype == db.BOX, self.otype == db.PLANE
        self.segment = np.isin(self.type, db.AXIAL)
        self.env_kind = np.select([obox[None, :] & self.box[:, None], obox[None, :] & self.segment[:, None],
                                   np.broadcast_to(oplane[None, :], (len(side), len(others)))], [SAT, SEGMENT, PLANE],
                                  NONE)
        # the finest chunks from each geom's frames over the chunk: a sphere's centre moves by at
        # most the geom centre's spread plus the rotation's (Frobenius) spread times its offset
        finest = LEVELS[-1]
        mx, mr, dx, dr = _geom_chunks(self.x, self.rot, finest)
        o = self.owner
        mid = mx[:, o] + np.einsum("csij,sj->csi", mr[:, o], self.local)
        rad = self.rho[None, :] + dx[:, o] + dr[:, o] * np.linalg.norm(self.local, axis=1)[None, :]
        self.chunks = {finest: (mid, rad)}
        for size in LEVELS[-2::-1]:  # each coarser level from the one below
            mid, rad = _chunk_spheres(mid, rad, size // finest)
            self.chunks[size], finest = (mid, rad), size
        self.spread = (dx, dr)  # (C, R) each, at the finest level
        self.rot9 = self.rot.reshape(self.n, -1, 9)

    def centre(self, p: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``(M, 3)`` world centres [m] of cover spheres ``s`` at points ``p``."""
        r = self.owner[s]
        return self.x[p, r] + np.einsum("mij,mj->mi", self.rot[p, r], self.local[s])

    # --- bounds ------------------------------------------------------------------
    def spheres_vs(self, centres: np.ndarray, radius: np.ndarray, o: np.ndarray) -> np.ndarray:
        """``(M,)`` bounds [m] of spheres (centres (M, 3), radii (M,)) against the others ``o`` (M,)."""
        out = np.empty(len(o))
        t = self.otype[o]
        box = t == db.BOX
        if box.any():
            ob = o[box]
            out[box] = db.point_box(centres[box], self.ox[ob], self.orot[ob], self.osize[ob]) - radius[box]
        plane = t == db.PLANE
        if plane.any():
            op = o[plane]
            out[plane] = np.einsum("mi,mi->m", centres[plane] - self.ox[op], self.orot[op][:, :, 2]) - radius[plane]
        rest = ~(box | plane)
        if rest.any():
            orr = o[rest]
            out[rest] = np.linalg.norm(centres[rest] - self.ox[orr], axis=1) - radius[rest] - self.orad[orr]
        return out

    def spheres_vs_all(self, centres: np.ndarray, radius: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``(P, len(cols))`` bounds [m] of spheres (P, 3) against every other in ``cols``."""
        out = np.empty((len(centres), len(cols)))
        t = self.otype[cols]
        box = np.flatnonzero(t == db.BOX)
        if box.size:
            ob = cols[box]
            local = np.abs((centres[None] - self.ox[ob][:, None]) @ self.orot[ob]) - self.osize[ob][:, None]
            np.maximum(local, 0.0, out=local)
            out[:, box] = np.sqrt(np.einsum("opi,opi->po", local, local)) - radius[:, None]
        for k in np.flatnonzero(t != db.BOX):
            out[:, k] = self.spheres_vs(centres, radius, np.full(len(centres), cols[k]))
        return out

    def fine(self, p: np.ndarray, r: np.ndarray, o: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Bounds at a point raised where a finer one exists: boxes against boxes (SAT), capsules
        and cylinders against boxes (their segment's distance less the radius), geoms against
        planes (the half-space distance)."""
        kind = self.env_kind[r, o]
        out = bound.copy()
        sat = kind == SAT
        if sat.any():
            ps, rs, os_ = p[sat], r[sat], o[sat]
            gap = db.box_box(self.x[ps, rs], self.rot[ps, rs], self.size[rs], self.ox[os_], self.orot[os_],
                             self.osize[os_])
            out[sat] = np.maximum(out[sat], gap)
        seg = kind == SEGMENT
        if seg.any():
            ps, rs, os_ = p[seg], r[seg], o[seg]
            gap = db.segment_box(self.x[ps, rs], self.rot[ps, rs][:, :, 2], self.size[rs, 1], self.ox[os_],
                                 self.orot[os_], self.osize[os_])
            out[seg] = np.maximum(out[seg], gap - self.size[rs, 0])
        pl = kind == PLANE
        if pl.any():
            pp, rp, op = p[pl], r[pl], o[pl]
            hs = db.half_space(self.x[pp, rp], self.rot[pp, rp], self.type[rp], self.size[rp], self.rad[rp],
                               self.ox[op], self.orot[op][:, :, 2])
            out[pl] = np.maximum(out[pl], hs)
        return out

    def self_fine(self, p: np.ndarray, a: np.ndarray, b: np.ndarray, cut: np.ndarray) -> np.ndarray:
        """Robot geom ``a`` against robot geom ``b`` at points ``p``: the bounding spheres, raised
        where they are below ``cut`` [m] by the segments of capsules, SAT for boxes, a segment
        against a box."""
        out = np.linalg.norm(self.x[p, a] - self.x[p, b], axis=1) - self.rad[a] - self.rad[b]
        cut = np.broadcast_to(np.asarray(cut, float), out.shape)
        near = out < cut
        p, a, b, cut, out_all = p[near], a[near], b[near], cut[near], out
        out = out_all[near]
        ax = self.axial[a] & self.axial[b]
        if ax.any():
            pa, aa, bb = p[ax], a[ax], b[ax]
            ha = np.where(self.type[aa] == db.SPHERE, 0.0, self.size[aa, 1])
            hb = np.where(self.type[bb] == db.SPHERE, 0.0, self.size[bb, 1])
            seg = db.segment_segment(self.x[pa, aa], self.rot[pa, aa][:, :, 2], ha,
                                     self.x[pa, bb], self.rot[pa, bb][:, :, 2], hb)
            out[ax] = np.maximum(out[ax], seg - self.size[aa, 0] - self.size[bb, 0])
        bx = self.box[a] & self.box[b]
        if bx.any():
            pa, aa, bb = p[bx], a[bx], b[bx]
            gap = db.box_box(self.x[pa, aa], self.rot[pa, aa], self.size[aa], self.x[pa, bb], self.rot[pa, bb],
                             self.size[bb])
            out[bx] = np.maximum(out[bx], gap)
        for first, second in ((a, b), (b, a)):  # a capsule, cylinder or sphere against a box
            mix = np.flatnonzero(self.axial[first] & self.box[second])
            if mix.size:
                pm, fm, sm = p[mix], first[mix], second[mix]
                half_length = np.where(self.segment[fm], self.size[fm, 1], 0.0)
                gap = db.segment_box(self.x[pm, fm], self.rot[pm, fm][:, :, 2], half_length, self.x[pm, sm],
                                     self.rot[pm, sm], self.size[sm])
                out[mix] = np.maximum(out[mix], gap - self.size[fm, 0])
        out_all[near] = out
        return out_all
