"""Which man-way a pose is at: every opening in view, identified against the site's layout.

A channel head has two man-ways (hot leg, cold leg), often of the same size and, in some
plants, mirror images of each other about the divider. The estimator
(:mod:`perception.estimator`) fits *an* opening in a wall; it does not know which. A
confirmed pose at the other man-way is as precise as one at the asked one, and 1 m wrong.

**Evidence.** For each man-way ``m`` of the site, the hypothesis "the estimate's opening
is ``m``" puts the whole site (front wall, every opening, the wall's ends, the chambers'
side and back walls, the divider, the seats: :func:`site_boxes`) at the estimated pose, and
predicts the depth of every pixel of the frame (:func:`predict_depth`, rays against the
site's boxes and the floor). Where two hypotheses predict depths that differ by more than
the depth tolerance (:func:`depth_tol_m`) the frame tells them apart: an opening seen
where the other predicts wall, a wall's end, the divider seen through the opening on one
side rather than the other. Each such pixel whose measured depth fits one hypothesis
within the tolerance votes for it; a pixel that fits neither (something in front, the
robot) votes for none. This is sound for mirror images too: a mirror image is not a rigid
motion, so a camera outside the head sees the wall's end, the other opening and the
divider on opposite sides for the two man-ways. It fails only when nothing that differs
is in view (a view too near or too narrow): then the verdict is *ambiguous* and the
session takes a wider view (:mod:`perception.active`) or refuses.

**Verdict** (:func:`identify`): the hypothesis with the most votes is taken when it has at
least :data:`MIN_VOTES` of them, at least :data:`MIN_RATIO` times the runner-up's, and
explains at least :data:`MIN_SHARE` of the telling pixels; otherwise *ambiguous*. It is
*asked* when the opening is the one the job asked for, *other* when it is another man-way
(the session then plans views at the asked one: :func:`pose_of`).

Every opening in view (:func:`find_openings`) is reported too: cells of the wall's plane
where the camera sees through it rather than onto it, grouped, each matched to the site's
man-way at that place under the taken hypothesis. All lengths in metres; poses 4 x 4.
"""

from __future__ import annotations

import functools
from collections import deque
from typing import Literal

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from manway.twin.camera import RGBDFrame
from manway.twin.errors import InvalidInputError

MIN_VOTES = 40  # telling pixels (at the stride) the taken hypothesis needs
MIN_RATIO = 4.0  # its votes against the runner-up's
MIN_SHARE = 0.5  # the share of the telling, measured pixels it explains
STRIDE = 8  # every 8th pixel of the depth image each way (160 x 90 of 1280 x 720)
CELL_M = 0.03  # the wall-plane grid of find_openings
FACE_M = 0.03  # a point this near the wall's outer face is on it
MATCH_M = 0.15  # an opening found this near a site man-way's place is that man-way


class OpeningSeen(BaseModel):
    """An opening found in the frame, on the wall of the estimated frame C: its centre
    along the wall ``y_m`` and height ``z_m`` [m] in C, its width ``width_m`` [m] as seen,
    the site man-way it is (``manway``, None: none of the site's is there) and whether it
    is the one the pose was ``taken`` at."""

    model_config = ConfigDict(frozen=True)

    y_m: float
    z_m: float
    width_m: float
    manway: str | None
    taken: bool


class Hypothesis(BaseModel):
    """The estimate's opening taken as the site's man-way ``manway``: the telling pixels
    whose depth fits it (``votes``)."""

    model_config = ConfigDict(frozen=True)

    manway: str
    votes: int


class Identification(BaseModel):
    """Which man-way a confirmed (or candidate) pose is at (module doc): the man-way the job
    ``asked`` for, the ``verdict`` (``asked``: the pose is at it; ``other``: at another
    man-way, ``seen_as``; ``ambiguous``: the frame cannot tell; ``single``: the site has
    one man-way), every hypothesis's votes, the telling pixels (``telling_px``: where the
    hypotheses' depths differ and the depth was measured), the openings found and a
    ``reason`` in words."""

    model_config = ConfigDict(frozen=True)

    asked: str
    verdict: Literal["asked", "other", "ambiguous", "single"]
    seen_as: str | None = Field(description="the man-way the pose is at; None when ambiguous")
    hypotheses: list[Hypothesis] = []
    telling_px: int = 0
    openings: list[OpeningSeen] = []
    reason: str


