"""The RealSense D435i model: pinhole intrinsics, RGB-D rendering, depth noise, point clouds.

Image conventions are OpenCV's: pixel (u, v) with v down; the camera frame has +z along
the optical axis, +y down. MuJoCo cameras look along -z with +y up; the conversion is made
here, once. Depth images are float32 metres with 0 marking an invalid pixel (a hole).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from manway.twin import constants as c
from manway.twin.errors import InvalidInputError

MJ_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])  # camera frame: MuJoCo (y up, -z view) -> OpenCV
DISPARITY_NOISE_PX = 0.08  # subpixel disparity noise of the stereo matcher (RMS)
MAX_GEOM = 1000  # abstract-scene capacity: the testbed draws about 200 geoms
# Pixels a surface loses to the invalid band beside a depth edge (apply_depth_noise), by
# the side of the edge it lies on: left, right (the stereo shadow), above, below. What a
# perception algorithm knows of the sensor, as it would from the real camera's data.
EDGE_LOSS_PX = (1, 2, 0, 1)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of ``width`` x ``height``."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view [deg]."""
        return (float(np.degrees(2 * np.arctan(self.width / 2 / self.fx))),
                float(np.degrees(2 * np.arctan(self.height / 2 / self.fy))))

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy}


def intrinsics(model: mujoco.MjModel, camera: str, width: int, height: int) -> Intrinsics:
    """Intrinsics of a MuJoCo camera rendered at ``width`` x ``height`` pixels."""
    cam = model.camera(camera)
    sensor = model.cam_sensorsize[cam.id]
    if sensor[0] > 0:  # physical camera model: focal lengths and principal point in metres
        fxl, fyl, pxl, pyl = model.cam_intrinsic[cam.id]
        fx, fy = fxl / sensor[0] * width, fyl / sensor[1] * height
        cx = width / 2 + pxl / sensor[0] * width
        cy = height / 2 - pyl / sensor[1] * height
    else:  # fovy camera with square pixels
        fy = height / 2 / np.tan(np.radians(model.cam_fovy[cam.id]) / 2)
        fx, cx, cy = fy, width / 2, height / 2
    return Intrinsics(width, height, float(fx), float(fy), float(cx), float(cy))


def resolution(model: mujoco.MjModel, camera: str) -> tuple[int, int]:
    """The image size (width, height) [px] the MJCF gives ``camera`` (its ``resolution``):
    what the twin renders it at."""
    w, h = (int(v) for v in model.cam_resolution[model.camera(camera).id])
    return w, h


def camera_pose_cv(data: mujoco.MjData, camera: str) -> np.ndarray:
    """World pose (4 x 4) of a camera in the OpenCV convention (+z forward, +y down)."""
    cam = data.camera(camera)
    t = np.eye(4)
    t[:3, :3] = cam.xmat.reshape(3, 3)
    t[:3, 3] = cam.xpos
    return t @ MJ_TO_CV


def stereo_sigma_m(depth_m: np.ndarray, fx_px: float) -> np.ndarray:
    """RMS depth error [m] of a stereo camera: z^2 * sigma_disparity / (f * baseline)."""
    return depth_m**2 * DISPARITY_NOISE_PX / (fx_px * c.STEREO_BASELINE_M)


