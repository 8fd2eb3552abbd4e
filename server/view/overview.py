"""The overview inset of the operator page: the twin seen from straight above, rendered by
MuJoCo, so the robot's place in the cell is always in sight whatever the 3D view shows.

The camera looks down on the middle of the robot (all of it, the arm too), the dam's stand
and the man-way, turned with the compartment (its wall across the top of the image), high
enough that all three fit with a margin. One render is shared by requests that arrive within ``max_age_s``
(as :class:`server.view.camera.CameraImages`); it runs on the twin's render thread (an
OpenGL context belongs to one thread) off a copy of the state taken under the sim lock.
"""

from __future__ import annotations

import copy
import threading
import time

import mujoco
import numpy as np

from manway.server.view.camera import encode

SIZE_PX = (360, 240)  # width, height
MARGIN_M = 0.25  # free floor around what is shown [m]
MIN_HALF_M = 1.6  # the least half-height of the floor shown [m]
MIN_FILL = 0.8  # of the half-field that what is shown may fill (the rest kept free at each edge)


def robot_geoms(model: mujoco.MjModel) -> np.ndarray:
    """The ids of the robot's geoms (every body under the mobile base's root)."""
    root = model.body_rootid[model.body("base").id]
    body = model.geom_bodyid
    return np.nonzero((model.body_rootid[body] == root) & (body > 0))[0]


def overview_camera(robot_w: np.ndarray, robot_pad_m: np.ndarray | float, t_world_c: np.ndarray, fovy_deg: float,
                    aspect: float = SIZE_PX[0] / SIZE_PX[1]) -> mujoco.MjvCamera:
    """A free camera straight above the robot (its geoms' centres (N, 3) [m, world], each
    grown by its ``robot_pad_m``, scalar or (N,)), the dam's stand and the man-way, its
    image's up along the compartment's x (into the compartment), high enough that all of it,
    with ``MARGIN_M`` around, lies inside ``MIN_FILL`` of the view; a tall part (the arm
    raised) is nearer the camera and seen larger, which the height allows for."""
    from manway.twin import constants as c

    robot = np.asarray(robot_w, float).reshape(-1, 3)
    if not len(robot) or not np.all(np.isfinite(robot)):
        raise ValueError("robot_w: expected finite (N, 3) points, N >= 1")

    def w(p_c) -> np.ndarray:
        return t_world_c[:3, :3] @ np.asarray(p_c, float) + t_world_c[:3, 3]

    sx, sy, sz = c.STAND_SIZE_M
    stand = [w([c.STAND_CENTER_C[0] + a * sx / 2, c.STAND_CENTER_C[1] + b * sy / 2, sz])
             for a in (-1, 1) for b in (-1, 1)]
    pts = np.r_[robot, stand, [w(c.MANWAY_CENTER_C)]]
    pad = np.r_[np.broadcast_to(np.asarray(robot_pad_m, float), (len(robot),)), np.zeros(5)] + MARGIN_M
    x_c = t_world_c[:2, 0] / np.linalg.norm(t_world_c[:2, 0])  # the image's up
    y_c = np.array([-x_c[1], x_c[0]])  # across it
    up, side = pts[:, :2] @ x_c, pts[:, :2] @ y_c
    u_mid = ((up + pad).max() + (up - pad).min()) / 2
    s_mid = ((side + pad).max() + (side - pad).min()) / 2
    ty = np.tan(np.radians(fovy_deg) / 2) * MIN_FILL
    tx = ty * aspect
    # a point at height z is inside when its offset + pad <= t (H - z): H the camera's height
    height = max(MIN_HALF_M / ty, float(np.max(pts[:, 2] + (np.abs(up - u_mid) + pad) / ty)),
                 float(np.max(pts[:, 2] + (np.abs(side - s_mid) + pad) / tx)))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (*(u_mid * x_c + s_mid * y_c), 0.0)
    cam.distance = height
    cam.azimuth = float(np.degrees(np.arctan2(x_c[1], x_c[0])))  # the image's up: into the compartment
    cam.elevation = -89.9  # straight down (-90 exactly has no defined up)
    return cam


class OverviewImages:
    """``jpeg()``: the overview from above now (see the module)."""

    def __init__(self, sim, size_px: tuple[int, int] = SIZE_PX, max_age_s: float = 0.5):
        self.sim, self.size_px, self.max_age_s = sim, size_px, max_age_s
        self._lock = threading.Lock()
        self._renderer: mujoco.Renderer | None = None
        self._jpeg: bytes | None = None
        self._t = -1e9
        self.renders = 0

    def _render(self, data: mujoco.MjData, cam: mujoco.MjvCamera) -> np.ndarray:  # on the render thread
        if self._renderer is None:
            w, h = self.size_px
            self._renderer = mujoco.Renderer(self.sim.twin.model, height=h, width=w)
        self._renderer.update_scene(data, camera=cam)
        return self._renderer.render().copy()

    def image(self) -> np.ndarray:
        """The overview now, (H, W, 3) uint8, rendered afresh."""
        with self.sim.access() as twin:
            data = copy.copy(twin.data)
            t_wc = twin.compartment_transform()
            fovy = float(twin.model.vis.global_.fovy)
        geoms = robot_geoms(self.sim.twin.model)
        cam = overview_camera(data.geom_xpos[geoms], self.sim.twin.model.geom_rbound[geoms], t_wc, fovy,
                              self.size_px[0] / self.size_px[1])
        return self.sim.twin._render_thread().submit(self._render, data, cam).result()

    def jpeg(self) -> bytes:
        with self._lock:  # one render at a time; requests meanwhile share it
            if self._jpeg is None or time.monotonic() - self._t > self.max_age_s:
                self._jpeg, self._t = encode(self.image(), "JPEG"), time.monotonic()
                self.renders += 1
            return self._jpeg

    def close(self) -> None:
        if self._renderer is not None:
            self.sim.twin._render_thread().submit(self._renderer.close).result()
            self._renderer = None