# --- the site's geometry -------------------------------------------------------------------
# every default class the compartment MJCF names (a segment slot is "seated": #26)
_DEFAULTS = "".join(f'<default class="{k}"/>' for k in ("wall", "rim", "seat", "stand", "marking", "seated", "part"))


@functools.lru_cache(maxsize=16)
def _boxes_cached(key: str, xml: str) -> np.ndarray:
    from manway.twin import constants as c
    from manway.twin.assets_gen import SEGMENT_SLOT_PREFIX

    body = xml.split("<worldbody>", 1)[1].split("</worldbody>", 1)[0]
    text = f'<mujoco><default>{_DEFAULTS}</default><worldbody>{body}</worldbody></mujoco>'
    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, c.BODY_COMPARTMENT)
    r0, p0 = d.xmat[bid].reshape(3, 3), d.xpos[bid]
    rows = []
    for g in range(m.ngeom):
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX or m.geom(g).name.startswith(SEGMENT_SLOT_PREFIX):
            continue  # a segment slot: parked under the floor while its seat is empty
        rot = r0.T @ d.geom_xmat[g].reshape(3, 3)
        ctr = r0.T @ (d.geom_xpos[g] - p0)
        rows.append(np.concatenate([ctr, m.geom_size[g], rot.ravel()]))
    return np.array(rows)


def site_boxes(site, manway_id: str) -> np.ndarray:
    """The site's solid boxes in the C frame of man-way ``manway_id`` (K, 15): centre (3)
    [m], half sizes (3) [m], rotation (9, row-major) of each box; from the same MJCF the
    twin is built of (:func:`twin.assets_gen.site_compartment_xml`)."""
    from manway.twin.assets_gen import site_compartment_xml

    return _boxes_cached(f"{site.sha256 or site.name}:{manway_id}:{hash(site.model_dump_json())}",
                         site_compartment_xml(site, manway_id))


