"""ICP refinement of the compartment pose against the twin's own geometry (Open3D).

The model cloud is sampled from the compartment body's box geoms in the MuJoCo model
(never from a file): every face of every box, on a regular grid, with its outward normal;
samples on faces covered by another box of the compartment (overlaps, boxes that touch)
are dropped. Registration is point-to-plane, coarse to fine, with a Tukey robust kernel: the
scene cloud (world frame, cropped) is the source, the model (frame C) the target, so the
fitness is the fraction of scene points that the model explains.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

# isort: off
from manway.perception import _libusb  # noqa: F401  (libusb-1.0 before open3d)
import open3d as o3d
# isort: on

from manway.twin import constants as c
from manway.twin.assets_gen import SEGMENT_SLOT_PREFIX
from manway.twin.errors import InvalidInputError, check_finite
from manway.twin.model import lookup
from manway.twin.transforms import planar

reg = o3d.pipelines.registration

# (voxel [m], max correspondence distance [m], Tukey k [m], iterations, kind) from coarse to
# fine. "plane": scene to model, Open3D's registration_icp point-to-plane with a Tukey
# kernel in 6D; "plane-normal": the same point-to-plane fit with Open3D's Tukey weights,
# solved only for the offset along C's x (the front wall's normal) and the yaw (when the
# view holds little more than the wall, the other directions are unconstrained and 6D
# steps run off along them: on 8 test scenes one 6D run ended 1.26 m off). A point-cloud fit leaves the
# position along the wall loose (scene points past the model's edge just drop out as
# outliers), so that is fixed afterwards by :func:`align_along_wall` against the depth
# image. "point" (point-to-point) and "reverse" (visible model points to the scene,
# point-to-point) are available for experiments; they held the wall less well.
# Tukey's k sits above each level's correspondence distance: its weight is 0 beyond k, so
# a k below the initial error would leave no weighted residual at all
LEVELS = ((0.06, 0.30, 0.36, 12, "plane-normal"), (0.035, 0.10, 0.12, 10, "plane-normal"),
          (0.025, 0.04, 0.05, 8, "plane-normal"))
# the same in full 6D, for the uninformed "ICP alone" baseline (no floor prior)
LEVELS_6D = tuple((v, d, k, i, "plane") for v, d, k, i, _ in LEVELS)
MAX_LEVEL_STEP_M = 1.0  # a level that moves the pose further has diverged (a degenerate fit)
# Where the dam segment lies on its stand (C frame, grown by 0.12 m for the error of the
# initial estimate): the dam is a movable part, not the compartment's structure and not in
# the model; its points pulled the fit ~2 cm sideways. The zone is cut from the scene once,
# from the initial estimate (a zone that followed the estimate would itself bias it).
_SX, _SY = c.STAND_CENTER_C
DAM_ZONE_MIN_C = np.array([_SX - c.STAND_SIZE_M[0] / 2 - 0.12, _SY - c.STAND_SIZE_M[1] / 2 - 0.12,
                           c.STAND_SIZE_M[2] - 0.03])
DAM_ZONE_MAX_C = np.array([_SX + c.STAND_SIZE_M[0] / 2 + 0.12, _SY + c.STAND_SIZE_M[1] / 2 + 0.12,
                           c.STAND_SIZE_M[2] + 0.25])
MODEL_EXCLUDE_GEOMS: tuple[str, ...] = ()


def dam_zone_c(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` (3,) in C: :data:`DAM_ZONE_MIN_C` / :data:`DAM_ZONE_MAX_C` about the stand
    the dam lies on in ``model`` (its ``dam_stand`` geom: a site's job's stand,
    :func:`twin.assets_gen.job_stands_c`, is not always where the testbed has it); the
    testbed's zone where the model has no such geom."""
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "dam_stand")
    if gid < 0:
        return DAM_ZONE_MIN_C, DAM_ZONE_MAX_C
    (sx, sy, sz), (hx, hy, hz) = model.geom_pos[gid], model.geom_size[gid]
    top = sz + hz
    return (np.array([sx - hx - 0.12, sy - hy - 0.12, top - 0.03]),
            np.array([sx + hx + 0.12, sy + hy + 0.12, top + 0.25]))
