"""Perceiving with recovery: what the PERCEIVE phase does to get a pose it may act on, and
the views it moves to when the first is refused (active perception).

A session (:func:`perceive`):

1. *Camera check* (:mod:`perception.camcheck`): one frame in the ``camera_check`` pose,
   the camera's mounting and depth bias/scale fitted against the robot's own deck; a check
   that does not verify, or that finds the camera beyond what may be corrected, ends the
   session with its reason (the camera needs recalibrating: nothing is estimated with it).
2. At the current view, up to :data:`SINGLE_FRAMES` frames, then a fused set of
   :data:`FUSE_FRAMES` still frames (:mod:`perception.fusion`) when the stereo noise is
   high or a frame was refused for its fit.
3. Then better views, planned from the roughest pose seen (an estimate the gate refused,
   or the network's alone, :func:`plan_views`): on the wall's axis 2 m out, nearer (1.5 and
   1.2 m: the stereo noise grows with the square of the distance), and 2 m out 35 deg to
   either side (around an occluder, first on the side away from what it hides), ordered by
   why the frames were refused; with nothing to plan from, a step back for a wider view. The observer moves the
   robot and verifies each move like every other; a move it refuses is skipped.
4. A pose is *confirmed* when two accepted estimates from different frames agree within
   :data:`AGREE_M` / :data:`AGREE_DEG`; the more precise one is kept (the smaller depth
   tolerance at the wall, then the better agreement with the depth), its as-built man-way
   diameter the inverse-variance pool of every agreeing estimate's fit (:func:`pool_diameter`).
   An accepted estimate that no other confirms is never returned. Where the pooled
   diameter's sigma is over :data:`CLOSE_LOOK_SIGMA_M` (a far view), a *closer look*: the
   camera moves to :data:`VIEW_NEAR_M` on the man-way's axis and the frames there that
   agree with the pose join the pool (the pose stays the confirmed one).
5. With a site of several man-ways, each estimate the gate accepts is identified against
   the site's layout (``identify``, :func:`perception.openings.identify`): one at another
   man-way is refused and the next views are planned at the asked one (its pose from the
   site's layout); one the frame cannot tell apart is refused and a wider view taken. Only
   estimates identified as the asked man-way confirm each other.

The observer (the server's PERCEIVE adapter, or the benchmark's) supplies frames and moves;
the policy is the same for both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from manway.perception import camcheck
from manway.perception.estimator import PoseEstimate
from manway.perception.fusion import fuse_depth
from manway.twin.camera import RGBDFrame
from manway.twin.transforms import wrap_angle

SINGLE_FRAMES = 3
CHECK_ATTEMPTS = 3  # check frames without depth taken again
FUSE_FRAMES = 8
MAX_MOVES = 4
AGREE_M, AGREE_DEG = 0.008, 0.5
# the share of a frame's diameter error that the session's other frames share (pool): measured
# on 3 frames at each of 10 views 2.2-3.0 m out (tools/calibrate_diameter_sigma.py --same-view)
POOL_CORR = 0.6  # measured 0.52-0.55
# a confirmed as-built diameter whose sigma is over this [m] (a view from ~2.2 m or farther) is
# measured again from VIEW_NEAR_M on the man-way's axis (perceive's closer look)
CLOSE_LOOK_SIGMA_M = 0.002
CLOSE_LOOK_GAIN_M = 0.3  # and the camera farther out than VIEW_NEAR_M by this [m] (else no move)
NOISY = 2.5  # a measured noise factor above this: fuse frames at once
VIEW_AXIS_M, VIEW_NEAR_M, VIEW_CLOSE_M = 2.0, 1.5, 1.2
VIEW_WIDE_M = 2.6  # an opening that cannot be told from the site's others: a wider view
FUSE_NOISY = 16  # frames fused at a view where the stereo noise is high
STEP_BACK_M = 1.2  # with nothing to plan from, the camera steps back this far
SIDE_BEARINGS_DEG = (35.0, 55.0)  # the views around an occluder
OCCLUDED = 0.12  # a share of the model hidden behind something in front that calls for them
PERCEIVE_TILT_DEG = 20.0  # the perceive keyframe looks this far down
MANWAY_HEIGHT_M = 1.15


@dataclass(frozen=True)
class View:
    """A place to perceive from: the colour camera's floor position ``cam_xy`` (2,) [m] and
    heading [rad] in the world, the arm's tilt [rad] off the perceive keyframe (+ looks
    further down), and a ``label`` for the log."""

    cam_xy: tuple[float, float]
    heading_rad: float
    tilt_rad: float
    label: str
    around_w: tuple[float, float, float] | None = None  # the rough compartment it was planned from


class Observer(Protocol):
    """What a session needs from the robot (see the module doc)."""

    def check_frame(self) -> tuple[RGBDFrame, np.ndarray] | None:
        """A frame in the ``camera_check`` pose and the base's world pose (4 x 4) it was taken
        from; the arm goes back to perceive after it. None if the move was refused."""

    def frame(self) -> RGBDFrame | None:
        """A fresh frame at the current view (None: none came)."""

    def move_to(self, view: View) -> str | None:
        """Move to ``view``, verified; None when there, else why not."""


@dataclass
class Session:
    """What a session did: the confirmed ``estimate`` (None: refused, ``reason`` says why),
    the ``first`` single-frame estimate, every estimate the gate ``accepted`` (for the
    benchmark's count of confident errors), the camera check, the views visited, the frames
    and fused sets used, and a log in words."""

    estimate: PoseEstimate | None = None
    reason: str = ""
    first: PoseEstimate | None = None
    first_frame: RGBDFrame | None = field(default=None, repr=False)
    final_frame: RGBDFrame | None = field(default=None, repr=False)
    accepted: list = field(default_factory=list)
    identification: object | None = None  # perception.openings.Identification of the confirmed pose
    camera: dict = field(default_factory=dict)
    views: list = field(default_factory=list)
    frames: int = 0
    fused: int = 0
    log: list = field(default_factory=list)


def _yaw(t: np.ndarray) -> float:
    return float(np.arctan2(t[1, 0], t[0, 0]))


def agree(a: PoseEstimate, b: PoseEstimate, tol_m: float = AGREE_M, tol_deg: float = AGREE_DEG) -> bool:
    """Whether two found estimates give the same pose (planar position and yaw)."""
    ta, tb = a.transform(), b.transform()
    d = float(np.linalg.norm(ta[:2, 3] - tb[:2, 3]))
    return d <= tol_m and abs(float(np.degrees(wrap_angle(_yaw(ta) - _yaw(tb))))) <= tol_deg


def _measured_diameter(e: PoseEstimate) -> tuple[float, float] | None:
    """An estimate's as-built diameter [m] and its 1-sigma [m] where it measured one (the
    frame's own, :func:`perception.wallfit.diameter_sigma`; a record without it: the plant
    model's fixed prior for a measured diameter)."""
    ab = e.checks.get("as_built")
    if not isinstance(ab, dict) or ab.get("model") != "as_built" or not ab.get("seen", {}).get("r", True):
        return None
    from manway.twin.plant_model import SIGMA_DIAMETER_MEASURED_M

    pooled = ab.get("manway_diameter_single_m") is not None  # the frame's own fit kept beside the pool's
    d = ab["manway_diameter_single_m"] if pooled else ab["manway_diameter_m"]
    s = ab.get("manway_diameter_single_sigma_m") if pooled else ab.get("manway_diameter_sigma_m")
    return float(d), float(SIGMA_DIAMETER_MEASURED_M if s is None else s)


def _measured_z(e: PoseEstimate) -> tuple[float, float] | None:
    """An estimate's as-built man-way centre height [m] and its 1-sigma [m] where it
    measured one with its own sigma (:func:`perception.wallfit.centre_z_sigma`); None
    otherwise (a record without it keeps the plant model's fixed prior)."""
    ab = e.checks.get("as_built")
    if not isinstance(ab, dict) or ab.get("model") != "as_built" or not ab.get("seen", {}).get("zc", True):
        return None
    pooled = ab.get("manway_z_single_m") is not None
    z = ab["manway_z_single_m"] if pooled else ab.get("manway_z_m")
    s = ab.get("manway_z_single_sigma_m") if pooled else ab.get("manway_z_sigma_m")
    return None if z is None or s is None else (float(z), float(s))


def pool(values, sigmas, corr: float = POOL_CORR) -> tuple[float, float]:
    """Estimates ``values`` of one quantity with 1-sigma ``sigmas`` pooled: the
    inverse-variance weighted mean and its sigma. The frames are not independent (the same
    rim on the same pixel grid, often from the same view): their errors share ``corr`` of
    their variance, so the pooled sigma is that of a weighted mean of equicorrelated
    estimates, never under ``sqrt(corr)`` times the best frame's; and where the frames
    scatter more than their sigmas say (the weighted chi-square per degree of freedom over
    1), it grows by the square root of that ratio (the Birge ratio)."""
    d, s = np.asarray(values, float), np.asarray(sigmas, float)
    if d.shape != s.shape or d.size == 0 or np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"pool: one positive finite sigma per value expected, got values {list(d)}, sigmas {list(s)}")
    w = 1.0 / s**2
    mean = float(np.sum(w * d) / np.sum(w))
    a = w / np.sum(w)
    # var(sum a_i e_i) with cov_ij = corr s_i s_j (i != j), s_i^2 (i == j)
    var = float((1 - corr) * np.sum(a**2 * s**2) + corr * np.sum(a * s) ** 2)
    if d.size > 1:
        chi2 = float(np.sum(w * (d - mean) ** 2)) / (d.size - 1)
        var *= max(1.0, chi2)
    return mean, float(np.sqrt(var))


