"""The one entry point of perception: the compartment's world pose from one RGB-D frame.

Pipeline (``method="hybrid"``): the DOPE-style network finds the projected cuboid keypoints
in the colour image; PnP turns them into a pose; ICP registers the depth cloud, cropped
around that pose, to the compartment model sampled from the twin's geometry (depth and yaw),
and a 1-D search against the depth image fixes the position along the wall
(:func:`perception.icp.align_along_wall`); the fit's fitness and inlier RMSE decide whether
the pose is reported. ``method="dope"`` stops after
PnP; ``method="icp"`` is the paper's "ICP alone" baseline (uninformed start, no crop, no
floor prior).

The floor prior (default): the compartment stands upright on the floor (z = 0), so its
pose has three unknowns, x, y and yaw. PnP solves for those three, given the camera's world
pose from the robot's own kinematics (``frame.t_world_color``), and ICP's result is projected
onto them after each level. ``floor_prior=False`` gives 6D PnP and 6D ICP.

Nothing found (no detection, a depth image without points, a fit below the confidence
thresholds) gives ``found=False`` with the reason, and no pose.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import torch

from perception import icp
from perception.dope import DOWNSAMPLE, INPUT_SIZE, DopeNet, downsample, extract_keypoints, load_checkpoint, to_tensor
from perception.pnp import cuboid_keypoints_c, solve_pnp, solve_pnp_planar
from perception.train import DEFAULT_CHECKPOINT
from twin import constants as c
from twin.camera import RGBDFrame
from twin.errors import InvalidInputError, UnknownNameError
from twin.model import load_model
from twin.transforms import mat_to_quat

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

    def transform(self) -> np.ndarray:
        """The found pose as a 4 x 4 world transform (raises if nothing was found)."""
        from twin.errors import NotFoundError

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
                "timing_ms": {k: round(v, 2) for k, v in self.timing_ms.items()}}


def _num(x: float):
    return None if not np.isfinite(x) else round(float(x), 6)


def _quat_mat(q):
    from twin.transforms import quat_to_mat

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


def _result(found, reason, method, t, fit, rmse, timing, kp=None, cand=None, dope=None) -> PoseEstimate:
    pos = None if t is None or not found else t[:3, 3].copy()
    quat = None if t is None or not found else mat_to_quat(t[:3, :3])
    return PoseEstimate(found, reason, method, pos, quat, fit, rmse, timing, kp, cand, dope)


def estimate_compartment_pose(frame: RGBDFrame, method: str = "hybrid", model: mujoco.MjModel | None = None,
                              net: DopeNet | None = None, floor_prior: bool = True,
                              min_fitness: float = MIN_FITNESS, max_rmse_m: float = MAX_RMSE_M,
                              depth_stride: int = 2) -> PoseEstimate:
    """The compartment's world pose from ``frame`` (colour 1280 x 720 uint8, depth [m] with
    0 = hole, their intrinsics and world poses). ``model``: the MuJoCo model whose
    compartment geometry ICP registers (default: the twin's scene); ``net``: the DOPE network
    (default: the committed checkpoint). See the module doc for the methods and the floor
    prior. Returns a :class:`PoseEstimate`; it never guesses: ``found`` is False when
    nothing trustworthy was found."""
    if method not in METHODS:
        raise UnknownNameError(f"no method {method!r}; valid: {list(METHODS)}")
    want = (INPUT_SIZE[1] * DOWNSAMPLE, INPUT_SIZE[0] * DOWNSAMPLE, 3)
    if frame.color.shape != want:
        raise InvalidInputError(f"frame.color must be {want} (the D435i colour stream at 1280 x 720), "
                                f"got {frame.color.shape}")
    if depth_stride not in (1, 2, 3, 4):
        raise InvalidInputError(f"depth_stride must be 1-4, got {depth_stride}")
    t_start = time.perf_counter()
    timing: dict = {}
    model = default_model() if model is None else model

    def lap(name, t0):
        timing[name] = (time.perf_counter() - t0) * 1e3

    nan = float("nan")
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
        if ok.sum() < MIN_KEYPOINTS or not ok[-1]:
            timing["total"] = (time.perf_counter() - t_start) * 1e3
            return _result(False, "no_detection", method, None, nan, nan, timing, kp)
        obj = cuboid_keypoints_c()[ok]
        if floor_prior:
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
    if method == "icp":
        res = icp.register(pts, icp.uninformed_init(pts, frame.t_world_depth), model, camera=cam,
                           floor_prior=False, crop=False, levels=icp.LEVELS_6D)
    else:
        res = icp.register(pts, t_dope, model, camera=cam, floor_prior=floor_prior, depth=frame.depth,
                           levels=icp.LEVELS if floor_prior else icp.LEVELS_6D)
    lap("icp", t0)
    timing["total"] = (time.perf_counter() - t_start) * 1e3
    good = res.fitness >= min_fitness and res.rmse_m <= max_rmse_m and res.n_points >= MIN_POINTS
    return _result(good, "ok" if good else "low_confidence", method, res.t_world_c, res.fitness,
                   res.rmse_m, timing, kp, res.t_world_c, t_dope)
