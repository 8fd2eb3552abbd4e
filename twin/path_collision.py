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
   of :data:`twin.path_geometry.LEVELS` points down to single points, then finer at a point: the separating-axis
   gap between boxes, the exact distance from a capsule's (or cylinder's) segment to a box less
   its radius, the half-space distance to a plane. A node whose bound is at or above its
   cut-off is dropped with everything below it. Self pairs: bounding spheres, then the finer
   bound (segment distances between capsules, segment to box, SAT) at a chunk's middle point
   less both geoms' moves, then at each point.
3. **Collision screen**: a pair that MuJoCo's narrow phase could report at a point must come
   within its contact margin there (the two geoms' margins summed; the collider's distances
   may be off by a little, measured 1.6 mm for box-box at a 15 mm margin), so the cut-off is
   :data:`twin.path_pairs.SCREEN_FACTOR` times that margin plus ``SCREEN_SLACK_M``. Pairs left at a point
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

from manway.twin.errors import InvalidInputError
from manway.twin.path_geometry import LEVELS, PathGeometry
from manway.twin.path_pairs import Pairs, pairs_for

PROBES = 4  # exact measurements per level that lower the clearance search's cut-off early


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


class _Exact:
    """``mj_geomDistance`` at a path point, the robot geoms' frames put in ``data`` from the
    path's kinematics (all it reads of the state)."""

    def __init__(self, ck, g: PathGeometry):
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
    pairs = pairs_for(ck)
    if pairs.fallback is not None or not len(q):
        return _point_by_point(ck, q, clearance, max_distance_m, include_seat)
    g = PathGeometry(ck, q, pairs)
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


def _descend(g: PathGeometry, cols: np.ndarray, cut, probe=None):
    """The moving robot geoms' spheres against the others ``cols`` from the coarsest chunks down
    to single points. ``cut()`` gives the (R, O) cut-offs [m] now (they may fall as ``probe``
    measures). Returns the pairs left at points, one row per (point, robot geom, other), with
    the bound [m]: the nearest of the geom's spheres (:meth:`PathGeometry.fine` raises it)."""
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


def _check(ck, q, g: PathGeometry, pairs: Pairs, exact: _Exact, clearance: bool, best: float,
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