def pool_diameter(best: PoseEstimate, peers: list[PoseEstimate]) -> None:
    """The confirmed estimate's as-built man-way diameter [m] pooled (:func:`pool`) over the
    fits of every accepted estimate that agrees with its pose (``peers``, ``best`` among
    them, each from its own frame or fused set) where each measured it, each weighted by
    its own sigma (what the frame measured: the range, the rim in view, the fit's plateau,
    :func:`perception.wallfit.diameter_sigma`): a close view pins the diameter to a
    millimetre, one from 3 m scatters by several, so the close one leads and the pooled
    sigma is the plant model's. The frame's own value and sigma are kept beside it
    (``manway_diameter_single_m`` / ``_single_sigma_m``) with the values pooled
    (``manway_diameter_frames_m``, their sigmas ``manway_diameter_frames_sigma_m``); with
    fewer than two measured nothing changes. The man-way centre's height is pooled alike
    where the frames measured it with its own sigma (:func:`perception.wallfit.centre_z_sigma`;
    ``manway_z_single_m`` / ``_single_sigma_m`` the frame's own), with the same frame-to-frame
    correlation :data:`POOL_CORR` (measured for the diameter, assumed for the height: the same
    rim on the same pixel grid)."""
    own_z = _measured_z(best)
    got_z = [m for m in (_measured_z(p) for p in peers) if m is not None]
    if own_z is not None and len(got_z) >= 2:  # the centre height alike (the same correlation assumed)
        z, sz = pool([m[0] for m in got_z], [m[1] for m in got_z])
        best.checks["as_built"] = {**best.checks["as_built"], "manway_z_m": z, "manway_z_sigma_m": sz,
                                   "manway_z_single_m": own_z[0], "manway_z_single_sigma_m": own_z[1]}
    own = _measured_diameter(best)
    got = [m for m in (_measured_diameter(p) for p in peers) if m is not None]
    if own is None or len(got) < 2:
        return
    d, s = pool([m[0] for m in got], [m[1] for m in got])
    best.checks["as_built"] = {**best.checks["as_built"], "manway_diameter_m": d, "manway_diameter_sigma_m": s,
                               "manway_diameter_single_m": own[0], "manway_diameter_single_sigma_m": own[1],
                               "manway_diameter_frames_m": [m[0] for m in got],
                               "manway_diameter_frames_sigma_m": [m[1] for m in got]}


