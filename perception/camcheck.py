"""The camera check: the depth camera's mounting (extrinsic) and its depth bias and scale,
measured against a reference the robot carries, its own base.

In the ``camera_check`` keyframe the wrist camera looks at the front-left corner of the
robot's deck from about 0.7 m: the deck's top, front and left faces, the top plate, the
pedestal and the floor around. Their geometry in the base frame comes from the MuJoCo
model (the base body's visual boxes and upright cylinders, and the floor z = 0), so it
is what the robot knows of itself, independent of the compartment, of its texture and of
the lighting. Three non-parallel planes fix all six degrees of freedom of the camera; two
parallel ones 0.35 m apart (floor and deck) fix the depth scale, and their different
depths across the image the bias.

:func:`camera_check` fits, by Gauss-Newton with Tukey weights on point-to-plane distances
(each depth point to its nearest sample of the reference, covered surfaces left out: a
surface hidden under another is a false valley 5 mm off), the eight unknowns: the
camera's true pose relative to the kinematic one, ``T_true = T_kin @ delta`` (rotation
vector ``w`` and translation ``t``, camera frame), the depth scale ``1 + s`` and bias
``b`` (``z_measured = (1 + s) z + b``). The robot's own arm, which the view also shows,
is not in the reference and drops out as outliers.
:func:`apply_calibration` then corrects every later frame of the same camera: its depth
and both cameras' poses.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Annotated

import mujoco
import numpy as np
from pydantic import Field, computed_field

from manway.twin import constants as c
from manway.twin.camera import Intrinsics, RGBDFrame, stereo_sigma_m
from manway.twin.errors import InvalidInputError, check_finite
from manway.twin.model import lookup
from manway.twin.records import Matrix4, Record, n_array, rounded, rounded_all

CHECK_KEY = "camera_check"
FLOOR_HALF_M = 1.6  # the floor reference: a square of this half size around the base
MAX_DIST_M = 0.04  # a point farther than this from every reference surface is an outlier
MIN_POINTS = 3000
TUKEY_C = 4.685
# the largest mounting error the check corrects; beyond it the camera must be recalibrated
MAX_CORRECT_M, MAX_CORRECT_DEG = 0.03, 2.0
MAX_CORRECT_SCALE, MAX_CORRECT_BIAS_M = 0.05, 0.06


@dataclass(frozen=True)
class Reference:
    """The check's reference in the base frame, sampled: ``points`` (N, 3) [m] on the
    surfaces the camera can see, their unit ``normals`` (N, 3), and a k-d tree over them."""

    points: np.ndarray
    normals: np.ndarray
    tree: object


def _grid(h0: float, h1: float, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    n0, n1 = max(int(np.ceil(2 * h0 / spacing)), 1), max(int(np.ceil(2 * h1 / spacing)), 1)
    g0, g1 = np.meshgrid((np.arange(n0) + 0.5) / n0 * 2 * h0 - h0, (np.arange(n1) + 0.5) / n1 * 2 * h1 - h1,
                         indexing="ij")
    return g0.ravel(), g1.ravel()


@functools.lru_cache(maxsize=4)
def _reference_cached(model: mujoco.MjModel, spacing_m: float) -> Reference:
    from scipy.spatial import cKDTree

    base = lookup(model, mujoco.mjtObj.mjOBJ_BODY, c.BODY_BASE)
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)  # qpos0: the base at the world origin
    mujoco.mj_kinematics(model, data)
    solids, pts, nrm = [], [], []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != base or model.geom_group[g] != 2:
            continue
        pos, rot, size = data.geom_xpos[g].copy(), data.geom_xmat[g].reshape(3, 3).copy(), model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            solids.append(("box", pos, rot, size[:3].copy()))
            for ax in range(3):
                o = [i for i in range(3) if i != ax]
                g0, g1 = _grid(size[o[0]], size[o[1]], spacing_m)
                for sign in (-1.0, 1.0):
                    local = np.zeros((len(g0), 3))
                    local[:, o[0]], local[:, o[1]], local[:, ax] = g0, g1, sign * size[ax]
                    pts.append(local @ rot.T + pos)
                    nrm.append(np.broadcast_to(sign * rot[:, ax], local.shape))
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER and abs(rot[2, 2]) > 0.99:
            r, hh = float(size[0]), float(size[1])
            solids.append(("cyl", pos, rot, np.array([r, hh])))
            na = max(int(np.ceil(2 * np.pi * r / spacing_m)), 8)
            ang = (np.arange(na) + 0.5) / na * 2 * np.pi
            nz = max(int(np.ceil(2 * hh / spacing_m)), 1)
            aa, z2 = np.meshgrid(ang, (np.arange(nz) + 0.5) / nz * 2 * hh - hh, indexing="ij")
            side_n = np.stack([np.cos(aa.ravel()), np.sin(aa.ravel()), np.zeros(aa.size)], 1)
            pts.append(pos + side_n * r + np.outer(z2.ravel(), [0, 0, 1.0]))
            nrm.append(side_n)
            g0, g1 = _grid(r, r, spacing_m)
            disc = g0**2 + g1**2 <= r**2
            top = np.stack([g0[disc], g1[disc], np.full(disc.sum(), hh)], 1) + pos
            pts.append(top)
            nrm.append(np.broadcast_to([0.0, 0.0, 1.0], top.shape))
    g0, g1 = _grid(FLOOR_HALF_M, FLOOR_HALF_M, 2 * spacing_m)
    floor = np.stack([g0, g1, np.zeros(len(g0))], 1)
    pts.append(floor)
    nrm.append(np.broadcast_to([0.0, 0.0, 1.0], floor.shape))
    p, n = np.vstack(pts), np.vstack(nrm)
    # drop what is covered (2 mm outside the surface is inside a solid) or turned to the floor
    probe = p + 0.002 * n
    covered = n[:, 2] < -0.5
    for kind, pos, rot, size in solids:
        local = (probe - pos) @ rot
        if kind == "box":
            covered |= np.all(np.abs(local) < size, axis=1)
        else:
            covered |= (np.hypot(local[:, 0], local[:, 1]) < size[0]) & (np.abs(local[:, 2]) < size[1])
    covered |= (p[:, 2] < 1e-6) & (np.abs(p[:, 0]) < 0.45) & (np.abs(p[:, 1]) < 0.35)  # floor under the deck
    p, n = p[~covered], np.ascontiguousarray(n[~covered])
    return Reference(p, n, cKDTree(p))


def reference(model: mujoco.MjModel, spacing_m: float = 0.01) -> Reference:
    """The reference of the check in the base frame: the base body's visual boxes and
    upright cylinders and the floor around it (the floor under the deck left out), sampled
    every ``spacing_m`` [m] (the floor every 2 ``spacing_m``), covered surfaces and those
    turned to the floor dropped; from the MuJoCo model, cached per model."""
    return _reference_cached(model, float(spacing_m))


def _rot(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / th
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * k @ k


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (N, 3) vectors."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1), np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], -2)


class CameraCheck(Record):
    """What the camera check against the robot's own deck found: the depth camera's
    mounting error and its depth scale and bias, measured before depth is trusted (one
    record: the API's and the run log's, :mod:`twin.records`)."""

    verified: bool = Field(description="the fit converged on enough deck points with every unknown resolved")
    correctable: bool = Field(description="small enough to correct for the run (else: recalibrate)")
    reason: str = Field(description="'ok', or why not verified or not correctable")
    scale: Annotated[float, rounded(5)] = Field(description="depth scale error s (0.01: 1 % long) [1]")
    bias_m: Annotated[float, rounded(5)] = Field(description="depth bias [m] (positive: depths read long)")
    se: Annotated[tuple[float, float, float, float], rounded_all(6), n_array(4)] = Field(
        description="standard errors of the fit: rotation [deg], translation [m], scale [1], bias [m]")
    noise_factor: Annotated[float, rounded(3)] = Field(description="the measured stereo noise over the noise "
                                                                   "model's [1]")
    rms_m: Annotated[float, rounded(5)] = Field(description="RMS residual of the deck points [m]")
    n_points: int = Field(description="deck points used")
    delta: Matrix4 = Field(description="the depth camera's true pose in its kinematic frame, T_true = T_kin @ "
                                       "delta: 4 x 4 homogeneous, camera frame [m]")

    @computed_field(description="mounting rotation found [deg]", return_type=Annotated[float, rounded(4)])
    @property
    def rotation_deg(self) -> float:
        return float(np.degrees(np.arccos(np.clip((np.trace(self.matrix[:3, :3]) - 1) / 2, -1, 1))))

    @computed_field(description="mounting offset found [m]", return_type=Annotated[float, rounded(5)])
    @property
    def translation_m(self) -> float:
        return float(np.linalg.norm(self.matrix[:3, 3]))

    @property
    def matrix(self) -> np.ndarray:
        """``delta`` as a 4 x 4 array."""
        return np.array(self.delta)

    def describe(self) -> str:
        return (f"mount off by {self.translation_m * 1000:.1f} mm / {self.rotation_deg:.2f} deg, depth scale "
                f"{self.scale * 100:+.2f} %, bias {self.bias_m * 1000:+.1f} mm ({self.n_points} points, "
                f"rms {self.rms_m * 1000:.1f} mm, noise x{self.noise_factor:.1f})")

    def to_dict(self) -> dict:
        """The record as the run log and the API carry it (rounded, the derived fields in)."""
        return self.model_dump()


def camera_check(depth: np.ndarray, k: Intrinsics, t_base_cam: np.ndarray, model: mujoco.MjModel,
                 stride: int = 6, iters: int = 12, x0=None) -> CameraCheck:
    """Fit the depth camera's mounting and depth scale/bias (see the module doc) from one
    depth image ``(H, W)`` [m] taken in the ``camera_check`` pose; ``t_base_cam`` (4 x 4) is
    the camera's kinematic pose in the base frame, ``model`` the robot's MuJoCo model.
    The fit runs on the depth smoothed over 5 x 5 pixels (:func:`smooth_depth`): at 8 times
    the nominal stereo noise the raw depth biased it by ~6 mm / 1.2 % scale; smoothed, it
    stays within 1 mm."""
    t_base_cam = check_finite("t_base_cam", t_base_cam, (4, 4))
    if depth.shape != (k.height, k.width):
        raise InvalidInputError(f"depth must have shape {(k.height, k.width)}, got {depth.shape}")
    ref = reference(model)
    z_raw = depth[::stride, ::stride]
    z_img = smooth_depth(depth)[::stride, ::stride]
    v, u = np.mgrid[0 : k.height : stride, 0 : k.width : stride]
    ok = z_img > 0
    zm = z_img[ok].astype(float)
    z_raw = z_raw[ok].astype(float)
    rays = np.stack([(u[ok] + 0.5 - k.cx) / k.fx, (v[ok] + 0.5 - k.cy) / k.fy, np.ones(ok.sum())], 1)
    sig1 = np.maximum(stereo_sigma_m(zm, k.fx), 1e-3)
    r_k, t_k = t_base_cam[:3, :3], t_base_cam[:3, 3]
    x = np.zeros(8) if x0 is None else np.asarray(x0, float)  # w (3), t (3), s, b
    scale_k, n_in, rms = 1.0, 0, float("inf")
    a = np.eye(8)
    # coarse to fine: correspondences within 4 cm until the fit settles, then within
    # 6 sigma of the measured noise (at least 12 mm); a gate that shrinks before the fit has
    # settled drops the points that would have pulled it out of a wrong valley
    schedule = [MAX_DIST_M] * iters + [None] * iters
    settled = False
    for gate in schedule:
        if gate is None:
            if not settled:
                settled = True
            gate = min(MAX_DIST_M, max(0.012, 6 * scale_k * float(np.median(sig1))))
        elif settled:
            continue
        q = rays * ((zm - x[7]) / (1 + x[6]))[:, None]
        rd = _rot(x[:3])
        xb = (q @ rd.T + x[3:6]) @ r_k.T + t_k
        dist, j = ref.tree.query(xb, distance_upper_bound=gate)
        near = np.isfinite(dist)
        jj = np.where(near, j, 0)
        n = ref.normals[jj]
        d = np.einsum("ij,ij->i", xb - ref.points[jj], n)
        inl = near & (np.abs(d) < gate)
        n_in = int(inl.sum())
        if n_in < MIN_POINTS:
            return _failed("too_few_reference_points", n_in)
        dq, nq, qq, rr = d[inl], n[inl], q[inl], rays[inl]
        # d(x_base)/d(theta): w -> -R_k R_d [q]x, t -> R_k, s -> -R_k R_d q / (1 + s), b -> -R_k R_d r / (1 + s)
        nb = nq @ r_k  # normal in the kinematic camera frame
        nbd = nb @ rd
        jw = -np.einsum("ni,nij->nj", nbd, _skew(qq))
        jt = nb
        js = -(nbd * qq).sum(1) / (1 + x[6])
        jb = -(nbd * rr).sum(1) / (1 + x[6])
        jac = np.column_stack([jw, jt, js, jb])
        u_ = dq / sig1[inl]
        scale_k = max(1.4826 * float(np.median(np.abs(u_))), 0.3)
        # a wide kernel while the fit settles (a narrow one locks onto whichever subset of
        # points agrees with a wrong start), then the measured noise's
        tt = u_ / (TUKEY_C * (scale_k if settled else max(scale_k, 4.0)))
        w = np.where(np.abs(tt) < 1, (1 - tt**2) ** 2, 0.0) / sig1[inl] ** 2
        a = jac.T @ (w[:, None] * jac) + 1e-12 * np.eye(8)
        step = -np.linalg.solve(a, jac.T @ (w * dq))
        x = x + step
        rms = float(np.sqrt(np.sum(w * dq**2) / max(np.sum(w), 1e-12)))
        small = np.max(np.abs(step[:6])) < 1e-6 and np.max(np.abs(step[6:])) < 1e-6
        if small and not settled:
            settled = True
        elif small:
            break
    # the fit ran on the smoothed depth; the sensor's own noise is the raw depth's spread
    # about it on the reference (over the noise model's prediction)
    dz = (z_raw - zm)[inl] / sig1[inl]
    noise = 1.4826 * float(np.median(np.abs(dz - np.median(dz))))
    cov = np.linalg.inv(a) * scale_k**2
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    delta = np.eye(4)
    delta[:3, :3] = _rot(x[:3])
    delta[:3, 3] = x[3:6]
    se_t = (float(np.degrees(np.linalg.norm(se[:3]))), float(np.linalg.norm(se[3:6])), float(se[6]), float(se[7]))
    verified = se_t[0] < 0.05 and se_t[1] < 0.002 and se_t[2] < 0.002 and se_t[3] < 0.002
    chk = CameraCheck(verified=bool(verified), correctable=False, delta=delta, scale=float(x[6]),
                      bias_m=float(x[7]), se=se_t, noise_factor=noise, rms_m=rms, n_points=n_in,
                      reason="ok" if verified else "check_not_conclusive")
    correctable = (verified and chk.translation_m <= MAX_CORRECT_M and chk.rotation_deg <= MAX_CORRECT_DEG
                   and abs(chk.scale) <= MAX_CORRECT_SCALE and abs(chk.bias_m) <= MAX_CORRECT_BIAS_M)
    reason = chk.reason if not verified else ("ok" if correctable else "camera_needs_recalibration")
    return chk.model_copy(update={"correctable": bool(correctable), "reason": reason})


def smooth_depth(depth: np.ndarray, radius_px: int = 2) -> np.ndarray:
    """The mean of the valid depths [m] over a (2 r + 1)^2 window, where at least 60 % of
    the window is valid (else a hole): cuts the stereo noise ~5 times (r = 2) at the cost of
    blurring depth edges over r pixels."""
    from scipy.ndimage import uniform_filter

    valid = (depth > 0).astype(np.float32)
    num = uniform_filter(np.where(depth > 0, depth, 0.0).astype(np.float32), 2 * radius_px + 1)
    den = uniform_filter(valid, 2 * radius_px + 1)
    return np.where((depth > 0) & (den > 0.6), num / np.maximum(den, 1e-6), 0.0).astype(np.float32)


def _failed(reason: str, n: int) -> CameraCheck:
    nan = float("nan")
    return CameraCheck(verified=False, correctable=False, delta=np.eye(4), scale=nan, bias_m=nan, se=(nan,) * 4,
                       noise_factor=nan, rms_m=nan, n_points=n, reason=reason)


@dataclass(frozen=True)
class Calibration:
    """A correction for the frames of one camera: ``delta`` (4 x 4, ``T_true = T_kin @
    delta`` for the depth camera), depth ``scale`` (s) and ``bias_m`` [m] to undo, and the
    ``noise_factor`` the check measured. :data:`IDENTITY` changes nothing."""

    delta: np.ndarray
    scale: float = 0.0
    bias_m: float = 0.0
    noise_factor: float = 1.0

    @classmethod
    def from_check(cls, chk: CameraCheck) -> Calibration:
        if not (chk.verified and chk.correctable):
            raise InvalidInputError(f"no calibration from a camera check that is not usable: {chk.reason}")
        return cls(chk.matrix, chk.scale, chk.bias_m, chk.noise_factor)

    @classmethod
    def from_dict(cls, d: dict) -> Calibration | None:
        """The calibration of a check's :meth:`CameraCheck.to_dict` (None unless it was usable)."""
        if not (d.get("verified") and d.get("correctable")) or d.get("delta") is None:
            return None
        return cls(check_finite("delta", d["delta"], (4, 4)), float(d["scale"]), float(d["bias_m"]),
                   float(d["noise_factor"]))


IDENTITY = Calibration(np.eye(4))


def apply_calibration(frame: RGBDFrame, cal: Calibration) -> RGBDFrame:
    """``frame`` with its depth corrected (``z = (z_measured - b) / (1 + s)``, holes stay 0)
    and both cameras' poses moved to where the check found the camera: the depth camera's by
    ``delta``, the colour camera's with it (the two are one rigid sensor)."""
    if cal is IDENTITY:
        return frame
    depth = frame.depth
    if cal.scale != 0.0 or cal.bias_m != 0.0:
        depth = np.where(depth > 0, (depth - cal.bias_m) / (1.0 + cal.scale), 0.0).astype(np.float32)
    t_d = frame.t_world_depth @ cal.delta
    t_c = t_d @ np.linalg.inv(frame.t_world_depth) @ frame.t_world_color
    return dataclasses.replace(frame, depth=depth, t_world_depth=t_d, t_world_color=t_c)

