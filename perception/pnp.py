"""The compartment's DOPE cuboid, camera projection and PnP (6D, and planar with the floor prior).

Pixel coordinates are OpenCV's, continuous: pixel ``(u, v)`` covers ``[u, u+1) x [v, v+1)``
(the convention of :func:`twin.camera.backproject`, which samples pixel centres at +0.5).
A keypoint set is ``(9, 2)``: the 8 cuboid corners in :data:`CORNER_SIGNS` order, then the
centroid.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from manway.twin import constants as c
from manway.twin.camera import Intrinsics
from manway.twin.errors import InvalidInputError, check_finite
from manway.twin.transforms import planar

# corner k = min + (max - min) * bit pattern: x is the slowest, z the fastest bit
CORNER_SIGNS = np.array([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], float)
N_KEYPOINTS = 9
CENTROID = 8


def cuboid_keypoints_c() -> np.ndarray:
    """The 8 corners and the centroid of the compartment's cuboid in frame C, ``(9, 3)`` [m]."""
    lo, hi = c.CUBOID_MIN_C, c.CUBOID_MAX_C
    corners = lo + (hi - lo) * CORNER_SIGNS
    return np.vstack([corners, (lo + hi) / 2])


def project_points(k: Intrinsics, t_world_cam: np.ndarray, pts_world: np.ndarray):
    """Project world points ``(N, 3)`` [m] with a camera at world pose ``t_world_cam`` (4 x 4,
    OpenCV convention). Returns pixels ``(N, 2)`` (continuous, see the module doc) and the
    depths ``(N,)`` [m] along the optical axis (<= 0: behind the camera)."""
    pts_world = check_finite("pts_world", pts_world)
    if pts_world.ndim != 2 or pts_world.shape[1] != 3:
        raise InvalidInputError(f"pts_world must be (N, 3), got {pts_world.shape}")
    t_cam_world = np.linalg.inv(check_finite("t_world_cam", t_world_cam, (4, 4)))
    p = pts_world @ t_cam_world[:3, :3].T + t_cam_world[:3, 3]
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([k.fx * p[:, 0] / z + k.cx, k.fy * p[:, 1] / z + k.cy], axis=1)
    return uv, z


def compartment_keypoints_px(k: Intrinsics, t_world_cam: np.ndarray, t_world_c: np.ndarray):
    """Pixels ``(9, 2)`` and depths ``(9,)`` [m] of the cuboid keypoints of a compartment at
    world pose ``t_world_c``."""
    kp = cuboid_keypoints_c()
    pw = kp @ t_world_c[:3, :3].T + t_world_c[:3, 3]
    return project_points(k, t_world_cam, pw)


def _rodrigues(r: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(r))
    if th < 1e-12:
        return np.eye(3)
    a = r / th
    kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def _log_rot(r: np.ndarray) -> np.ndarray:
    cos = np.clip((np.trace(r) - 1) / 2, -1, 1)
    th = np.arccos(cos)
    if th < 1e-9:
        return np.zeros(3)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = np.sin(th)
    if s < 1e-6:  # near pi: take the axis from the symmetric part
        w, vecs = np.linalg.eigh((r + r.T) / 2)
        return vecs[:, np.argmax(w)] * th
    return v / (2 * s) * th


def _dlt(obj: np.ndarray, uv: np.ndarray, kmat: np.ndarray) -> np.ndarray:
    """Camera-from-object pose (4 x 4) by the direct linear transform (>= 6 points)."""
    xn = np.linalg.solve(kmat, np.hstack([uv, np.ones((len(uv), 1))]).T).T[:, :2]
    mu, sc = obj.mean(0), np.sqrt(2) / np.mean(np.linalg.norm(obj - obj.mean(0), axis=1))
    on = (obj - mu) * sc
    rows = []
    for (x, y, z), (u, v) in zip(on, xn, strict=True):
        rows.append([x, y, z, 1, 0, 0, 0, 0, -u * x, -u * y, -u * z, -u])
        rows.append([0, 0, 0, 0, x, y, z, 1, -v * x, -v * y, -v * z, -v])
    p = np.linalg.svd(np.array(rows))[2][-1].reshape(3, 4)
    if np.mean(np.hstack([on, np.ones((len(on), 1))]) @ p[2]) < 0:  # points in front
        p = -p
    uu, s, vt = np.linalg.svd(p[:, :3])
    r = uu @ np.diag([1.0, 1.0, np.sign(np.linalg.det(uu @ vt))]) @ vt
    t = p[:, 3] / s.mean()
    # undo the normalisation: X_n = sc (X - mu)  =>  R X_n + t = sc (R X + (t / sc - R mu))
    t_full = np.eye(4)
    t_full[:3, :3] = r
    t_full[:3, 3] = t / sc - r @ mu
    return t_full