def plan_views(t_w_c: np.ndarray, cam_height_m: float, reasons: list[str],
               occluded_share: float = 0.0, occluded_y_m: float | None = None,
               noise_factor: float = 1.0, rim_seen: float = 1.0) -> list[View]:
    """Views of the man-way wall of the rough pose ``t_w_c`` (4 x 4), best first for why the
    last frames were refused (``reasons``, and how much of the model was hidden behind
    something in front of it, ``occluded_share``, centred ``occluded_y_m`` [m] along the
    wall from the man-way; the measured ``noise_factor``; the share of the man-way's rim in
    view, ``rim_seen``): on the wall's axis at 2 m, 1.5 m and 1.2 m (the stereo noise grows
    with the square of the distance: first when it is high), and 2 m out at 35 and 55 deg to
    either side of the axis (around an occluder: first on the side away from what it hides);
    each with the arm tilted to put the man-way's centre (1.15 m high) in the middle of the
    image for a camera ``cam_height_m`` [m] above the floor."""
    why = " ".join(reasons).lower()
    yaw = _yaw(t_w_c)
    o = t_w_c[:2, 3]
    around = (float(o[0]), float(o[1]), yaw)

    def view(dist, bearing_deg, label):
        b = yaw + np.radians(bearing_deg)
        xy = o - dist * np.array([np.cos(b), np.sin(b)])
        heading = float(np.arctan2(*(o - xy)[::-1]))
        down = np.degrees(np.arctan2(cam_height_m - MANWAY_HEIGHT_M, dist))
        return View((float(xy[0]), float(xy[1])), heading, float(np.radians(down - PERCEIVE_TILT_DEG)), label, around)

    axis, near = view(VIEW_AXIS_M, 0.0, "axis 2.0 m"), view(VIEW_NEAR_M, 0.0, "axis 1.5 m")
    wide = view(VIEW_WIDE_M, 0.0, "axis 2.6 m")
    close = view(VIEW_CLOSE_M, 0.0, "axis 1.2 m")
    # a camera at bearing +b stands on C's -y side; an occluder at +y is passed on the -y side
    away = 1.0 if (occluded_y_m or 0.0) >= 0 else -1.0  # bearing sign of the side away from it
    sides = [view(VIEW_AXIS_M, sg * b, f"side {'-' if sg > 0 else '+'}y {b:.0f} deg")
             for b in SIDE_BEARINGS_DEG for sg in (away, -away)]
    if "cannot tell which" in why:  # identification: more of the wall in view
        order = [wide, axis, *sides]
    elif noise_factor > NOISY:
        order = [close, near, axis, *sides]
    elif occluded_share > OCCLUDED or rim_seen < 0.5 or "disagrees with the depth" in why:
        order = [*sides, axis, near]
    elif any(w in why for w in ("rmse", "little of the wall", "fitness")):
        order = [near, axis, *sides]
    else:
        order = [axis, near, *sides]
    return order


