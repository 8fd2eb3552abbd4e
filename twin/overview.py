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
