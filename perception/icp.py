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

from perception import _libusb  # noqa: F401  (before open3d)
import open3d as o3d  # noqa: E402

from twin import constants as c
from twin.errors import InvalidInputError, check_finite
from twin.model import lookup
from twin.transforms import planar

reg = o3d.pipelines.registration

# (voxel [m], max correspondence distance [m], Tukey k [m], iterations, estimator) from
# coarse to fine: point-to-plane pulls the walls onto their planes in a few iterations; the
# last level adds point-to-point terms, which is what holds the pose along the walls'
# planes (the wall edges, the man-way hole and the dam stand)
LEVELS = ((0.05, 0.25, 0.10, 20, "plane"), (0.04, 0.15, 0.08, 15, "plane"),
          (0.025, 0.06, 0.04, 20, "point"))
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
    for t, h in boxes:
        local = (probe - t[:3, 3]) @ t[:3, :3]
        inside |= np.all(np.abs(local) < h, axis=1)
    return ModelCloud(p[~inside], np.ascontiguousarray(n[~inside]))


_LEVEL_CACHE: dict[tuple[int, tuple[float, ...]], tuple[mujoco.MjModel, tuple[ModelCloud, ...]]] = {}


def model_levels(model: mujoco.MjModel, levels=LEVELS) -> tuple[ModelCloud, ...]:
    """The model cloud at each ICP level's resolution (half its voxel, at least 2 cm),
    cached per model object."""
    key = (id(model), tuple(lv[0] for lv in levels))
    hit = _LEVEL_CACHE.get(key)
    if hit is None or hit[0] is not model:
        clouds = tuple(sample_compartment_model(model, max(lv[0] / 2, 0.02)) for lv in levels)
        hit = _LEVEL_CACHE[key] = (model, clouds)
    return hit[1]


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


def project_planar(t: np.ndarray) -> np.ndarray:
    """The nearest pose that stands upright on the floor: z = 0, yaw kept, roll = pitch = 0."""
    yaw = float(np.arctan2(t[1, 0], t[0, 0]))
    return planar(t[0, 3], t[1, 3], yaw)


def crop_scene(points_w: np.ndarray, t_world_c: np.ndarray, floor_z_m: float | None = 0.02,
               lo_c: np.ndarray = CROP_MIN_C, hi_c: np.ndarray = CROP_MAX_C) -> np.ndarray:
    """Scene points ``(N, 3)`` (world) inside the box ``[lo_c, hi_c]`` of the frame C at
    ``t_world_c``; points below ``floor_z_m`` (the floor) are dropped unless it is None."""
    local = (points_w - t_world_c[:3, 3]) @ t_world_c[:3, :3]
    keep = np.all((local >= lo_c) & (local <= hi_c), axis=1)
    if floor_z_m is not None:
        keep &= points_w[:, 2] > floor_z_m
    return points_w[keep]


def register(points_w: np.ndarray, t_init_world_c: np.ndarray, model: mujoco.MjModel,
             cam_world: np.ndarray | None = None, floor_prior: bool = True, crop: bool = True,
             levels=LEVELS) -> IcpResult:
    """Refine ``t_init_world_c`` (4 x 4) by registering the scene points ``(N, 3)`` (world
    frame) to the compartment model, coarse to fine, point-to-plane with a Tukey kernel
    then point-to-point. With ``crop`` the scene is cropped around the current estimate
    before every level (:func:`crop_scene`, grown by the level's correspondence distance, so
    that the crop's own border never acts as an edge of the object). With ``floor_prior``
    the floor points are dropped and the pose is projected after every level onto the
    upright poses standing on the floor (:func:`project_planar`). ``cam_world`` (3,), the
    camera position in the world, culls the model's back faces at every level."""
    points_w = check_finite("points_w", points_w)
    if points_w.ndim != 2 or points_w.shape[1] != 3:
        raise InvalidInputError(f"points_w must be (N, 3), got {points_w.shape}")
    t_init_world_c = check_finite("t_init_world_c", t_init_world_c, (4, 4))
    if len(points_w) < 50:
        return IcpResult(t_init_world_c, 0.0, float("inf"), len(points_w))
    clouds = model_levels(model, levels)
    t_w_c = t_init_world_c
    src, n_src = None, 0
    floor = 0.02 if floor_prior else None
    target = None
    for (voxel, dist, kernel, iters, kind), cloud in zip(levels, clouds):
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
        if kind == "plane":
            est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=kernel))
        else:
            est = reg.TransformationEstimationPointToPoint()
        res = reg.registration_icp(src, target, dist, np.linalg.inv(t_w_c), est,
                                   reg.ICPConvergenceCriteria(1e-9, 1e-9, iters))
        t_w_c = np.linalg.inv(res.transformation)
        if floor_prior:
            t_w_c = project_planar(t_w_c)
    # the confidence of the pose actually returned (after the last projection)
    ev = reg.evaluate_registration(src, target, levels[-1][1], np.linalg.inv(t_w_c))
    return IcpResult(t_w_c, float(ev.fitness),
                     float(ev.inlier_rmse) if ev.fitness > 0 else float("inf"), n_src)


def uninformed_init(points_w: np.ndarray, t_world_cam: np.ndarray) -> np.ndarray:
    """The "ICP alone" start of the paper's Table 3: no estimate of the object, so the model
    is placed with its cuboid centre on the centroid of the whole cloud and its axes along
    the camera's (OpenCV) axes. Returns ``T_W_C`` (4 x 4)."""
    t = np.eye(4)
    t[:3, :3] = t_world_cam[:3, :3]
    centre_c = (c.CUBOID_MIN_C + c.CUBOID_MAX_C) / 2
    t[:3, 3] = points_w.mean(0) - t[:3, :3] @ centre_c
    return t