def _rough(ests: list[PoseEstimate]) -> np.ndarray | None:
    """The best rough pose among refused estimates: the gate's candidate that agreed most
    with the depth, else the network's pose."""
    best, score = None, -1.0
    for e in ests:
        if e.candidate is not None:
            a = float(e.checks.get("gate", {}).get("agreement", 0.0))
            if a > score:
                best, score = e.candidate, a
    if best is None:
        for e in ests:
            if e.dope_candidate is not None:
                return e.dope_candidate
    return best


def perceive(observer: Observer, estimate: Callable[..., PoseEstimate], model,
             max_moves: int = MAX_MOVES, fuse_frames: int = FUSE_FRAMES,
             identify: Callable[[np.ndarray, RGBDFrame], object] | None = None) -> Session:
    """Run a session (see the module doc). ``estimate(frame, calibration=...)`` is the
    estimator (:func:`perception.estimator.estimate_compartment_pose` with its model and
    network bound); ``model`` the robot's MuJoCo model (the camera check's reference);
    ``identify(t_w_c, frame)`` (None: a site of one man-way) says which man-way a pose is at
    (:func:`perception.openings.identify` with the site and the asked man-way bound; its
    result's ``verdict``, ``reason`` and ``seen_as``), and ``identify.site`` is the site."""
    s = Session()
    chk = None
    for attempt in range(1, CHECK_ATTEMPTS + 1):
        got = observer.check_frame()
        if got is None:
            s.reason = "camera check: no frame in the check pose (the move was refused or no fresh frame came)"
            return s
        frame, t_w_base = got
        chk = camcheck.camera_check(frame.depth, frame.k_depth, np.linalg.inv(t_w_base) @ frame.t_world_depth,
                                    model)
        s.log.append(f"camera check {attempt}: {chk.reason}: {chk.describe()}")
        if chk.reason != "too_few_reference_points":
            break  # a frame without depth (a dropout) is taken again; a verdict is final
    s.camera = chk.to_dict()
    if not (chk.verified and chk.correctable):
        s.reason = f"camera check failed ({chk.reason}): {chk.describe()}"
        return s
    cal = camcheck.Calibration.from_check(chk)
    confirmed: list[PoseEstimate] = []
    refused: list[PoseEstimate] = []
    reasons: list[str] = []
    frames_of: dict = {}
    idents: dict = {}
    hints: list[np.ndarray] = []  # where the asked man-way is, from an estimate identified as another
    wrong = {"at_view": False}

    def consider(e: PoseEstimate, label: str, f: RGBDFrame) -> PoseEstimate | None:
        if s.first is None:
            s.first, s.first_frame = e, f
        if not e.found:
            refused.append(e)
            why = "; ".join(e.checks.get("gate", {}).get("reasons", [])) or e.reason
            reasons.append(why)
            s.log.append(f"{label}: refused: {why}")
            return None
        if identify is not None:
            ident = identify(e.transform(), f)
            if ident.verdict not in ("asked", "single"):
                refused.append(e)
                reasons.append(ident.reason)
                s.log.append(f"{label}: refused: {ident.reason}")
                wrong["at_view"] = True  # this view shows the wrong (or an untold) opening: move on
                if ident.verdict == "other":
                    from manway.perception.openings import pose_of

                    hints.append(pose_of(identify.site, e.transform(), ident.seen_as, ident.asked))
                else:
                    hints.append(e.transform())
                return None
            idents[id(e)] = ident
            s.log.append(f"{label}: {ident.reason}")
        s.accepted.append(e)
        s.log.append(f"{label}: accepted")
        match = [c for c in confirmed if agree(c, e)]
        confirmed.append(e)
        frames_of[id(e)] = f
        if match:
            # the more precise of the two: the smaller depth tolerance at the wall (a nearer
            # or quieter view), then the better agreement (keeping the best-agreeing one kept
            # a far view's pose, up to 9 mm off, over the near view that confirmed it)
            best = min([match[0], e], key=lambda x: (x.checks.get("gate", {}).get("tolerance_m", 1.0),
                                                     -x.checks.get("gate", {}).get("agreement", 0.0)))
            s.final_frame = frames_of[id(best)]
            s.identification = idents.get(id(best))
            pool_diameter(best, [c for c in confirmed if agree(c, best)])
            return best
        return None

    last: dict = {"frame": frame}

    def at_view(label: str) -> PoseEstimate | None:
        frames: list[RGBDFrame] = []
        n_fuse = fuse_frames
        wrong["at_view"] = False
        for i in range(SINGLE_FRAMES):
            f = observer.frame()
            if f is None:
                continue
            frames.append(f)
            last["frame"] = f
            s.frames += 1
            e = estimate(f, calibration=cal)
            got = consider(e, f"{label} frame {i + 1}", f)
            if got is not None or wrong["at_view"]:
                return got
            noise = float(e.checks.get("floor", {}).get("noise_factor") or 1.0)
            if not e.found and i >= 1 and noise <= NOISY and e.reason == "no_detection":
                break  # a second frame without a detection: fusing will not find one either
            if not e.found and noise > NOISY:
                n_fuse = max(fuse_frames, FUSE_NOISY)
                break  # fuse at once, more frames
        while len(frames) < n_fuse:
            f = observer.frame()
            if f is None:
                break
            frames.append(f)
            s.frames += 1
        if len(frames) >= 2:
            s.fused += 1
            fused = fuse_depth(frames[-n_fuse:])
            e = estimate(fused, calibration=cal)
            got = consider(e, f"{label} fused ({min(len(frames), n_fuse)} frames)", fused)
            if got is not None or wrong["at_view"]:
                return got
            if e.found:  # a second fused set to confirm it
                frames2 = [f for f in (observer.frame() for _ in range(n_fuse)) if f is not None]
                s.frames += len(frames2)
                if len(frames2) >= 2:
                    s.fused += 1
                    fused2 = fuse_depth(frames2)
                    return consider(estimate(fused2, calibration=cal), f"{label} fused again", fused2)
        return None

    def closer_look(best: PoseEstimate) -> PoseEstimate:
        # a confirmed as-built diameter pinned loosely (a far view: the depth noise grows with
        # the square of the range) is measured again from near the man-way's axis, and the
        # frames there agreeing with the pose join the pool; the pose stays the confirmed one
        ab = best.checks.get("as_built") or {}
        sd = ab.get("manway_diameter_sigma_m")
        if _measured_diameter(best) is None or sd is None or float(sd) <= CLOSE_LOOK_SIGMA_M:
            return best
        tc = last["frame"].t_world_color
        cam_h = float(tc[2, 3])
        away = float(np.linalg.norm(tc[:2, 3] - best.transform()[:2, 3]))
        if away <= VIEW_NEAR_M + CLOSE_LOOK_GAIN_M:  # already about as near: nothing to gain by a move
            s.log.append(f"closer look skipped: the camera is {away:.2f} m out already (sigma "
                         f"{float(sd) * 1000:.1f} mm)")
            return best
        v = plan_views(best.transform(), cam_h, [])[1]  # on the axis, VIEW_NEAR_M out
        v = View(v.cam_xy, v.heading_rad, v.tilt_rad, f"closer look {VIEW_NEAR_M} m", v.around_w)
        why = observer.move_to(v)
        if why is not None:
            s.log.append(f"move to {v.label} refused: {why}; the diameter as measured "
                         f"(sigma {float(sd) * 1000:.1f} mm)")
            return best
        s.views.append(v.label)
        near_ests = []
        for i in range(SINGLE_FRAMES):
            f = observer.frame()
            if f is None:
                continue
            s.frames += 1
            e = estimate(f, calibration=cal)
            if not e.found:
                s.log.append(f"{v.label} frame {i + 1}: refused: {e.reason}")
                continue
            if identify is not None and identify(e.transform(), f).verdict not in ("asked", "single"):
                s.log.append(f"{v.label} frame {i + 1}: not the asked man-way")
                continue
            s.accepted.append(e)
            if agree(e, best):
                near_ests.append(e)
                s.log.append(f"{v.label} frame {i + 1}: agrees")
            else:
                s.log.append(f"{v.label} frame {i + 1}: does not agree with the confirmed pose: not pooled")
        if near_ests:
            peers = [c for c in confirmed if agree(c, best)] + near_ests
            pool_diameter(best, peers)  # from each frame's own fit (_measured_diameter), not the earlier pool
            got_ab = best.checks["as_built"]
            s.log.append(f"{v.label}: diameter {got_ab['manway_diameter_m']:.4f} m, sigma "
                         f"{got_ab['manway_diameter_sigma_m'] * 1000:.1f} mm (was {float(sd) * 1000:.1f})")
        return best

    got = at_view("view 1")
    moves = 0
    tried: set[str] = set()
    n_hints = 0
    while got is None and moves < max_moves:
        if len(hints) != n_hints:  # a new place to look at (the asked man-way): its views are new
            n_hints = len(hints)
            tried.clear()
        rough = hints[-1] if hints else _rough(refused + confirmed)
        cam_h = float(last["frame"].t_world_color[2, 3])
        if rough is None:  # nothing seen to plan from: step back for a wider view, once
            tc = last["frame"].t_world_color
            fwd = tc[:2, 2] / max(float(np.linalg.norm(tc[:2, 2])), 1e-9)
            views = [View((float(tc[0, 3] - STEP_BACK_M * fwd[0]), float(tc[1, 3] - STEP_BACK_M * fwd[1])),
                          float(np.arctan2(fwd[1], fwd[0])), 0.0, f"back {STEP_BACK_M} m")]
        else:
            last_ck = refused[-1].checks if refused else {}
            ab, gt_ = last_ck.get("as_built") or {}, last_ck.get("gate") or {}
            fl = last_ck.get("floor") or {}
            noise = float(fl.get("noise_factor") or 1.0) if fl.get("verified") else 1.0
            views = plan_views(rough, cam_h, reasons[-3:], float(ab.get("occluded_share", 0.0)),
                               ab.get("occluded_y_m"), noise, float(gt_.get("rim_seen", 1.0)))
        views = [v for v in views if v.label not in tried]
        if not views:
            break
        v = views[0]
        tried.add(v.label)
        why = observer.move_to(v)
        moves += 1
        if why is not None:
            s.log.append(f"move to {v.label} refused: {why}")
            continue
        s.views.append(v.label)
        got = at_view(v.label)
    if got is None:
        last = reasons[-1] if reasons else "no frames"
        s.reason = f"no confirmed pose after {s.frames} frames, {s.fused} fused sets, {len(s.views)} moves: {last}"
        return s
    if moves < max_moves:
        got = closer_look(got)
    s.estimate = got
    s.reason = "ok"
    return s