# scene points below this height are the floor (the depth noise is ~2 cm at 2.5 m, so a
# lower cut leaves a haze of floor points in front of the wall)
FLOOR_CUT_M = 0.08
MODEL_SPACING_MIN_M = 0.02  # the model is sampled at half each level's voxel, not finer
# the crop around the estimate, in C [m]: the cuboid grown by a margin, reaching out to the
# dam stand in front of the wall (its faces fix the pose along the wall)
CROP_MIN_C = np.array([-0.75, -1.10, -0.20])
CROP_MAX_C = np.array([1.40, 1.10, 2.10])


@dataclass(frozen=True)
class ModelCloud:
    """Points ``(N, 3)`` [m] and unit normals ``(N, 3)`` of the compartment in frame C."""

    points: np.ndarray
    normals: np.ndarray

    def pcd(self) -> o3d.geometry.PointCloud:
        p = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        p.normals = o3d.utility.Vector3dVector(self.normals)
        return p


def _compartment_boxes(model: mujoco.MjModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """(T_C_geom 4 x 4, half sizes (3,)) of the compartment's box geoms."""
    comp = lookup(model, mujoco.mjtObj.mjOBJ_BODY, c.BODY_COMPARTMENT)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    t_wc = np.eye(4)
    t_wc[:3, :3] = data.xmat[comp].reshape(3, 3)
    t_wc[:3, 3] = data.xpos[comp]
    t_cw = np.linalg.inv(t_wc)
    out = []
    for g in range(model.ngeom):
        if model.body_rootid[model.geom_bodyid[g]] != comp or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        if model.geom(g).name in MODEL_EXCLUDE_GEOMS or model.geom(g).name.startswith(SEGMENT_SLOT_PREFIX):
            continue  # a segment slot: parked under the floor, or a segment in place (not the compartment)
        t = np.eye(4)
        t[:3, :3] = data.geom_xmat[g].reshape(3, 3)
        t[:3, 3] = data.geom_xpos[g]
        out.append((t_cw @ t, model.geom_size[g].copy()))
    if not out:
        raise InvalidInputError("the model has no box geoms in the compartment body")
    return out


def sample_compartment_model(model: mujoco.MjModel, spacing_m: float = 0.01) -> ModelCloud:
    """Sample the compartment's box surfaces every ``spacing_m`` [m] (frame C)."""
    if not (0.002 <= spacing_m <= 0.2):
        raise InvalidInputError(f"spacing_m must be in [0.002, 0.2] m, got {spacing_m}")
    boxes = _compartment_boxes(model)
    pts, nrm = [], []
    for t, h in boxes:
        for axis in range(3):
            a, b = [i for i in range(3) if i != axis]
            na, nb = max(int(np.ceil(2 * h[a] / spacing_m)), 1), max(int(np.ceil(2 * h[b] / spacing_m)), 1)
            ua = (np.arange(na) + 0.5) / na * 2 * h[a] - h[a]
            ub = (np.arange(nb) + 0.5) / nb * 2 * h[b] - h[b]
            ga, gb = np.meshgrid(ua, ub, indexing="ij")
            for sign in (-1.0, 1.0):
                local = np.zeros((ga.size, 3))
                local[:, a], local[:, b], local[:, axis] = ga.ravel(), gb.ravel(), sign * h[axis]
                n = np.zeros(3)
                n[axis] = sign
                pts.append(local @ t[:3, :3].T + t[:3, 3])
                nrm.append(np.broadcast_to(t[:3, :3] @ n, local.shape))
    p, n = np.vstack(pts), np.vstack(nrm)
    # drop samples whose face is covered: 2 mm outside the face along its normal is still
    # inside a box (buried faces, faces where two boxes touch); coplanar outer faces stay
    probe = p + 0.002 * n
    inside = np.zeros(len(p), bool)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    for t, h in boxes:
        cw = (corners * h) @ t[:3, :3].T + t[:3, 3]  # the box's corners: its world bounding box
        near = np.flatnonzero(np.all((probe > cw.min(0) - 1e-9) & (probe < cw.max(0) + 1e-9), axis=1))
        local = (probe[near] - t[:3, 3]) @ t[:3, :3]  # only the probes in that box tested
        inside[near[np.all(np.abs(local) < h, axis=1)]] = True
    return ModelCloud(p[~inside], np.ascontiguousarray(n[~inside]))


_LEVEL_CACHE: dict[tuple[int, tuple[float, ...]], tuple[mujoco.MjModel, tuple[ModelCloud, ...]]] = {}


def model_levels(model: mujoco.MjModel, levels=LEVELS) -> tuple[ModelCloud, ...]:
    """The model cloud at each ICP level's resolution (half its voxel, at least MODEL_SPACING_MIN_M),
    cached per model object."""
    key = (id(model), tuple(lv[0] for lv in levels))
    hit = _LEVEL_CACHE.get(key)
    if hit is None or hit[0] is not model:
        spacing = [max(lv[0] / 2, MODEL_SPACING_MIN_M) for lv in levels]
        by_spacing = {sp: sample_compartment_model(model, sp) for sp in dict.fromkeys(spacing)}  # each once
        clouds = tuple(by_spacing[sp] for sp in spacing)
        hit = _LEVEL_CACHE[key] = (model, clouds)
    return hit[1]


def visible_model_points(cloud: ModelCloud, t_w_c: np.ndarray, k, t_world_cam: np.ndarray,
                         cell_px: int = 8, z_tol_m: float = 0.04) -> np.ndarray:
    """The model points (world, ``(M, 3)``) that a camera with intrinsics ``k`` at
    ``t_world_cam`` would see for the pose ``t_w_c``: facing it, inside the image and the
    depth range, and not hidden behind nearer model surfaces (a z-buffer on ``cell_px``
    pixel cells)."""
    pw = cloud.points @ t_w_c[:3, :3].T + t_w_c[:3, 3]
    nw = cloud.normals @ t_w_c[:3, :3].T
    cam = t_world_cam[:3, 3]
    facing = np.einsum("ij,ij->i", cam - pw, nw) > 0
    pc = (pw - cam) @ t_world_cam[:3, :3]
    z = pc[:, 2]
    ok = facing & (z > c.DEPTH_RANGE_M[0]) & (z < c.DEPTH_RANGE_M[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * pc[:, 0] / z + k.cx
        v = k.fy * pc[:, 1] / z + k.cy
    ok &= (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return np.zeros((0, 3))
    cw = int(np.ceil(k.width / cell_px))
    cell = (v[idx] // cell_px).astype(int) * cw + (u[idx] // cell_px).astype(int)
    zmin = np.full(cw * int(np.ceil(k.height / cell_px)), np.inf)
    np.minimum.at(zmin, cell, z[idx])
    keep = z[idx] <= zmin[cell] + z_tol_m
    return pw[idx[keep]]


def _facing(cloud: ModelCloud, t_w_c: np.ndarray, cam_w: np.ndarray | None) -> o3d.geometry.PointCloud:
    """The model points whose faces turn towards the camera at ``cam_w`` (world) for the
    pose ``t_w_c`` (back faces can never be seen: without this culling the front wall's
    inner face, 0.10 m behind its outer face, is a perfect false match)."""
    if cam_w is None:
        return cloud.pcd()
    cam_c = np.linalg.inv(t_w_c)[:3, :3] @ cam_w + np.linalg.inv(t_w_c)[:3, 3]
    keep = np.einsum("ij,ij->i", cam_c - cloud.points, cloud.normals) > 0
    return ModelCloud(cloud.points[keep], cloud.normals[keep]).pcd()


@dataclass(frozen=True)
class IcpResult:
    """World pose ``T_W_C`` (4 x 4) found by ICP, with its confidence: fitness (fraction of
    scene points within the final correspondence distance of the model) and the inlier
    RMSE [m]; ``n_points`` scene points took part."""

    t_world_c: np.ndarray
    fitness: float
    rmse_m: float
    n_points: int
    along_wall_score: float = float("nan")  # align_along_wall's agreement, when it ran


def project_planar(t: np.ndarray) -> np.ndarray:
    """The nearest pose that stands upright on the floor: z = 0, yaw kept, roll = pitch = 0."""
    yaw = float(np.arctan2(t[1, 0], t[0, 0]))
    return planar(t[0, 3], t[1, 3], yaw)


def crop_scene(points_w: np.ndarray, t_world_c: np.ndarray, floor_z_m: float | None = 0.02,
               lo_c: np.ndarray = CROP_MIN_C, hi_c: np.ndarray = CROP_MAX_C) -> np.ndarray:
    """Scene points ``(N, 3)`` (world) inside the box ``[lo_c, hi_c]`` of the frame C at
    ``t_world_c``; points below ``floor_z_m`` (the floor) are dropped unless it is None."""
    keep = in_box(points_w, t_world_c, lo_c, hi_c)
    if floor_z_m is not None:
        keep &= points_w[:, 2] > floor_z_m
    return points_w[keep]


def in_box(points_w: np.ndarray, t_world_c: np.ndarray, lo_c: np.ndarray, hi_c: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the points ``(N, 3)`` (world) inside the box ``[lo_c, hi_c]`` [m] of the
    frame C at ``t_world_c``; one axis of C at a time (a third of the time of the (N, 3)
    comparison and its reduction, on the 230,000 points of a frame)."""
    d = points_w - t_world_c[:3, 3]
    keep = np.ones(len(points_w), bool)
    for i in range(3):
        li = d @ t_world_c[:3, i]
        keep &= (li >= lo_c[i]) & (li <= hi_c[i])
    return keep


def _plane_normal_steps(src: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud,
                        t_w_c: np.ndarray, dist: float, kernel, iters: int) -> np.ndarray:
    """Point-to-plane Gauss-Newton in the two directions a wall's plane determines: the
    offset along C's x (the front wall's normal) and the yaw about C's z; the other
    directions, which a view of little more than the wall leaves unconstrained (a 6D solve
    runs off along them), stay. Open3D's estimators solve in 6D only, so the 2 x 2 normal
    equations are solved here; correspondences (nearest model point within ``dist``) come
    from a k-d tree built once per level, weights from Open3D's robust ``kernel`` (Tukey).
    Open3D's 6D point-to-plane step projected onto these two directions was tried and
    dropped: its system is singular on wall-only views (a 2e11 m step on bench scene 0) and,
    from DOPE's 0.31 m / 7.9 deg start on bench scene 1073, it ran to 0.34 m / 15.5 deg
    where this solve reaches 1.1 mm. Returns the new ``T_W_C``."""
    from scipy.spatial import cKDTree

    tn = np.asarray(target.points)
    nn = np.asarray(target.normals)
    sp = np.asarray(src.points)
    tree = cKDTree(tn)  # built once per level (Open3D's evaluation rebuilds it every call)
    for _ in range(iters):
        s_all = (sp - t_w_c[:3, 3]) @ t_w_c[:3, :3]
        d, j = tree.query(s_all, distance_upper_bound=dist)
        ok = np.isfinite(d)
        if ok.sum() < 10:
            break
        s_c, q, n = s_all[ok], tn[j[ok]], nn[j[ok]]
        r0 = np.einsum("ij,ij->i", s_c - q, n)
        # the model moves by planar(dx, 0, yaw) in C: s' = s - dx e_x - yaw e_z x s
        jac = np.stack([n[:, 0], n[:, 1] * s_c[:, 0] - n[:, 0] * s_c[:, 1]], 1)
        w = np.clip(1 - (r0 / kernel.k) ** 2, 0, None) ** 2  # Open3D's TukeyLoss.weight, vectorised
        a = jac.T @ (w[:, None] * jac) + 1e-9 * np.eye(2)
        dx, yaw = np.linalg.solve(a, jac.T @ (w * r0))
        if not np.isfinite(dx + yaw):
            break
        t_w_c = t_w_c @ planar(float(dx), 0.0, float(yaw))
        if abs(dx) < 1e-4 and abs(yaw) < 2e-4:
            break
    return t_w_c


def register(points_w: np.ndarray, t_init_world_c: np.ndarray, model: mujoco.MjModel,
             camera=None, floor_prior: bool = True, crop: bool = True,
             levels=LEVELS, depth: np.ndarray | None = None, evaluate: bool = True) -> IcpResult:
    """Refine ``t_init_world_c`` (4 x 4) by registering the scene points ``(N, 3)`` (world
    frame) to the compartment model, coarse to fine, point-to-plane with a Tukey kernel
    then point-to-point. With ``crop`` the scene is cropped around the current estimate
    before every level (:func:`crop_scene`, grown by the level's correspondence distance, so
    that the crop's own border never acts as an edge of the object). With ``floor_prior``
    the floor points are dropped and the pose is projected after every level onto the
    upright poses standing on the floor (:func:`project_planar`). ``camera``, the depth
    camera's ``(Intrinsics, T_world_cam)``, culls the model's back faces at every level
    and is needed by the ``"reverse"`` levels: point-to-point from the model points the
    camera would see to the scene, which is what holds the pose along the walls (a
    scene-to-model fit lets a wall slide along its plane at almost no cost: the scene points
    past the model's edge just drop out as outliers). With the floor prior, the depth
    image ``depth`` and ``camera`` given, the pose is then slid along the wall by
    :func:`align_along_wall`. ``evaluate=False`` skips the closing fitness and RMSE (NaN)
    for a caller that judges the pose itself."""
    points_w = check_finite("points_w", points_w)
    if points_w.ndim != 2 or points_w.shape[1] != 3:
        raise InvalidInputError(f"points_w must be (N, 3), got {points_w.shape}")
    t_init_world_c = check_finite("t_init_world_c", t_init_world_c, (4, 4))
    if len(points_w) < 50:
        return IcpResult(t_init_world_c, 0.0, float("inf"), len(points_w))
    clouds = model_levels(model, levels)
    t_w_c = t_init_world_c
    if crop:
        points_w = points_w[~in_box(points_w, t_w_c, *dam_zone_c(model))]
        # one loose crop first (the levels' crops below are inside it while the pose moves
        # less than a metre per level, see MAX_LEVEL_STEP_M), so they scan fewer points
        g = max(lv[1] for lv in levels) + 0.05 + MAX_LEVEL_STEP_M
        points_w = crop_scene(points_w, t_w_c, FLOOR_CUT_M if floor_prior else None,
                              CROP_MIN_C - g, CROP_MAX_C + g)
    src, n_src = None, 0
    floor = FLOOR_CUT_M if floor_prior else None
    cam_world = None if camera is None else camera[1][:3, 3]
    target = None
    for (voxel, dist, kernel, iters, kind), cloud in zip(levels, clouds, strict=True):
        target = _facing(cloud, t_w_c, cam_world)
        pts = points_w
        if crop:
            g = dist + 0.05
            pts = crop_scene(points_w, t_w_c, floor, CROP_MIN_C - g, CROP_MAX_C + g)
        elif floor is not None:
            pts = points_w[points_w[:, 2] > floor]
        if len(pts) < 50:
            return IcpResult(t_w_c, 0.0, float("inf"), len(pts))
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(voxel)
        n_src = len(src.points)
        if kind == "reverse":
            if camera is None:
                raise InvalidInputError("a 'reverse' ICP level needs camera=(Intrinsics, T_world_cam)")
            vis = visible_model_points(cloud, t_w_c, camera[0], camera[1])
            if len(vis) < 50:
                return IcpResult(t_w_c, 0.0, float("inf"), len(vis))
            mod = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vis))
            res = reg.registration_icp(mod, src, dist, np.eye(4), reg.TransformationEstimationPointToPoint(),
                                       reg.ICPConvergenceCriteria(1e-9, 1e-9, iters))
            t_new = res.transformation @ t_w_c
        elif kind == "plane-normal":
            t_new = _plane_normal_steps(src, target, t_w_c, dist, reg.TukeyLoss(k=kernel), iters)
        else:
            if kind == "plane":
                est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=kernel))
            else:
                est = reg.TransformationEstimationPointToPoint()
            res = reg.registration_icp(src, target, dist, np.linalg.inv(t_w_c), est,
                                       reg.ICPConvergenceCriteria(1e-9, 1e-9, iters))
            t_new = np.linalg.inv(res.transformation)
        if not np.all(np.isfinite(t_new)) or np.linalg.norm(t_new[:3, 3] - t_w_c[:3, 3]) > MAX_LEVEL_STEP_M:
            return IcpResult(t_w_c, 0.0, float("inf"), n_src)  # diverged: no confidence
        t_w_c = t_new
        if floor_prior:
            t_w_c = project_planar(t_w_c)
    along = float("nan")
    if depth is not None and camera is not None and floor_prior:
        t_w_c, along = align_along_wall(depth, camera[0], camera[1], t_w_c, model)
    if not evaluate:  # the caller judges the pose itself (the hybrid's gate)
        return IcpResult(t_w_c, float("nan"), float("nan"), n_src, along)
    # the confidence of the pose actually returned
    ev = reg.evaluate_registration(src, target, levels[-1][1], np.linalg.inv(t_w_c))
    return IcpResult(t_w_c, float(ev.fitness),
                     float(ev.inlier_rmse) if ev.fitness > 0 else float("inf"), n_src, along)


def confidence(points_w: np.ndarray, t_w_c: np.ndarray, model: mujoco.MjModel, camera=None,
               max_dist_m: float = 0.04, voxel_m: float = 0.025) -> tuple[float, float]:
    """Fitness and inlier RMSE [m] of the pose ``t_w_c`` against the scene points (world),
    cropped around it as :func:`register` does at its finest level (floor and the dam's
    place cut, ``voxel_m`` voxels), correspondences within ``max_dist_m`` [m] of the model's
    faces turned to the camera (``camera``: the depth camera's ``(Intrinsics, T_world_cam)``)."""
    pts = points_w[~in_box(points_w, t_w_c, *dam_zone_c(model))]
    g = max_dist_m + 0.05
    pts = crop_scene(pts, t_w_c, FLOOR_CUT_M, CROP_MIN_C - g, CROP_MAX_C + g)
    if len(pts) < 50:
        return 0.0, float("inf")
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(voxel_m)
    cloud = model_levels(model)[-1]
    target = _facing(cloud, t_w_c, None if camera is None else camera[1][:3, 3])
    ev = reg.evaluate_registration(src, target, max_dist_m, np.linalg.inv(t_w_c))
    return float(ev.fitness), float(ev.inlier_rmse) if ev.fitness > 0 else float("inf")


def align_along_wall(depth: np.ndarray, k, t_world_cam: np.ndarray, t_w_c: np.ndarray,
                     model: mujoco.MjModel, span_m: float = 0.25) -> tuple[np.ndarray, float]:
    """Slide the pose along the front wall (C's y axis) to where the model, seen by the depth
    camera, best agrees with the depth image: the share of the visible model points whose
    pixel holds a depth within 3 sigma of theirs (sigma: the stereo noise at that depth,
    at least 1 cm). A model that overhangs the wall's edges or covers the man-way hole
    loses points, so this is what fixes the position along the wall, which a point-cloud
    fit leaves loose. 1-D search, 1 cm steps over +-``span_m`` then 1 mm steps; the plateau's
    centre is taken. Returns the pose and the agreement share [0, 1]."""
    from manway.twin.camera import stereo_sigma_m

    cloud = model_levels(model)[-1]
    vis_w = visible_model_points(cloud, t_w_c, k, t_world_cam)
    if len(vis_w) < 50:
        return t_w_c, 0.0
    p_all = (vis_w - t_w_c[:3, 3]) @ t_w_c[:3, :3]
    p_coarse = p_all[:: max(len(p_all) // 3000, 1)]  # the coarse search needs fewer points
    t_cw = np.linalg.inv(t_world_cam)
    h, w = depth.shape
    p_c = p_coarse

    def score(dy: float) -> float:
        t = t_w_c @ planar(0.0, dy, 0.0)
        pc = (p_c @ t[:3, :3].T + t[:3, 3]) @ t_cw[:3, :3].T + t_cw[:3, 3]
        z = pc[:, 2]
        u = (k.fx * pc[:, 0] / z + k.cx).astype(int)
        v = (k.fy * pc[:, 1] / z + k.cy).astype(int)
        ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        zo = np.zeros_like(z)
        zo[ok] = depth[v[ok], u[ok]]
        tol = np.maximum(3 * stereo_sigma_m(z, k.fx), 0.01)
        return float(np.mean(ok & (np.abs(zo - z) < tol)))

    def best(grid):
        sc = np.array([score(d) for d in grid])
        top = grid[sc >= sc.max() - 1e-3]
        return float(np.mean(top)), float(sc.max())

    dy, _ = best(np.arange(-span_m, span_m + 1e-9, 0.01))
    p_c = p_all
    dy, sc = best(dy + np.arange(-0.012, 0.0121, 0.001))
    return t_w_c @ planar(0.0, dy, 0.0), sc


def uninformed_init(points_w: np.ndarray, t_world_cam: np.ndarray) -> np.ndarray:
    """The "ICP alone" start of the paper's Table 3: no estimate of the object, so the model
    is placed with its cuboid centre on the centroid of the whole cloud and its axes along
    the camera's (OpenCV) axes. Returns ``T_W_C`` (4 x 4)."""
    t = np.eye(4)
    t[:3, :3] = t_world_cam[:3, :3]
    centre_c = (c.CUBOID_MIN_C + c.CUBOID_MAX_C) / 2
    t[:3, 3] = points_w.mean(0) - t[:3, :3] @ centre_c
    return t
