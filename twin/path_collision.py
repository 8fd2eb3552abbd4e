"""A whole joint path's collision check and minimum clearance at once (the verification's query).

:meth:`CollisionChecker.in_collision` and :meth:`~CollisionChecker.min_clearance` go point
by point (``mj_collision`` and a clearance search at every one: ~0.2 s for a passage of
~970 points). :func:`check_path` gives the same two answers from lower bounds on every geom
pair's distance at every point (:mod:`twin.distance_bounds`), computed for the whole path at
once, and measures exactly only where a bound does not decide:

1. **Kinematics** of every point at once (:mod:`twin.path_kinematics`). The obstacles do not
   move with the arm; their frames and sizes are read from the checker's model and data at
   every query, so an as-built resize or move is seen.
2. **Spheres**: each moving robot geom is covered by spheres (a capsule or cylinder by spheres
   along its axis, a box by a grid, anything else by its bounding sphere). Over a chunk of
   consecutive points a point at offset ``l`` in a geom stays within ``dx + dr |l|`` of where
   it is at the chunk's middle point (``dx``: the geom centre's largest move, ``dr``: its
   rotation's, Frobenius), so each cover sphere is held by one per chunk. A pair's bound is the
   nearest sphere's distance to the obstacle's box (or plane, or bounding sphere), from chunks
   of :data:`LEVELS` points down to single points, then finer at a point: the separating-axis
   gap between boxes, the exact distance from a capsule's (or cylinder's) segment to a box less
   its radius, the half-space distance to a plane. A node whose bound is at or above its
   cut-off is dropped with everything below it. Self pairs: bounding spheres, then the finer
   bound (segment distances between capsules, segment to box, SAT) at a chunk's middle point
   less both geoms' moves, then at each point.
3. **Collision screen**: a pair that MuJoCo's narrow phase could report at a point must come
   within its contact margin there (the two geoms' margins summed; the collider's distances
   may be off by a little, measured 1.6 mm for box-box at a 15 mm margin), so the cut-off is
   :data:`SCREEN_FACTOR` times that margin plus :data:`SCREEN_SLACK_M`. Pairs left at a point
   are measured with ``mj_geomDistance``; a point where one is inside its cut-off is checked
   by the full per-point query (:meth:`CollisionChecker.collides`), in path order; the first
   that collides is the answer, the point the point-by-point query names. Self pairs follow
   MuJoCo's own filter (weld groups, parent and child, ``<exclude>``, contype/conaffinity),
   the wrist's pairs with the held dam are screened too, and pairs where neither geom moves
   with the arm are measured once (inside their cut-off, the first point's full query decides
   for all: nothing of theirs changes along the path).
4. **Minimum clearance** (no point collides): the same descent with the cut-off the smallest
   exact distance found so far (a few probes at each level set it early): no pair whose
   bound is at or above it can hold the minimum. The pairs left are measured lowest bound
   first; the result is the minimum of exact ``mj_geomDistance`` values over the pairs that
   :meth:`CollisionChecker.clearance` counts, the number ``min_clearance`` gives.

Where the model has what the bounds do not cover (explicit ``<pair>``s, an obstacle moved by
the arm, a joint other than a hinge or slide below the arm), :func:`check_path` falls back to
the point-by-point queries.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin import distance_bounds as db
from manway.twin.errors import InvalidInputError
from manway.twin.path_kinematics import PathKinematics

SCREEN_FACTOR = 1.5
SCREEN_SLACK_M = 0.005
LEVELS = (64, 8)  # chunk sizes [points] above single points
BOX_SPACING_M = 0.06  # grid of a box's cover spheres
PROBES = 4  # exact measurements per level that lower the clearance search's cut-off early
NONE, SAT, PLANE, SEGMENT = 0, 1, 2, 3  # the finer bound of an environment pair at a point


@dataclass(frozen=True)
class PathCheck:
    """The answers for a path of N configurations: the index of the first that collides (None
    when none does), the minimum clearance [m] when none does and it was asked (capped at the
    query's ``max_distance_m``), and the work done: configurations checked by the full
    per-point query, ``mj_geomDistance`` calls."""

    first_collision: int | None
    min_clearance_m: float | None
    full_checks: int
    distance_calls: int


@dataclass(frozen=True)
class _Pairs:
    """What can collide, for one labelling of the checker (bits, margins, grasp)."""

    fallback: str | None
    others: np.ndarray  # (O,) non-robot geoms that can collide: the obstacles first, then the floor etc.
    moving: np.ndarray  # (R,) bool: robot-side geom moved by the arm's joints
    env_screen: np.ndarray  # (R, O) cut-off [m], -inf where the pair cannot collide
    clear_cap: np.ndarray  # (R, O): inf: clearance counts it; 0: counts an overlap; -inf: not counted
    self_pairs: np.ndarray  # (S, 2) indices into the robot side
    self_screen: np.ndarray  # (S,) cut-off [m]


def _compatible(ct, ca, a, b) -> np.ndarray:
    return ((ct[a] & ca[b]) | (ct[b] & ca[a])) != 0


def _pairs(ck) -> _Pairs:
    """The pairs for the checker's current labels (rebuilt when its bits or margins change)."""
    m = ck.model
    key = (m.geom_contype.tobytes(), m.geom_conaffinity.tobytes(), m.geom_margin.tobytes(), ck.holding,
           ck.seat_margin_m)
    cache = ck.__dict__.setdefault("_path_pairs", {})
    if key not in cache:
        if len(cache) >= 8:  # a few labellings alternate (the planners' margin and the verification's)
            cache.pop(next(iter(cache)))
        cache[key] = _build_pairs(ck)
    return cache[key]


def _build_pairs(ck) -> _Pairs:
    m = ck.model
    ct, ca, margin = m.geom_contype, m.geom_conaffinity, m.geom_margin
    side = ck._side
    taken = set(side.tolist()) | set(ck._obst.tolist())
    extra = [g for g in range(m.ngeom) if (ct[g] or ca[g]) and g not in taken]
    others = np.array([*ck._obst, *extra], dtype=np.intp)
    kin = _kinematics(ck)
    moving = kin.moved[m.geom_bodyid[side]]
    fallback = None
    if m.npair:
        fallback = f"the model has {m.npair} explicit contact pairs"
    elif kin.moved[m.geom_bodyid[others]].any():
        fallback = "an obstacle moves with the arm"
    elif not kin.supported:
        fallback = "a joint below the arm is neither a hinge nor a slide"
    gen = margin[side][:, None] + margin[others][None, :]
    live = _compatible(ct, ca, side[:, None], others[None, :])
    env_screen = np.where(live, SCREEN_FACTOR * gen + SCREEN_SLACK_M, -np.inf)
    cap = np.full((len(side), len(others)), -np.inf)
    n_obst = len(ck._obst)
    cap[:, :n_obst] = np.where(ck._clear_live, np.where(ck._clear_held_seat, 0.0, np.inf), -np.inf)
    weld, parent = m.body_weldid, m.body_parentid
    excluded = {int(s) for s in m.exclude_signature}
    filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    pairs, screen = [], []
    for i in range(len(side)):
        for j in range(i + 1, len(side)):
            a, b = int(side[i]), int(side[j])
            ba, bb = int(m.geom_bodyid[a]), int(m.geom_bodyid[b])
            wa, wb = int(weld[ba]), int(weld[bb])
            if not _compatible(ct, ca, a, b) or wa == wb:
                continue
            if filter_parent and wa and wb and (wa == weld[parent[wb]] or wb == weld[parent[wa]]):
                continue
            if ((min(ba, bb) << 16) + max(ba, bb)) in excluded:
                continue
            pairs.append((i, j))
            screen.append(SCREEN_FACTOR * (margin[a] + margin[b]) + SCREEN_SLACK_M)
    if ck.holding:  # the wrist's pairs with the held dam, measured by the checker itself
        h = int(np.flatnonzero(side == ck._held)[0])
        for gid in ck._held_pairs:
            j = int(np.flatnonzero(side == gid)[0])
            if (min(h, j), max(h, j)) not in pairs:
                pairs.append((min(h, j), max(h, j)))
                screen.append(SCREEN_SLACK_M)
    return _Pairs(fallback, others, moving, env_screen, cap,
                  np.array(pairs, dtype=np.intp).reshape(-1, 2), np.array(screen, float))


def _kinematics(ck) -> PathKinematics:
    kin = ck.__dict__.get("_path_kinematics")
    if kin is None:
        kin = ck._path_kinematics = PathKinematics(ck.model, ck.ids.arm_qpos)
    return kin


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


class _Geometry:
    """The path's robot geom frames, their cover spheres and the obstacles, read at this query."""

    def __init__(self, ck, q: np.ndarray, pairs: _Pairs):
        m, d = ck.model, ck.data
        d.qpos[ck._arm] = q[0]
        mujoco.mj_kinematics(m, d)
        side, others = ck._side, pairs.others
        self.n = len(q)
        self.x, self.rot = _kinematics(ck).geom_frames(d, q, side)  # (N, R, 3), (N, R, 3, 3)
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


class _Exact:
    """``mj_geomDistance`` at a path point, the robot geoms' frames put in ``data`` from the
    path's kinematics (all it reads of the state)."""

    def __init__(self, ck, g: _Geometry):
        self.m, self.d, self.g, self.side, self.calls = ck.model, ck.data, g, ck._side, 0

    def env(self, p: int, i: int, other: int, distmax: float) -> float:
        a = int(self.side[i])
        self.d.geom_xpos[a] = self.g.x[p, i]
        self.d.geom_xmat[a] = self.g.rot9[p, i]
        self.calls += 1
        return mujoco.mj_geomDistance(self.m, self.d, a, int(other), float(distmax), None)

    def pair(self, p: int, i: int, j: int, distmax: float) -> float:
        b = int(self.side[j])
        self.d.geom_xpos[b] = self.g.x[p, j]
        self.d.geom_xmat[b] = self.g.rot9[p, j]
        return self.env(p, i, b, distmax)


def check_path(ck, q: np.ndarray, clearance: bool = True, max_distance_m: float = 0.3,
               include_seat: bool = False) -> PathCheck:
    """See the module docstring. ``q`` (N, 6) [rad], checked by the caller; the kinematics in
    ``ck.data`` are the last point's afterwards."""
    if clearance and not (np.isfinite(max_distance_m) and max_distance_m <= 1.0):
        raise InvalidInputError(f"max_distance_m must be at most 1 m, got {max_distance_m}")
    pairs = _pairs(ck)
    if pairs.fallback is not None or not len(q):
        return _point_by_point(ck, q, clearance, max_distance_m, include_seat)
    g = _Geometry(ck, q, pairs)
    exact = _Exact(ck, g)
    try:
        first, full, best = _check(ck, q, g, pairs, exact, clearance, float(max_distance_m), include_seat)
    finally:
        ck.data.qpos[ck._arm] = q[-1]
        mujoco.mj_kinematics(ck.model, ck.data)
    return PathCheck(first, best, full, exact.calls)


def _point_by_point(ck, q, clearance, max_distance_m, include_seat) -> PathCheck:
    col = ck.in_collision(q)
    if col.any():
        return PathCheck(int(np.argmax(col)), None, len(q), 0)
    best = ck.min_clearance(q, max_distance_m, include_seat) if clearance else None
    return PathCheck(None, best, len(q), 0)


def _descend(g: _Geometry, cols: np.ndarray, cut, probe=None):
    """The moving robot geoms' spheres against the others ``cols`` from the coarsest chunks down
    to single points. ``cut()`` gives the (R, O) cut-offs [m] now (they may fall as ``probe``
    measures). Returns the pairs left at points, one row per (point, robot geom, other), with
    the bound [m]: the nearest of the geom's spheres (:meth:`_Geometry.fine` raises it)."""
    size = LEVELS[0]
    mid, radius = g.chunks[size]
    c_n, s_n = mid.shape[:2]
    b = g.spheres_vs_all(mid.reshape(-1, 3), radius.reshape(-1), cols).reshape(c_n, s_n, len(cols))
    c, s, oi = np.nonzero(b < cut()[g.owner][:, cols][None])
    idx, o, bound = c, cols[oi], b[c, s, oi]
    for finer in (*LEVELS[1:], 1):
        if probe is not None:
            probe(idx, size, s, o, bound)
            keep = bound < cut()[g.owner[s], o]
            idx, s, o = idx[keep], s[keep], o[keep]
        step = size // finer
        idx = (idx[:, None] * step + np.arange(step)[None, :]).reshape(-1)
        s, o = np.repeat(s, step), np.repeat(o, step)
        ok = idx < -(-g.n // finer)
        idx, s, o = idx[ok], s[ok], o[ok]
        if finer == 1:
            bound = g.spheres_vs(g.centre(idx, s), g.rho[s], o)
        else:
            fm, fr = g.chunks[finer]
            bound = g.spheres_vs(fm[idx, s], fr[idx, s], o)
        keep = bound < cut()[g.owner[s], o]
        idx, s, o, bound = idx[keep], s[keep], o[keep], bound[keep]
        size = finer
    r = g.owner[s]
    key = (idx * g.x.shape[1] + r) * len(g.ox) + o
    order = np.lexsort((bound, key))
    _, first = np.unique(key[order], return_index=True)
    rows = order[first]  # the nearest sphere of each pair
    p, r, o = idx[rows], r[rows], o[rows]
    return p, r, o, bound[rows]


def _check(ck, q, g: _Geometry, pairs: _Pairs, exact: _Exact, clearance: bool, best: float,
           include_seat: bool) -> tuple[int | None, int, float | None]:
    """(first colliding point or None, full per-point checks, minimum clearance or None)."""
    n = g.n
    screen = pairs.env_screen
    sp, ss = pairs.self_pairs, pairs.self_screen
    cap = pairs.clear_cap.copy()
    if include_seat:
        cap[cap == 0.0] = np.inf
    if not clearance:
        cap[:] = -np.inf
    state = {"best": best}

    def measure(p: int, r: int, o: int, bound: float) -> None:
        lim = min(state["best"], cap[r, o])
        if bound >= lim:
            return
        dist = exact.env(p, r, int(pairs.others[o]), lim)
        if cap[r, o] > 0.0 or dist < 0.0:  # the held dam on the seat plate counts when overlapping
            state["best"] = min(state["best"], dist)

    def cut() -> np.ndarray:
        return np.maximum(screen, np.minimum(state["best"], cap))

    def probe(idx, size, s, o, bound):
        """Measure the nearest few clearance nodes at a point of their chunk: the cut-off falls."""
        mine = np.flatnonzero(cap[g.owner[s], o] == np.inf)
        for k in mine[np.argsort(bound[mine])[:PROBES]]:
            measure(min(int(idx[k]) * size + size // 2, n - 1), int(g.owner[s[k]]), int(o[k]), -np.inf)

    # pairs where neither geom moves with the arm: the same at every point, bounded, then measured
    static_near = False
    sta = np.flatnonzero(~pairs.moving)
    rs, os_ = np.repeat(sta, len(pairs.others)), np.tile(np.arange(len(pairs.others)), len(sta))
    live = (screen[rs, os_] > -np.inf) | (cap[rs, os_] > -np.inf)
    rs, os_ = rs[live], os_[live]
    zero = np.zeros(len(rs), np.intp)
    bound = g.fine(zero, rs, os_, g.spheres_vs(g.x[0, rs], g.rad[rs], os_))
    for k in np.argsort(bound)[: int(np.count_nonzero(bound < cut()[rs, os_]))]:
        ri, oi = int(rs[k]), int(os_[k])
        if bound[k] < screen[ri, oi]:
            static_near |= exact.env(0, ri, int(pairs.others[oi]), screen[ri, oi]) < screen[ri, oi]
        measure(0, ri, oi, float(bound[k]))
    both_static = ~pairs.moving[sp[:, 0]] & ~pairs.moving[sp[:, 1]]
    ks = np.flatnonzero(both_static)
    bound = g.self_fine(np.zeros(len(ks), np.intp), sp[ks, 0], sp[ks, 1], ss[ks])
    for k in ks[bound < ss[ks]]:
        static_near |= exact.pair(0, int(sp[k, 0]), int(sp[k, 1]), ss[k]) < ss[k]
    if static_near and ck.collides(q[0]):
        return 0, 1, None
    # the moving robot geoms against the others, for the screen and the clearance at once
    flagged = np.zeros(n, bool)
    mov = np.flatnonzero(pairs.moving)
    cols = np.flatnonzero(((screen[mov] > -np.inf) | (cap[mov] > -np.inf)).any(axis=0))
    rows = None
    if mov.size and cols.size:
        rows = _descend(g, cols, cut, probe if clearance else None)
        p, r, o, bound = rows
        near = np.flatnonzero(bound < screen[r, o])
        lim = screen[r[near], o[near]]
        near = near[g.fine(p[near], r[near], o[near], bound[near]) < lim]
        for k in near:
            pk, rk, ok = int(p[k]), int(r[k]), int(o[k])
            if not flagged[pk] and exact.env(pk, rk, int(pairs.others[ok]), screen[rk, ok]) < screen[rk, ok]:
                flagged[pk] = True
    # self pairs with a moving geom: per chunk (bounding spheres, then the finer bound at the
    # middle point less how far either geom moves from there), then at each point
    ks = np.flatnonzero(~both_static)
    if ks.size:
        size = LEVELS[-1]
        dx, dr = g.spread
        disp = dx + dr * g.rad[None, :]  # (C, R): how far any point of a geom is from the middle point's
        c, kk = np.indices((len(disp), ks.size)).reshape(2, -1)
        mid = np.minimum(c * size + size // 2, n - 1)
        k = ks[kk]
        bound = g.self_fine(mid, sp[k, 0], sp[k, 1], ss[k] + disp[c, sp[k, 0]] + disp[c, sp[k, 1]])
        near = bound - disp[c, sp[k, 0]] - disp[c, sp[k, 1]] < ss[k]
        c, k = c[near], k[near]
        p = (c[:, None] * size + np.arange(size)[None, :]).reshape(-1)
        k = np.repeat(k, size)
        ok = p < n
        p, k = p[ok], k[ok]
        bound = g.self_fine(p, sp[k, 0], sp[k, 1], ss[k])
        for j in np.flatnonzero(bound < ss[k]):
            pk, kj = int(p[j]), int(k[j])
            if not flagged[pk] and exact.pair(pk, int(sp[kj, 0]), int(sp[kj, 1]), ss[kj]) < ss[kj]:
                flagged[pk] = True
    full = 0
    for pk in np.flatnonzero(flagged):
        full += 1
        if ck.collides(q[pk]):
            return int(pk), full, None
    if not clearance:
        return None, full, None
    if rows is not None:  # the rows that may hold the minimum, finer bounds, lowest first
        p, r, o, bound = rows
        left = np.flatnonzero(bound < np.minimum(state["best"], cap[r, o]))
        p, r, o = p[left], r[left], o[left]
        bound = g.fine(p, r, o, bound[left])
        for k in np.argsort(bound):
            if bound[k] >= state["best"]:
                break
            measure(int(p[k]), int(r[k]), int(o[k]), float(bound[k]))
    return None, full, state["best"]