def apply_depth_noise(depth: np.ndarray, k: Intrinsics, rng: np.random.Generator,
                      scale: float = 1.0, depth_range_m: tuple[float, float] = c.DEPTH_RANGE_M) -> np.ndarray:
    """Corrupt an ideal depth image like a D435i: noise growing with z^2, holes, range.

    - Gaussian error with RMS ``scale * stereo_sigma_m(z)`` (9.5 mm, 0.47 %, at 2 m for scale 1),
      quantised to 1 mm;
    - holes at depth discontinuities (jumps > 4 % of the depth, and the occluded pixels
      beside them), and 0.3 % random dropouts;
    - pixels outside ``depth_range_m`` (the 0.3-3.0 m of the full-resolution stream) are invalid (0).
    """
    z = depth.astype(np.float32, copy=True)
    valid = (z > depth_range_m[0]) & (z < depth_range_m[1])
    jump_x = np.abs(np.diff(z, axis=1)) > 0.04 * z[:, 1:]
    jump_y = np.abs(np.diff(z, axis=0)) > 0.04 * z[1:, :]
    edges = np.zeros_like(valid)
    edges[:, 1:] |= jump_x
    edges[:, :-1] |= jump_x
    edges[1:, :] |= jump_y
    edges[:, 2:] |= jump_x[:, :-1]  # stereo shadow to the right of the edge
    valid &= ~edges
    valid &= rng.random(z.shape, dtype=np.float32) > 0.003
    noise = rng.standard_normal(z.shape, dtype=np.float32)
    z = z + scale * stereo_sigma_m(z, k.fx).astype(np.float32) * noise
    z = np.round(z * 1000.0) / 1000.0
    return np.where(valid, z, 0.0).astype(np.float32)


def backproject(depth: np.ndarray, k: Intrinsics, stride: int = 1) -> np.ndarray:
    """Points ``(N, 3)`` [m] in the OpenCV camera frame from the valid pixels of ``depth``."""
    if depth.shape != (k.height, k.width):
        raise InvalidInputError(
            f"depth must have shape {(k.height, k.width)} for these intrinsics, got {depth.shape}")
    z = depth[::stride, ::stride]
    v, u = np.mgrid[0 : k.height : stride, 0 : k.width : stride]
    m = z > 0
    z = z[m]
    x = (u[m] + 0.5 - k.cx) / k.fx * z
    y = (v[m] + 0.5 - k.cy) / k.fy * z
    return np.stack([x, y, z], axis=1)