def predict_depth(origin_w: np.ndarray, dirs_w: np.ndarray, t_w_c: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """The distance along each ray (N,) to the first surface of ``boxes`` (in C, placed at
    ``t_w_c``) or the floor (world z = 0): rays from ``origin_w`` (3,) along ``dirs_w``
    (N, 3) (scaled so the parameter is the camera's depth); inf where a ray hits nothing."""
    o_c = t_w_c[:3, :3].T @ (origin_w - t_w_c[:3, 3])
    d_c = dirs_w @ t_w_c[:3, :3]
    best = np.full(len(dirs_w), np.inf)
    dz = dirs_w[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = -origin_w[2] / dz
    best = np.where((dz < 0) & (tf > 0), tf, best)
    for b in boxes:
        rot = b[6:].reshape(3, 3)
        o = rot.T @ (o_c - b[:3])
        d = d_c @ rot
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (-b[3:6] - o) * inv
            t2 = (b[3:6] - o) * inv
        tn = np.nanmax(np.minimum(t1, t2), axis=1)
        tx = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tx >= tn) & (tx > 0)
        t = np.where(tn > 0, tn, tx)
        best = np.where(hit & (t < best), t, best)
    return best


def depth_tol_m(z: np.ndarray) -> np.ndarray:
    """The depth tolerance [m] of a vote at depth ``z`` [m]: 3 cm, growing with the square of
    the distance (the stereo noise) and covering the pose's few-mm, half-degree error."""
    return 0.03 + 0.01 * z**2


def _rays(frame: RGBDFrame, stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = frame.k_depth
    z = frame.depth[::stride, ::stride].astype(float)
    v, u = np.mgrid[0 : k.height : stride, 0 : k.width : stride]
    cam = np.stack([(u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, np.ones_like(z)], axis=-1).reshape(-1, 3)
    t = frame.t_world_depth
    return t[:3, 3].copy(), cam @ t[:3, :3].T, z.ravel()


# --- the openings in view ------------------------------------------------------------------
def find_openings(frame: RGBDFrame, t_w_c: np.ndarray, stride: int = 4) -> list[tuple[float, float, float]]:
    """Openings in the wall of the frame C at ``t_w_c`` (4 x 4) seen in ``frame``: each
    (y, z, width) [m] in C. Every measured ray is followed to where it crosses the wall's
    outer face (x = 0 in C): it lands *on* the wall when its point is within
    :data:`FACE_M` of the face, *through* it when its point lies further in, or when it has
    no depth though it meets the face well within the depth range (nothing returned it). Cells of the
    face (:data:`CELL_M`) seen through more than onto, grouped 4-connected, are openings
    when they are enclosed by wall (not at the edge of what was seen) and 0.2-1.2 m across."""
    from manway.twin import constants as c

    o_w, d_w, z = _rays(frame, stride)
    o = t_w_c[:3, :3].T @ (o_w - t_w_c[:3, 3])
    if o[0] >= -0.05:
        return []  # the camera is not before the wall
    d = d_w @ t_w_c[:3, :3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_face = -o[0] / d[:, 0]  # the depth at which each ray meets the face's plane
    ok = z > 0
    p = o + d[ok] * z[ok, None]
    keep = p[:, 0] > -FACE_M
    p = p[keep]
    s = -o[0] / (p[:, 0] - o[0])
    cross = o[1:] + s[:, None] * (p[:, 1:] - o[1:])
    on = p[:, 0] < FACE_M
    # a ray with no depth that meets the face's plane well within the depth range: nothing was
    # there to return it (a wall would have), so it went through
    lost = ~ok & (s_face > c.DEPTH_RANGE_M[0] + 0.1) & (s_face < c.DEPTH_RANGE_M[1] - 0.2)
    cross = np.concatenate([cross, o[1:] + s_face[lost, None] * d[lost, 1:]])
    on = np.concatenate([on, np.zeros(int(lost.sum()), bool)])
    lo = cross.min(axis=0) if len(cross) else np.zeros(2)
    ij = np.floor((cross - lo) / CELL_M).astype(int)
    if not len(ij):
        return []
    shape = tuple(ij.max(axis=0) + 1)
    wall = np.zeros(shape, int)
    thru = np.zeros(shape, int)
    np.add.at(wall, tuple(ij[on].T), 1)
    np.add.at(thru, tuple(ij[~on].T), 1)
    seen = (wall + thru) > 0
    hole = thru > wall
    out: list[tuple[float, float, float]] = []
    done = np.zeros(shape, bool)
    for a, b in zip(*np.nonzero(hole), strict=True):
        if done[a, b]:
            continue
        cells, edge, q = [], False, deque([(a, b)])
        done[a, b] = True
        while q:
            i, j = q.popleft()
            cells.append((i, j))
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                ni, nj = i + di, j + dj
                if not (0 <= ni < shape[0] and 0 <= nj < shape[1]):
                    edge = True
                    continue
                if hole[ni, nj] and not done[ni, nj]:
                    done[ni, nj] = True
                    q.append((ni, nj))
                elif not seen[ni, nj]:
                    # an unseen cell: fill small gaps (sparse rays) but a long run means the view's edge
                    run = 0
                    while 0 <= ni < shape[0] and 0 <= nj < shape[1] and not seen[ni, nj] and run < 4:
                        ni, nj, run = ni + di, nj + dj, run + 1
                    if run >= 4 or not (0 <= ni < shape[0] and 0 <= nj < shape[1]):
                        edge = True
        c = np.array(cells)
        w = (np.ptp(c[:, 0]) + 1) * CELL_M
        h = (np.ptp(c[:, 1]) + 1) * CELL_M
        if edge or not (0.2 <= w <= 1.2 and 0.2 <= h <= 1.2):
            continue
        y, zc = lo + (c.mean(axis=0) + 0.5) * CELL_M
        out.append((float(y), float(zc), float(w)))
    return sorted(out)


# --- identification --------------------------------------------------------------------------
def pose_of(site, t_w_c: np.ndarray, seen_as: str, manway_id: str) -> np.ndarray:
    """The C frame of man-way ``manway_id`` (4 x 4) given a pose ``t_w_c`` at man-way
    ``seen_as``: the site's offset between the two along the wall (C's y)."""
    t = np.eye(4)
    t[1, 3] = site.c_offset_y_m(manway_id) - site.c_offset_y_m(seen_as)
    return t_w_c @ t


def identify(site, asked: str, t_w_c: np.ndarray, frame: RGBDFrame, stride: int = STRIDE) -> Identification:
    """Which of ``site``'s man-ways the pose ``t_w_c`` (4 x 4, the estimate's C) is at, seen in
    ``frame``, for a job that ``asked`` for one (module doc)."""
    ids = [m.id for m in site.manways]
    if asked not in ids:
        raise InvalidInputError(f"asked for man-way {asked!r}; the site {site.name!r} has {ids}")
    t_w_c = np.asarray(t_w_c, float)
    if t_w_c.shape != (4, 4) or not np.all(np.isfinite(t_w_c)):
        raise InvalidInputError(f"t_w_c must be a finite 4 x 4 transform, got shape {t_w_c.shape}")
    if len(ids) == 1:
        return Identification(asked=asked, verdict="single", seen_as=asked,
                              openings=_openings(site, asked, t_w_c, frame),
                              reason=f"the site has one man-way ({asked!r}): nothing to tell it from")
    o, d, z = _rays(frame, stride)
    pred = {m: predict_depth(o, d, t_w_c, site_boxes(site, m)) for m in ids}
    measured = z > 0
    tol = depth_tol_m(np.where(measured, z, 1.0))
    stack = np.stack([pred[m] for m in ids])
    finite = np.where(np.isfinite(stack), stack, 1e3)
    telling = measured & ((finite.max(axis=0) - finite.min(axis=0)) > tol)
    votes = {m: int(np.sum(telling & (np.abs(z - pred[m]) < tol))) for m in ids}
    order = sorted(ids, key=lambda m: -votes[m])
    best, second = order[0], order[1]
    n = int(telling.sum())
    hyps = [Hypothesis(manway=m, votes=votes[m]) for m in order]
    vb, vs = votes[best], votes[second]
    tally = ", ".join(f"{m!r} {votes[m]}" for m in order)
    if vb < MIN_VOTES or vb < MIN_RATIO * vs or vb < MIN_SHARE * n:
        why = (f"too few telling pixels in view ({n}; {tally} fit)" if vb < MIN_VOTES else
               f"of {n} telling pixels, {tally} fit: not {MIN_RATIO:g} to 1" if vb < MIN_RATIO * vs else
               f"of {n} telling pixels only {vb} fit {best!r}")
        return Identification(asked=asked, verdict="ambiguous", seen_as=None, hypotheses=hyps, telling_px=n,
                              openings=_openings(site, None, t_w_c, frame),
                              reason=f"cannot tell which of the man-ways {ids} this opening is: {why}")
    verdict = "asked" if best == asked else "other"
    what = (f"the opening is {best!r}, as asked" if verdict == "asked" else
            f"the opening is {best!r}, not the asked {asked!r}")
    return Identification(asked=asked, verdict=verdict, seen_as=best, hypotheses=hyps, telling_px=n,
                          openings=_openings(site, best, t_w_c, frame),
                          reason=f"{what}: of {n} pixels where the man-ways' layouts differ, {tally} fit")


def _openings(site, seen_as: str | None, t_w_c: np.ndarray, frame: RGBDFrame) -> list[OpeningSeen]:
    found = find_openings(frame, t_w_c)
    out = []
    for y, z, w in found:
        name = None
        if seen_as is not None:
            for m in site.manways:
                dy = site.c_offset_y_m(m.id) - site.c_offset_y_m(seen_as)
                if abs(y - dy) < MATCH_M and abs(z - m.center_m[1]) < MATCH_M:
                    name = m.id
        out.append(OpeningSeen(y_m=round(y, 3), z_m=round(z, 3), width_m=round(w, 3), manway=name,
                               taken=abs(y) < MATCH_M))
    return out
