"""Check the depth image against what the robot knows: the floor, seen from the camera's
kinematic pose.

The floor is the plane z = 0 of the world; the robot's kinematics say where the depth
camera is above it. A floor pixel with the viewing ray ``r = ((u + 0.5 - cx) / fx,
(v + 0.5 - cy) / fy, 1)`` (camera frame) then has the depth ``z = -h / (n . r)``, with
``n`` the world's up axis in the camera frame and ``h`` the camera's height. A depth image
that is off shows on the floor as

- a *bias* ``b`` [m] (every depth too long or short by the same amount): ``z_m = z + b``;
- a *scale* ``1 + s`` (depths too long by a share, or the camera's height not what the
  kinematics say): ``z_m = (1 + s) z``; the floor alone cannot tell the two causes apart;
- a *tilt*: the camera's roll and pitch relative to the floor not those of the kinematics
  (a mounting error, a bent bracket), which rotates ``n``.

:func:`floor_check` fits ``z_m = -(1 + s) h / (n(w) . r) + b`` (``n`` turned by the small
rotation ``w`` about the camera's axes, its component along ``n`` dropped: 4 unknowns) to
the pixels whose kinematic ray meets the floor within the depth range, by Gauss-Newton
with Tukey weights on residuals in units of the expected stereo noise. The noise itself is
measured too (a robust spread of the residuals over the noise model's prediction): how
noisy this sensor is now, which the estimator's thresholds scale with. The standard errors
of the four unknowns come with the fit, so a discrepancy is judged against what the fit can
resolve.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from manway.twin import constants as c
from manway.twin.camera import Intrinsics, stereo_sigma_m
from manway.twin.errors import InvalidInputError, check_finite
from manway.twin.records import Record, Vector3Of, n_array, rounded, rounded_all

MIN_FLOOR_PIXELS = 1500  # floor pixels (at the fit's stride) for a verdict
TOL_BIAS_M = 0.004  # discrepancies the floor may show on a sound sensor (beside 4 sigma of the fit)
TOL_SCALE = 0.003
TOL_TILT_DEG = 0.15
WINDOW_M = (0.06, 0.05)  # candidate floor pixels: |z_m - z_floor| < 0.06 m + 5 % of z_floor
TUKEY_C = 4.685


class FloorCheck(Record):
    """The depth image against the floor, seen from the camera's kinematic pose: depth
    bias, scale and tilt (one record: the API's and the run log's, :mod:`twin.records`).
    ``consistent``: bias, scale and tilt within :data:`TOL_BIAS_M`, :data:`TOL_SCALE`,
    :data:`TOL_TILT_DEG` (or 4 standard errors, whichever is larger)."""

    verified: bool = Field(description="enough floor was seen to judge")
    consistent: bool = Field(description="the floor is where the robot's kinematics say")
    bias_m: Annotated[float, rounded(5)] = Field(description="depth bias along the view [m]")
    scale: Annotated[float, rounded(5)] = Field(description="depth scale error s [1]")
    tilt_deg: Annotated[float, rounded(4)] = Field(description="tilt of the seen floor against the kinematic one "
                                                                "[deg]")
    tilt_axis_c: Vector3Of = Field(description="the tilt's unit rotation axis, camera frame (zero when unverified)")
    se: Annotated[tuple[float, float, float], rounded_all(5), n_array(3)] = Field(
        description="standard errors: bias [m], scale [1], tilt [deg]")
    noise_factor: Annotated[float, rounded(3)] = Field(description="measured stereo noise over the noise model's [1]")
    n_points: int = Field(description="floor pixels used")
    reason: str = Field(description="'ok', or why not")

    def to_dict(self) -> dict:
        """The record as the run log and the API carry it (rounded)."""
        return self.model_dump()

    def describe(self) -> str:
        return (f"bias {self.bias_m * 1000:+.1f} mm, scale {self.scale * 100:+.2f} %, tilt {self.tilt_deg:.2f} deg "
                f"({self.n_points} floor pixels, noise x{self.noise_factor:.1f})")


def _unverified(reason: str, n: int) -> FloorCheck:
    nan = float("nan")
    return FloorCheck(verified=False, consistent=False, bias_m=nan, scale=nan, tilt_deg=nan, tilt_axis_c=np.zeros(3),
                      se=(nan, nan, nan), noise_factor=nan, n_points=n, reason=reason)


def floor_rays(k: Intrinsics, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel rows/columns sampled every ``stride`` pixels and their rays ``(H', W', 3)``
    (camera frame, unit z)."""
    v, u = np.mgrid[0 : k.height : stride, 0 : k.width : stride]
    rays = np.stack([(u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, np.ones(u.shape)], -1)
    return (v, u), rays


def _box_mean(a: np.ndarray, valid: np.ndarray, r: int) -> np.ndarray:
    """Mean of ``a`` over the valid cells of a (2r + 1)-wide horizontal window."""
    from scipy.ndimage import uniform_filter1d

    num = uniform_filter1d(np.where(valid, a, 0.0), 2 * r + 1, axis=1, mode="nearest")
    den = uniform_filter1d(valid.astype(float), 2 * r + 1, axis=1, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0.3, num / den, np.nan)


def _follows_floor(zm: np.ndarray, zf: np.ndarray, rows: int = 3) -> np.ndarray:
    """Cells (sampled grid) whose measured depth changes down the image as the floor's
    does: the ratio of the measured to the predicted depth difference over +-``rows``
    rows (columns averaged over 5) within [0.5, 2]. A wall's foot, where the depth
    stays almost constant down the image, and objects standing on the floor fail it;
    where the floor's own depth hardly changes the test cannot tell and passes."""
    valid = (zm > 0) & np.isfinite(zf)
    zmb = _box_mean(zm, valid, 2)
    zfb = _box_mean(np.where(np.isfinite(zf), zf, 0.0), valid, 2)
    dm = np.full(zm.shape, np.nan)
    df = np.full(zm.shape, np.nan)
    dm[rows:-rows] = zmb[: -2 * rows] - zmb[2 * rows :]  # up minus down: the floor recedes upwards
    df[rows:-rows] = zfb[: -2 * rows] - zfb[2 * rows :]
    with np.errstate(invalid="ignore", divide="ignore"):
        g = dm / df
    tell = np.abs(df) > 0.05  # a difference the noise cannot fake at the window's size
    ok = np.where(tell, (g > 0.5) & (g < 2.0), True)
    return ok & np.isfinite(np.where(tell, g, 0.0))


def floor_check(depth: np.ndarray, k: Intrinsics, t_world_cam: np.ndarray, stride: int = 4,
                iters: int = 8, exclude_c: tuple[np.ndarray, tuple] | None = None) -> FloorCheck:
    """Fit bias, scale and tilt of ``depth`` ``(H, W)`` [m] (0 = hole) against the floor
    z = 0 seen by a camera with intrinsics ``k`` at the kinematic world pose
    ``t_world_cam`` (4 x 4, OpenCV). ``exclude_c``: ``(T_W_C, (x0, x1, y0, y1))``, a
    rectangle of the floor [m] in the frame C of a compartment pose left out (the wall's
    foot and the stand, where noisy depth of the wall passes for floor). See the module doc."""
    t_world_cam = check_finite("t_world_cam", t_world_cam, (4, 4))
    if depth.shape != (k.height, k.width):
        raise InvalidInputError(f"depth must have shape {(k.height, k.width)}, got {depth.shape}")
    if stride not in (1, 2, 3, 4, 6, 8):
        raise InvalidInputError(f"stride must be one of 1, 2, 3, 4, 6, 8, got {stride}")
    h = float(t_world_cam[2, 3])
    if h <= 0.05:
        return _unverified("camera_below_floor", 0)
    (vv, uu), rays = floor_rays(k, stride)
    n0 = t_world_cam[:3, :3].T @ np.array([0.0, 0.0, 1.0])  # world up in the camera frame
    zm = depth[vv, uu].astype(float)
    nr = rays @ n0
    with np.errstate(divide="ignore"):
        zf = np.where(nr < -1e-3, -h / nr, np.inf)
    cand = (zm > 0) & (zf > c.DEPTH_RANGE_M[0]) & (zf < c.DEPTH_RANGE_M[1])
    cand &= np.abs(zm - zf) < WINDOW_M[0] + WINDOW_M[1] * zf
    cand &= _follows_floor(zm, zf)
    if exclude_c is not None:
        t_wc, (x0, x1, y0, y1) = exclude_c
        hit = t_world_cam[:3, 3] + (rays @ t_world_cam[:3, :3].T) * np.where(np.isfinite(zf), zf, 0.0)[..., None]
        loc = (hit - t_wc[:3, 3]) @ t_wc[:3, :3]
        cand &= ~((loc[..., 0] > x0) & (loc[..., 0] < x1) & (loc[..., 1] > y0) & (loc[..., 1] < y1))
    n = int(cand.sum())
    if n < MIN_FLOOR_PIXELS:
        return _unverified("too_little_floor", n)
    r, z, z0 = rays[cand], zm[cand], zf[cand]
    sig1 = np.maximum(stereo_sigma_m(z0, k.fx), 1e-3)  # the noise model's sigma (x1), >= 1 mm
    # unknowns x = (w1, w2, s, b): n = n0 + w1 e1 + w2 e2 (e1, e2 span the plane normal to n0)
    e1 = np.cross(n0, [1.0, 0.0, 0.0] if abs(n0[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n0, e1)
    x = np.zeros(4)
    scale_k = 1.0
    w = np.ones(len(z))
    for _ in range(iters):
        nn = n0 + x[0] * e1 + x[1] * e2
        nn /= np.linalg.norm(nn)
        nr_ = r @ nn
        zp = -(1 + x[2]) * h / nr_ + x[3]
        res = z - zp
        # Jacobian of zp: d/dw_i of -(1+s) h / (n.r) = (1+s) h (e_i . r) / (n.r)^2
        jac = np.stack([(1 + x[2]) * h * (r @ e1) / nr_**2, (1 + x[2]) * h * (r @ e2) / nr_**2,
                        -h / nr_, np.ones(len(z))], 1)
        u = res / sig1
        scale_k = max(1.4826 * float(np.median(np.abs(u - np.median(u)))), 0.3)
        t = u / (TUKEY_C * scale_k)
        w = np.where(np.abs(t) < 1, (1 - t**2) ** 2, 0.0) / sig1**2
        a = jac.T @ (w[:, None] * jac) + 1e-12 * np.eye(4)
        step = np.linalg.solve(a, jac.T @ (w * res))
        x = x + step
        if np.all(np.abs(step) < [1e-6, 1e-6, 1e-6, 1e-5]):
            break
    used = int(np.count_nonzero(w))
    # standard errors: the weighted normal equations, residual variance (scale_k sigma)^2
    cov = np.linalg.inv(a) * scale_k**2
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    tilt = float(np.degrees(np.hypot(x[0], x[1])))
    se_tilt = float(np.degrees(np.hypot(se[0], se[1])))
    axis = x[0] * e1 + x[1] * e2
    axis = np.cross(n0, axis)  # n turned towards axis_w by a rotation about n0 x axis_w
    nrm = np.linalg.norm(axis)
    axis = axis / nrm if nrm > 0 else np.zeros(3)
    bias, scale = float(x[3]), float(x[2])
    ok = (abs(bias) <= max(TOL_BIAS_M, 4 * se[3]) and abs(scale) <= max(TOL_SCALE, 4 * se[2])
          and tilt <= max(TOL_TILT_DEG, 4 * se_tilt))
    return FloorCheck(verified=True, consistent=bool(ok), bias_m=bias, scale=scale, tilt_deg=tilt, tilt_axis_c=axis,
                      se=(float(se[3]), float(se[2]), se_tilt), noise_factor=float(scale_k), n_points=int(used),
                      reason="ok" if ok else "floor_disagrees")