def transform_points(t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 4 x 4 transform to points ``(N, 3)``."""
    return pts @ t[:3, :3].T + t[:3, 3]


@dataclass
class RGBDFrame:
    """One camera frame: colour (H, W, 3) uint8, depth (h, w) float32 [m], their intrinsics
    and world poses (OpenCV convention), and the simulation time [s] it was taken at."""

    color: np.ndarray
    depth: np.ndarray
    k_color: Intrinsics
    k_depth: Intrinsics
    t_world_color: np.ndarray
    t_world_depth: np.ndarray
    sim_time_s: float

    def point_cloud(self, frame: str = "world", stride: int = 1) -> np.ndarray:
        """Depth points ``(N, 3)`` [m] in the ``"camera"`` or ``"world"`` frame."""
        pts = backproject(self.depth, self.k_depth, stride)
        if frame == "camera":
            return pts
        if frame == "world":
            return transform_points(self.t_world_depth, pts)
        raise InvalidInputError(f"frame must be 'camera' or 'world', got {frame!r}")


class RGBDCamera:
    """Renders the D435i's colour and depth streams from a twin's model and data, at the
    sizes the MJCF gives its cameras (:func:`resolution`) unless told others."""

    def __init__(self, model: mujoco.MjModel, color_size: tuple[int, int] | None = None,
                 depth_size: tuple[int, int] | None = None, depth_range_m: tuple[float, float] | None = None):
        color_size = color_size or resolution(model, c.CAMERA_COLOR)
        depth_size = depth_size or resolution(model, c.CAMERA_DEPTH)
        for name, (w, h) in (("color_size", color_size), ("depth_size", depth_size)):
            if not (0 < w <= 1920 and 0 < h <= 1080):
                raise InvalidInputError(f"{name} must be within 1920 x 1080, got {w} x {h}")
        self.model = model
        self.color_size, self.depth_size = color_size, depth_size
        self.depth_range_m = tuple(c.DEPTH_RANGE_M if depth_range_m is None else depth_range_m)
        self._color = mujoco.Renderer(model, height=color_size[1], width=color_size[0], max_geom=MAX_GEOM)
        self._depth = mujoco.Renderer(model, height=depth_size[1], width=depth_size[0], max_geom=MAX_GEOM)
        self._depth.enable_depth_rendering()
        self.k_color = intrinsics(model, c.CAMERA_COLOR, *color_size)
        self.k_depth = intrinsics(model, c.CAMERA_DEPTH, *depth_size)

    def _fresh_scenes(self) -> None:
        """A new abstract scene for each frame: a reused one carries state from the previous
        frame into the next (the same state rendered after different frames differed in the
        last bits), and a frame must depend on the state alone to be reproducible."""
        for r in (self._color, self._depth):
            scene = mujoco.MjvScene(self.model, maxgeom=MAX_GEOM)
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False  # software GL: shadows and
            scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False  # reflections cost 3x
            r._scene = scene  # mujoco.Renderer keeps its scene here

    def render(self, data: mujoco.MjData, rng: np.random.Generator | None = None,
               noise_scale: float = 1.0) -> RGBDFrame:
        """Render one frame; depth noise is applied when ``rng`` is given."""
        self._fresh_scenes()
        self._color.update_scene(data, camera=c.CAMERA_COLOR)
        color = self._color.render().copy()
        self._depth.update_scene(data, camera=c.CAMERA_DEPTH)
        depth = self._depth.render().astype(np.float32)
        if rng is not None:
            depth = apply_depth_noise(depth, self.k_depth, rng, noise_scale, self.depth_range_m)
        else:
            lo, hi = self.depth_range_m
            depth = np.where((depth > lo) & (depth < hi), depth, 0.0).astype(np.float32)
        return RGBDFrame(color, depth, self.k_color, self.k_depth,
                         camera_pose_cv(data, c.CAMERA_COLOR), camera_pose_cv(data, c.CAMERA_DEPTH),
                         float(data.time))

    def close(self) -> None:
        self._color.close()
        self._depth.close()


def close_range_camera(model: mujoco.MjModel) -> RGBDCamera:
    """The D435i in its close-range mode: both streams at :data:`twin.constants.CLOSE_DEPTH_SIZE`
    (480 x 270), where the stereo matcher's fixed disparity search (in pixels) reaches nearer,
    so the minimum depth is :data:`twin.constants.CLOSE_DEPTH_RANGE_M` (0.12 m) instead of
    0.3 m; what ATTACH looks at the seat with from a few centimetres back."""
    return RGBDCamera(model, c.CLOSE_DEPTH_SIZE, c.CLOSE_DEPTH_SIZE, c.CLOSE_DEPTH_RANGE_M)


GUARD_SIZE = (320, 180)  # the guard's depth stream: a quarter of the D435's per side


class GuardCamera:
    """The D435i's depth stream at :data:`GUARD_SIZE`, self-filtered: only geom group 1
    (the compartment, the stand and foreign objects) is rendered, not the robot, the part it
    holds or the markers, as a robot's self-filter removes its own body from its point
    cloud. What the man-way guard looks through (:class:`server.task.watchdogs.ManwayGuard`)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        w, h = GUARD_SIZE
        self._depth = mujoco.Renderer(model, height=h, width=w, max_geom=MAX_GEOM)
        self._depth.enable_depth_rendering()
        self.k = intrinsics(model, c.CAMERA_DEPTH, w, h)
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = 0
        self._opt.geomgroup[1] = 1
        self._opt.sitegroup[:] = 0

    def points_world(self, data: mujoco.MjData) -> np.ndarray:
        """The depth points ``(N, 3)`` [m] (world frame) within the D435's range."""
        self._depth._scene = mujoco.MjvScene(self.model, maxgeom=MAX_GEOM)
        self._depth.update_scene(data, camera=c.CAMERA_DEPTH, scene_option=self._opt)
        depth = self._depth.render().astype(np.float32)
        depth = np.where((depth > c.DEPTH_RANGE_M[0]) & (depth < c.DEPTH_RANGE_M[1]), depth, 0.0)
        return transform_points(camera_pose_cv(data, c.CAMERA_DEPTH), backproject(depth, self.k))

    def close(self) -> None:
        self._depth.close()