def obstacle_points(frame: RGBDFrame, t_w_c: np.ndarray | None, stride: int = 8,
                    z_range_m: tuple[float, float] = (0.05, 2.0), stands=None) -> np.ndarray:
    """What stands on the floor in a frame (world points (N, 2) [m], x and y): depth points
    between ``z_range_m`` high, less those of the compartment at ``t_w_c`` and its dam stand
    (its cuboid grown by 0.15 m, the stands' boxes likewise: ``stands``, ``((x, y) in C, size)``
    each, :func:`twin.assets_gen.job_stands_c`; None: the testbed's), which the collision checker
    knows already."""
    from manway.twin import constants as c

    p = frame.point_cloud("world", stride)
    p = p[(p[:, 2] > z_range_m[0]) & (p[:, 2] < z_range_m[1])]
    if t_w_c is not None and len(p):
        loc = (p - t_w_c[:3, 3]) @ t_w_c[:3, :3]
        lo, hi = c.CUBOID_MIN_C - 0.15, c.CUBOID_MAX_C + 0.15
        comp = np.all((loc >= lo) & (loc <= hi), axis=1)
        for (sx, sy), size in ((c.STAND_CENTER_C, c.STAND_SIZE_M),) if stands is None else stands:
            hx, hy = np.array(size[:2], float) / 2 + 0.15
            comp |= (np.abs(loc[:, 0] - sx) < hx) & (np.abs(loc[:, 1] - sy) < hy)
        p = p[~comp]
    return p[:, :2]


def path_clear(poses: np.ndarray, points_xy: np.ndarray, front_m: float, back_m: float, half_width_m: float,
               margin_m: float = 0.15) -> tuple[bool, float]:
    """Whether a base path (K, 3) (x [m], y [m], yaw [rad]) keeps its footprint (from
    ``back_m`` behind to ``front_m`` ahead of the base origin, ``half_width_m`` to each side,
    grown by ``margin_m``) clear of the points (N, 2) [m]; and the smallest clearance [m]."""
    if not len(points_xy):
        return True, float("inf")
    gap = float("inf")
    for x, y, yaw in poses[:: max(len(poses) // 60, 1)]:
        d = points_xy - [x, y]
        lx = d[:, 0] * np.cos(yaw) + d[:, 1] * np.sin(yaw)
        ly = -d[:, 0] * np.sin(yaw) + d[:, 1] * np.cos(yaw)
        dx = np.maximum(np.maximum(lx - front_m, -back_m - lx), 0.0)
        dy = np.maximum(np.abs(ly) - half_width_m, 0.0)
        gap = min(gap, float(np.min(np.hypot(dx, dy))))
    return gap >= margin_m, gap
