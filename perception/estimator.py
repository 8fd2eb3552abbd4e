"""The one entry point of perception: the compartment's world pose from one RGB-D frame.

Pipeline (``method="hybrid"``): the frame is corrected with the session's camera
calibration if there is one (:mod:`perception.camcheck`) and its depth checked against the
floor (:mod:`perception.floorcheck`: bias, scale, tilt, and the stereo noise it shows
now); the DOPE-style network finds the projected cuboid keypoints in the colour image;
PnP turns them into a pose; ICP registers the depth cloud, cropped around that pose, to the
compartment model sampled from the twin's geometry (depth and yaw); the wall is then fitted
as built (:mod:`perception.wallfit`: its plane, the position along it over +-1 m, the
man-way's centre and radius, the wall's width), and the gate (:mod:`perception.gate`)
decides whether the pose is reported. ``method="dope"`` stops after PnP; ``method="icp"``
is the paper's "ICP alone" baseline (uninformed start, no crop, no floor prior).

The floor prior (default): the compartment stands upright on the floor (z = 0), so its
pose has three unknowns, x, y and yaw. PnP solves for those three, given the camera's world
pose from the robot's own kinematics (``frame.t_world_color``), and ICP's result is projected
onto them after each level. ``floor_prior=False`` gives 6D PnP and 6D ICP.

Nothing found (no detection, a depth image without points, a pose the gate refuses) gives
``found=False`` with the reason, and no pose; ``checks`` says what each check found.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import torch

from manway.perception import floorcheck, gate, icp, walldetect, wallfit
from manway.perception.camcheck import Calibration, apply_calibration
from manway.perception.dope import (
    DOWNSAMPLE,
    INPUT_SIZE,
    DopeNet,
    downsample,
    extract_keypoints,
    load_checkpoint,
    to_tensor,
)
from manway.perception.pnp import cuboid_keypoints_c, solve_pnp, solve_pnp_planar
from manway.perception.train import DEFAULT_CHECKPOINT
from manway.twin import constants as c
from manway.twin.camera import RGBDFrame
from manway.twin.errors import InvalidInputError, UnknownNameError
from manway.twin.model import load_model
from manway.twin.transforms import mat_to_quat

METHODS = ("hybrid", "dope", "icp")
MIN_FITNESS = 0.7  # share of the cropped scene points the model must explain
MAX_RMSE_M = 0.03  # inlier RMSE of the final ICP level (its correspondences reach 0.04 m)
MIN_POINTS = 500  # scene points left after cropping and voxel filtering
MIN_KEYPOINTS = 3  # keypoints (with the centroid) for PnP: 6 equations for 3 unknowns


@dataclass(frozen=True)
class PoseEstimate:
    """The compartment frame C in the world: ``position_m`` (3,) [m] and ``quat_wxyz`` (4,),
    both None when ``found`` is False; ``reason`` says why (``"ok"``, ``"empty_depth"``,
    ``"no_detection"``, ``"low_confidence"``). ``fitness`` and ``rmse_m`` are the ICP fit's
    confidence (NaN for ``method="dope"``), ``timing_ms`` the stages' wall times, and
    ``candidate`` the pose the method arrived at before the confidence gate (4 x 4, or None
    without one; for evaluation, never to act on)."""

    found: bool
    reason: str
    method: str
    position_m: np.ndarray | None
    quat_wxyz: np.ndarray | None
    fitness: float
    rmse_m: float
    timing_ms: dict
    keypoints_px: np.ndarray | None = None
    candidate: np.ndarray | None = field(default=None, repr=False)
    dope_candidate: np.ndarray | None = field(default=None, repr=False)
    checks: dict = field(default_factory=dict, repr=False)

    def transform(self) -> np.ndarray:
        """The found pose as a 4 x 4 world transform (raises if nothing was found)."""
        from manway.twin.errors import NotFoundError

        if not self.found:
            raise NotFoundError(f"no compartment pose: {self.reason}")
        t = np.eye(4)
        t[:3, :3] = _quat_mat(self.quat_wxyz)
        t[:3, 3] = self.position_m
        return t

    def to_dict(self) -> dict:
        return {"found": self.found, "reason": self.reason, "method": self.method,
                "position_m": None if self.position_m is None else self.position_m.tolist(),
                "quat_wxyz": None if self.quat_wxyz is None else self.quat_wxyz.tolist(),
                "fitness": _num(self.fitness), "rmse_m": _num(self.rmse_m),
                "timing_ms": {k: round(v, 2) for k, v in self.timing_ms.items()},
                "checks": self.checks}


def _num(x: float):
    return None if not np.isfinite(x) else round(float(x), 6)


def _quat_mat(q):
    from manway.twin.transforms import quat_to_mat

    return quat_to_mat(np.asarray(q))


@functools.lru_cache(maxsize=1)
def default_model() -> mujoco.MjModel:
    """The twin's scene model (the compartment's geometry for ICP), loaded once."""
    return load_model(c.SCENE_XML)


@functools.lru_cache(maxsize=2)
def default_network(path: str = str(DEFAULT_CHECKPOINT)) -> DopeNet:
    """The committed checkpoint, loaded once."""
    return load_checkpoint(Path(path))


def detect_keypoints(color: np.ndarray, net: DopeNet):
    """Run the network on a 1280 x 720 colour frame; a :class:`perception.dope.Detection`."""
    with torch.no_grad():
        b, a = net(to_tensor(downsample(color)))
    return extract_keypoints(torch.sigmoid(b)[0].numpy(), a[0].numpy())


def _result(found, reason, method, t, fit, rmse, timing, kp=None, cand=None, dope=None, checks=None) -> PoseEstimate:
    pos = None if t is None or not found else t[:3, 3].copy()
    quat = None if t is None or not found else mat_to_quat(t[:3, :3])
    return PoseEstimate(found, reason, method, pos, quat, fit, rmse, timing, kp, cand, dope, checks or {})


def estimate_compartment_pose(frame: RGBDFrame, method: str = "hybrid", model: mujoco.MjModel | None = None,
                              net: DopeNet | None = None, floor_prior: bool = True,
                              min_fitness: float = MIN_FITNESS, max_rmse_m: float = MAX_RMSE_M,
                              depth_stride: int = 2, calibration: Calibration | None = None,
                              wall: wallfit.WallLayout | None = None) -> PoseEstimate:
    """The compartment's world pose from ``frame`` (colour 1280 x 720 uint8, depth [m] with
    0 = hole, their intrinsics and world poses). ``model``: the MuJoCo model whose
    compartment geometry ICP registers (default: the twin's scene: the design, never the
    plant's as-built one); ``net``: the DOPE network (default: the committed checkpoint);
    ``calibration``: this session's camera check (None: the camera was not checked, so the
    depth must be verified against the floor in this frame); ``wall``: the site's front wall
    about the asked man-way (:class:`perception.wallfit.WallLayout`, its ends and other
    openings; None: the testbed's) that the as-built fit models. See the module doc for the
    methods and the floor prior. ``min_fitness`` and ``max_rmse_m`` are the baselines'
    gate (``"icp"``); the hybrid's is :mod:`perception.gate`. Returns a
    :class:`PoseEstimate`; it never guesses: ``found`` is False when nothing trustworthy
    was found."""
    if method not in METHODS:
        raise UnknownNameError(f"no method {method!r}; valid: {list(METHODS)}")
    want = (INPUT_SIZE[1] * DOWNSAMPLE, INPUT_SIZE[0] * DOWNSAMPLE, 3)
    if frame.color.shape != want:
        raise InvalidInputError(f"frame.color must be {want} (the D435i colour stream at 1280 x 720), "
                                f"got {frame.color.shape}")
    if depth_stride not in (1, 2, 3, 4):
        raise InvalidInputError(f"depth_stride must be 1-4, got {depth_stride}")
    t_start, cpu_start = time.perf_counter(), time.process_time()
    timing: dict = {}
    model = default_model() if model is None else model

    def lap(name, t0):
        timing[name] = (time.perf_counter() - t0) * 1e3

    nan = float("nan")
    checks: dict = {}
    fc = None
    if method == "hybrid":
        if calibration is not None:
            frame = apply_calibration(frame, calibration)
        t0 = time.perf_counter()
        fc = floorcheck.floor_check(frame.depth, frame.k_depth, frame.t_world_depth)
        lap("floor", t0)
        checks["floor"] = fc.to_dict()
        checks["camera_checked"] = calibration is not None
    if method in ("hybrid", "icp"):
        if int(np.count_nonzero(frame.depth > 0)) < MIN_POINTS:
            timing["total"] = (time.perf_counter() - t_start) * 1e3
            return _result(False, "empty_depth", method, None, 0.0, float("inf"), timing)
    kp = t_dope = None
    if method in ("hybrid", "dope"):
        t0 = time.perf_counter()
        det = detect_keypoints(frame.color, default_network() if net is None else net)
        lap("dope", t0)
        kp = det.uv
        t0 = time.perf_counter()
        ok = det.found
        detected = ok.sum() >= MIN_KEYPOINTS and ok[-1]
        if not detected and (method == "dope" or not floor_prior):
            timing["total"] = (time.perf_counter() - t_start) * 1e3
            return _result(False, "no_detection", method, None, nan, nan, timing, kp, checks=checks)
        obj = cuboid_keypoints_c()[ok]
        if not detected:
            t_dope = None  # the hybrid looks for the wall in the depth alone
        elif floor_prior:
            t_dope, _ = solve_pnp_planar(obj, det.uv[ok], frame.k_color, frame.t_world_color)
        else:
            init = None
            if ok.sum() < 6:  # DLT needs 6: start from the planar solution
                init = np.linalg.inv(frame.t_world_color) @ solve_pnp_planar(
                    obj, det.uv[ok], frame.k_color, frame.t_world_color)[0]
            t_cam_c, _ = solve_pnp(obj, det.uv[ok], frame.k_color, init)
            t_dope = frame.t_world_color @ t_cam_c
        lap("pnp", t0)
        if method == "dope":
            timing["total"] = (time.perf_counter() - t_start) * 1e3
            return _result(True, "ok", method, t_dope, nan, nan, timing, kp, t_dope, t_dope)
    t0 = time.perf_counter()
    pts = frame.point_cloud("world", stride=depth_stride)
    lap("cloud", t0)
    t0 = time.perf_counter()
    cam = (frame.k_depth, frame.t_world_depth)
    if method == "icp" or not floor_prior:
        if method == "icp":
            res = icp.register(pts, icp.uninformed_init(pts, frame.t_world_depth), model, camera=cam,
                               floor_prior=False, crop=False, levels=icp.LEVELS_6D)
        else:
            res = icp.register(pts, t_dope, model, camera=cam, floor_prior=False, levels=icp.LEVELS_6D)
        lap("icp", t0)
        timing["total"] = (time.perf_counter() - t_start) * 1e3
        good = res.fitness >= min_fitness and res.rmse_m <= max_rmse_m and res.n_points >= MIN_POINTS
        return _result(good, "ok" if good else "low_confidence", method, res.t_world_c, res.fitness,
                       res.rmse_m, timing, kp, res.t_world_c, t_dope)
    # hybrid with the floor prior: ICP for the wall's plane from the network's pose, the
    # as-built fit for the rest; when the network found nothing or its pose is refused, the
    # vertical planes of the depth are tried too (a pose is taken only if one alone passes)
    noise = fc.noise_factor if fc is not None and fc.verified else (
        calibration.noise_factor if calibration is not None else 1.0)
    tried: list[tuple[str, _Candidate]] = []
    if t_dope is not None:
        res = icp.register(pts, t_dope, model, camera=cam, floor_prior=True, levels=icp.LEVELS, evaluate=False)
        lap("icp", t0)
        t0 = time.perf_counter()
        tried.append(("network", _refine(frame, pts, res.t_world_c, model, noise, fc, calibration, wall)))
        lap("wall", t0)
    if not tried or not tried[0][1].verdict.accepted:
        t0 = time.perf_counter()
        for tp in walldetect.vertical_planes(pts[::3], frame.t_world_depth[:3, 3]):
            if any(_same_wall(tp, cnd.t) for _, cnd in tried):
                continue
            tried.append(("depth", _refine(frame, pts, tp, model, noise, fc, calibration, wall)))
        lap("depth_walls", t0)
    timing["total"] = (time.perf_counter() - t_start) * 1e3
    timing["cpu"] = (time.process_time() - cpu_start) * 1e3  # this process's CPU time: on a busy machine
    if not tried:
        return _result(False, "no_detection", method, None, nan, nan, timing, kp, checks=checks)
    if fc.verified and not fc.consistent:
        # the floor judged again without the compartment's foot and stand (C x -1.0..1.3 m,
        # y +-1.3 m) under the best candidate: noisy depth of a wall's foot passes for floor
        best0 = max(tried, key=lambda x: x[1].wfit.taken.score.agreement)[1]
        fc2 = floorcheck.floor_check(frame.depth, frame.k_depth, frame.t_world_depth,
                                     exclude_c=(best0.t, (-1.0, 1.3, -1.3, 1.3)))
        checks["floor_without_compartment"] = fc2.to_dict()
        if fc2.verified:
            fc = fc2
            tried = [(src, _regate(cnd, fc)) for src, cnd in tried]
    acc = [(src, cnd) for src, cnd in tried if cnd.verdict.accepted]
    distinct = [cnd for i, (_, cnd) in enumerate(acc) if not any(_same_pose(cnd.t, o.t) for _, o in acc[:i])]
    src, best = acc[0] if acc else max(tried, key=lambda x: x[1].wfit.taken.score.agreement)
    verdict = best.verdict
    reasons = list(verdict.reasons)
    if len(distinct) > 1:
        reasons = [f"{len(distinct)} different walls pass the checks"]
    ok = bool(acc) and len(distinct) == 1
    checks["source"] = src
    checks["candidates"] = [{"source": sc, "accepted": cn.verdict.accepted, "reasons": list(cn.verdict.reasons)}
                            for sc, cn in tried]
    checks["gate"] = verdict.model_copy(update={"accepted": ok, "reasons": tuple(reasons)}).model_dump()
    checks["as_built"] = best.wfit.taken.model_dump()
    checks["along_wall"] = {"coarse_dy_m": round(best.wfit.along.dy_m, 4), "bounded": best.wfit.along.bounded}
    return _result(ok, "ok" if ok else "low_confidence", method, best.t, best.fitness, best.rmse_m, timing, kp,
                   best.t, t_dope, checks)


@dataclass(frozen=True)
class _Candidate:
    t: np.ndarray
    wfit: wallfit.WallFit
    verdict: gate.GateResult
    fitness: float
    rmse_m: float
    gate_input: gate.GateInput


def _refine(frame: RGBDFrame, pts: np.ndarray, t_init: np.ndarray, model, noise: float, fc,
            calibration, wall: wallfit.WallLayout | None = None) -> _Candidate:
    """The as-built wall fit from a pose whose wall plane is roughly right, its confidence
    and the gate's verdict."""
    wfit = wallfit.as_built_fit(frame.depth, frame.k_depth, frame.t_world_depth, pts[::2], t_init, noise,
                                layout=wall)
    t_final, taken = wfit.t_world_c, wfit.taken
    cam = (frame.k_depth, frame.t_world_depth)
    cam_c = np.linalg.inv(t_final) @ np.append(frame.t_world_depth[:3, 3], 1.0)
    wall_dist = float(np.linalg.norm(cam_c[:3] - [0.0, 0.0, taken.manway_z_m]))
    corr = max(icp.LEVELS[-1][1], gate.max_rmse_m(noise, wall_dist, frame.k_depth.fx))
    ev_fit, ev_rmse = icp.confidence(pts, t_final, model, cam, corr)
    gi = gate.GateInput(floor_verified=fc.verified, floor_consistent=fc.consistent,
                        camera_checked=calibration is not None, noise_factor=float(noise),
                        fitness=ev_fit, rmse_m=ev_rmse, wall_distance_m=wall_dist, fx_px=frame.k_depth.fx,
                        agreement=taken.score.agreement, agree_points=taken.score.agree,
                        rim_seen=taken.rim_seen, model=wfit.model, determined=wfit.determined,
                        wall_reason=wfit.reason)
    return _Candidate(t_final, wfit, gate.judge(gi), ev_fit, ev_rmse, gi)


def _regate(cnd: _Candidate, fc) -> _Candidate:
    """The candidate judged again with another floor check."""
    from dataclasses import replace

    gi = replace(cnd.gate_input, floor_verified=fc.verified, floor_consistent=fc.consistent)
    return replace(cnd, verdict=gate.judge(gi), gate_input=gi)


def _same_wall(a: np.ndarray, b: np.ndarray) -> bool:
    """Two poses on one wall plane (within 10 cm and 5 deg), wherever along it."""
    rel = np.linalg.inv(b) @ a
    return abs(rel[0, 3]) < 0.10 and abs(np.degrees(np.arctan2(rel[1, 0], rel[0, 0]))) < 5.0


def _same_pose(a: np.ndarray, b: np.ndarray) -> bool:
    rel = np.linalg.inv(b) @ a
    return float(np.hypot(rel[0, 3], rel[1, 3])) < 0.02 and abs(np.degrees(np.arctan2(rel[1, 0], rel[0, 0]))) < 1.0