def solve_pnp(obj_pts: np.ndarray, uv: np.ndarray, k: Intrinsics,
              init: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """General 6D PnP: the camera-from-object pose (4 x 4) that maps object points
    ``(N, 3)`` [m] onto pixels ``(N, 2)``; DLT (N >= 6) or ``init`` (4 x 4, camera from
    object) then Levenberg-Marquardt on the reprojection error. Returns the pose and the RMS
    reprojection error [px]."""
    obj_pts, uv = check_finite("obj_pts", obj_pts), check_finite("uv", uv)
    if obj_pts.ndim != 2 or obj_pts.shape[1] != 3 or uv.shape != (len(obj_pts), 2):
        raise InvalidInputError(f"obj_pts must be (N, 3) and uv (N, 2), got {obj_pts.shape}, {uv.shape}")
    if init is None:
        if len(obj_pts) < 6:
            raise InvalidInputError(f"6D PnP without an initial pose needs >= 6 points, got {len(obj_pts)}")
        init = _dlt(obj_pts, uv, k.matrix)
    x0 = np.concatenate([_log_rot(init[:3, :3]), init[:3, 3]])

    def resid(x):
        p = obj_pts @ _rodrigues(x[:3]).T + x[3:]
        return np.concatenate([k.fx * p[:, 0] / p[:, 2] + k.cx - uv[:, 0],
                               k.fy * p[:, 1] / p[:, 2] + k.cy - uv[:, 1]])

    sol = least_squares(resid, x0, method="lm" if len(obj_pts) >= 3 else "trf")
    t = np.eye(4)
    t[:3, :3] = _rodrigues(sol.x[:3])
    t[:3, 3] = sol.x[3:]
    return t, float(np.sqrt(np.mean(sol.fun**2)))


def solve_pnp_planar(keypoints_c: np.ndarray, uv: np.ndarray, k: Intrinsics,
                     t_world_cam: np.ndarray, n_yaw_starts: int = 6) -> tuple[np.ndarray, float]:
    """PnP with the floor prior: the compartment stands on the floor (z = 0, upright), so its
    world pose has 3 unknowns (x [m], y [m], yaw [rad]); the camera's world pose comes from
    the robot's own kinematics. ``keypoints_c`` ``(N, 3)`` in C, ``uv`` ``(N, 2)`` [px], N >= 2.
    Solved by Levenberg-Marquardt from ``n_yaw_starts`` yaw guesses (position guessed from
    the rays' intersection with the keypoints' heights), the best refined with a soft-L1
    loss; returns the world pose ``T_W_C`` (4 x 4) and
    the RMS reprojection error [px]."""
    keypoints_c, uv = check_finite("keypoints_c", keypoints_c), check_finite("uv", uv)
    if keypoints_c.ndim != 2 or keypoints_c.shape[1] != 3 or uv.shape != (len(keypoints_c), 2):
        raise InvalidInputError(f"keypoints_c must be (N, 3) and uv (N, 2), got "
                                f"{keypoints_c.shape}, {uv.shape}")
    if len(keypoints_c) < 2:
        raise InvalidInputError(f"planar PnP needs >= 2 keypoints, got {len(keypoints_c)}")
    t_cw = np.linalg.inv(t_world_cam)
    r_cw, p_cw = t_cw[:3, :3], t_cw[:3, 3]

    def resid(x):
        tw = planar(*x)
        pw = keypoints_c @ tw[:3, :3].T + tw[:3, 3]
        p = pw @ r_cw.T + p_cw
        z = np.maximum(p[:, 2], 1e-3)
        return np.concatenate([k.fx * p[:, 0] / z + k.cx - uv[:, 0], k.fy * p[:, 1] / z + k.cy - uv[:, 1]])

    # initial position: mean of the keypoint rays cut at their own heights, minus the offset
    rays = np.stack([(uv[:, 0] - k.cx) / k.fx, (uv[:, 1] - k.cy) / k.fy, np.ones(len(uv))], 1)
    rays_w = rays @ t_world_cam[:3, :3].T
    cam = t_world_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (keypoints_c[:, 2] - cam[2]) / rays_w[:, 2]
    ok = np.isfinite(s) & (s > 0) & (s < 20)
    if ok.any():
        hits = cam + s[ok, None] * rays_w[ok]
        guess_xy, off_xy = hits[:, :2].mean(0), keypoints_c[ok, :2].mean(0)
    else:  # every ray is level or points away: start 2 m in front of the camera
        fwd = t_world_cam[:3, 2]
        guess_xy, off_xy = cam[:2] + 2.0 * fwd[:2] / max(np.linalg.norm(fwd[:2]), 1e-6), np.zeros(2)
    best = None
    for yaw in np.linspace(-np.pi, np.pi, n_yaw_starts, endpoint=False):
        cs, sn = np.cos(yaw), np.sin(yaw)
        xy = guess_xy - np.array([[cs, -sn], [sn, cs]]) @ off_xy
        x0 = np.array([xy[0], xy[1], yaw])
        sol = least_squares(resid, x0, method="lm") if len(uv) >= 2 else None
        cost = float(np.sqrt(np.mean(resid(sol.x) ** 2)))
        if best is None or cost < best[1]:
            best = (sol.x, cost)
    # the best start, refined once more with a robust loss (a keypoint can be off)
    sol = least_squares(resid, best[0], method="trf", loss="soft_l1", f_scale=10.0)
    x = sol.x
    cost = float(np.sqrt(np.mean(resid(x) ** 2)))
    return planar(x[0], x[1], float(np.arctan2(np.sin(x[2]), np.cos(x[2])))), cost
