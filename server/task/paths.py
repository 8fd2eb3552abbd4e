"""Joint paths the arm has followed, as legs: where the arm is on them, the rest of them,
and the way back along them.

A :class:`Leg` is a joint path (K, 6) [rad] with the conditions it was verified under (the
safety margin, whether the free dam was left out of the query, the speed). Verified motion
(:mod:`server.task.motion`) records every leg it starts; after a stop, :func:`remaining`
gives what is left of a plan from where the arm stands, and :func:`back_along` the legs
followed so far reversed, loops cut out (a descent and the lift back up cancel), to their
start. Both only *propose* paths: every leg is verified again against the live scene
before anything moves.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from manway.twin.errors import InvalidInputError, StateError

REJOIN_TOL_RAD = 0.05  # the arm must stand this close (every joint) to a point of the path
LOOP_TOL_RAD = 1e-3  # two points of a followed path this close are the same place


@dataclass(frozen=True)
class Leg:
    """A joint path ``qs`` (K, 6) [rad] and how it was verified: ``margin_m`` [m], the free
    dam left out of the query or not, ``speed`` (fraction of the velocity limits)."""

    qs: np.ndarray
    margin_m: float
    speed: float
    ignore_free_dam: bool = False
    label: str = ""

    def __post_init__(self):
        qs = np.asarray(self.qs, float)
        if qs.ndim != 2 or qs.shape[1] != 6 or len(qs) < 1:
            raise InvalidInputError(f"a leg needs joint points of shape (K, 6), got {qs.shape}")
        object.__setattr__(self, "qs", qs)


def distance_rad(qs: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Largest joint difference [rad] between each point of ``qs`` (K, 6) and ``q`` (6,)."""
    return np.max(np.abs(np.asarray(qs, float) - np.asarray(q, float)), axis=-1)


def locate(legs: list[Leg], q: np.ndarray, tol_rad: float = REJOIN_TOL_RAD) -> tuple[int, int, float]:
    """Where ``q`` (6,) [rad] lies on ``legs``: (leg, point, distance [rad]) of the nearest
    point, the latest leg winning near-ties (a lift retraces its descent). Raises
    StateError when no point is within ``tol_rad``."""
    if not legs:
        raise StateError("no path has been followed to rejoin")
    best = (-1, -1, np.inf)
    for i in range(len(legs) - 1, -1, -1):
        d = distance_rad(legs[i].qs, q)
        k = int(np.argmin(d))
        if d[k] < best[2] - LOOP_TOL_RAD:
            best = (i, k, float(d[k]))
    if best[2] > tol_rad:
        raise StateError(f"the arm stands {best[2]:.3f} rad from the nearest point of the path it followed "
                         f"(at most {tol_rad} rad to rejoin it)")
    return best


def remaining(legs: list[Leg], q: np.ndarray, tol_rad: float = REJOIN_TOL_RAD) -> list[Leg]:
    """The rest of ``legs`` from ``q`` (6,) [rad]: the leg the arm is on, from ``q`` through
    the points after the nearest one, then the later legs as they are."""
    i, k, _ = locate(legs, q, tol_rad)
    first = replace(legs[i], qs=np.vstack([q, legs[i].qs[k + 1:]]))
    out = [first] if len(first.qs) >= 2 else []
    return out + list(legs[i + 1:])


def cut_loops(points: np.ndarray, tol_rad: float = LOOP_TOL_RAD) -> np.ndarray:
    """Indices into ``points`` (N, 6) [rad] that keep the path but skip every loop: from each
    kept point, on to the last later point at the same place (within ``tol_rad``)."""
    n = len(points)
    keep, i = [0], 0
    while i < n - 1:
        same = np.nonzero(distance_rad(points[i + 1:], points[i]) <= tol_rad)[0]
        if len(same) and same[-1] == 0:  # the next point repeats this one (a joint of legs): skip it
            i += 1
        elif len(same):  # the same place again later: go there at once (keep it, not both)
            i = i + 1 + int(same[-1])
            keep[-1] = i
        else:
            i += 1
            keep.append(i)
    return np.array(keep)


def back_along(legs: list[Leg], q: np.ndarray, tol_rad: float = REJOIN_TOL_RAD) -> list[Leg]:
    """The way back from ``q`` (6,) [rad] along ``legs`` to where the first one started:
    every leg reversed, under its own verification conditions, loops cut out; consecutive
    legs share their joining point, so the whole way is checked."""
    i, k, _ = locate(legs, q, tol_rad)
    pts = [np.asarray(q, float)[None], legs[i].qs[k::-1]]
    owner = [np.array([i]), np.full(k + 1, i)]
    for j in range(i - 1, -1, -1):
        pts.append(legs[j].qs[::-1])
        owner.append(np.full(len(legs[j].qs), j))
    p, o = np.vstack(pts), np.concatenate(owner)
    keep = cut_loops(p)
    p, o = p[keep], o[keep]
    out: list[Leg] = []
    start = 0
    for s in range(1, len(p) + 1):
        if s == len(p) or o[s] != o[start]:
            seg = p[max(start - 1, 0): s]  # from the previous leg's last point
            if len(seg) >= 2:
                src = legs[int(o[start])]
                out.append(replace(src, qs=seg, label=f"back along {src.label}".strip()))
            start = s
    return out
