"""Render the scene from the ``overview`` camera to a PNG (``manway render``)."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from PIL import Image

from manway.twin import constants as c
from manway.twin.twin import Twin


def render_overview(path: Path, seed: int | None = None, width: int = 1600, height: int = 900,
                    keyframe: str = "home") -> Path:
    """Write the overview camera's image of a scenario (nominal if ``seed`` is None)."""
    twin = Twin()
    twin.reset(seed=seed)
    if keyframe != "home":
        twin.move_joints(twin.model.key(keyframe).qpos[twin.ids.arm_qpos])
    twin.step(100)
    renderer = mujoco.Renderer(twin.model, height=height, width=width)
    renderer.update_scene(twin.data, camera=c.CAMERA_OVERVIEW)
    img = renderer.render()
    renderer.close()
    twin.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(img)).save(path)
    return path


def render_twin_overview(twin: Twin, path: Path, width: int = 1280, height: int = 720) -> Path:
    """Write an image of ``twin`` as it stands from a free camera behind and above the robot's
    working area, aimed at the middle of the compartment's front wall (every man-way of a
    site in view: the frame widens with the wall)."""
    m, d = twin.model, twin.data
    t_wc = twin.compartment_transform()
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    comp = twin.ids.compartment_body
    for g in range(m.ngeom):  # the compartment's front wall, in C
        if m.geom_bodyid[g] == comp and m.geom(g).name.startswith("wall_front"):
            p = np.linalg.inv(t_wc) @ np.array([*d.geom_xpos[g], 1.0])
            lo, hi = np.minimum(lo, p[:3] - m.geom_size[g]), np.maximum(hi, p[:3] + m.geom_size[g])
    mid_c = np.array([0.3, (lo[1] + hi[1]) / 2, 0.9, 1.0])
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (t_wc @ mid_c)[:3]
    cam.distance = max(4.0, 1.6 * (hi[1] - lo[1]))
    yaw_c = np.degrees(np.arctan2(t_wc[1, 0], t_wc[0, 0]))
    cam.azimuth = yaw_c + 30.0  # from in front of the wall, a little to the side
    cam.elevation = -25.0
    renderer = mujoco.Renderer(m, height=height, width=width)
    renderer.update_scene(d, camera=cam)
    img = renderer.render()
    renderer.close()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(img)).save(path)
    return path
