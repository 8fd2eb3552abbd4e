"""The page's overview inset: the cell from straight above, a real MuJoCo render, with the
robot, the dam's stand and the man-way in the picture wherever the base stands."""

import io

import mujoco
import numpy as np
import pytest
from PIL import Image

from manway.server.view.overview import SIZE_PX, overview_camera, robot_geoms
from manway.twin.twin import Twin


def test_the_overview_is_a_jpeg_of_the_scene_and_close_requests_share_one_render(client):
    overview = client.app.state.overview
    answers = [client.get("/api/camera/overview.jpg") for _ in range(3)]
    assert all(r.status_code == 200 and r.headers["content-type"] == "image/jpeg" for r in answers)
    assert overview.renders == 1 and len({r.content for r in answers}) == 1  # within max_age_s: one render
    img = np.asarray(Image.open(io.BytesIO(answers[0].content)))
    assert img.shape == (SIZE_PX[1], SIZE_PX[0], 3) and img.std() > 5  # a real scene, not a blank frame


@pytest.fixture(scope="module")
def seg():
    """The twin and a segmenting renderer of the overview's size: (twin, render(cam) -> geom ids (H, W))."""
    twin = Twin()
    w, h = SIZE_PX
    r = mujoco.Renderer(twin.model, height=h, width=w)
    r.enable_segmentation_rendering()

    def render(cam: mujoco.MjvCamera) -> np.ndarray:
        r.update_scene(twin.data, camera=cam)
        return r.render()[..., 0]  # geom ids, -1 for none

    yield twin, render
    r.close()
    twin.close()


def _box(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows, cols = np.nonzero(mask)
    return rows.min(), rows.max(), cols.min(), cols.max()


@pytest.mark.parametrize("base", [(-0.7, 0.0, 0.0), (1.8, 0.0, 0.0), (-1.5, 1.6, 1.2), (0.3, -1.8, -2.4)])
def test_the_robot_stand_and_man_way_are_inside_the_picture_the_wall_across_the_top(seg, base):
    twin, render = seg
    m = twin.model
    home = twin.base_pose()
    try:
        twin.data.qpos[twin.ids.base_qpos] = base
        mujoco.mj_kinematics(m, twin.data)
        geoms = robot_geoms(m)
        cam = overview_camera(twin.data.geom_xpos[geoms], m.geom_rbound[geoms], twin.compartment_transform(),
                              float(m.vis.global_.fovy))
        ids = render(cam)
    finally:
        twin.data.qpos[twin.ids.base_qpos] = home
        mujoco.mj_kinematics(m, twin.data)
    h, w = ids.shape
    seen = ids >= 0
    body = np.where(seen, m.geom_bodyid[np.clip(ids, 0, None)], -1)
    robot_root = m.body_rootid[m.body("base").id]
    robot = seen & (m.body_rootid[np.clip(body, 0, None)] == robot_root) & (body > 0)  # the robot's own pixels
    stand = ids == m.geom("dam_stand").id
    wall = seen & np.isin(ids, [m.geom(f"wall_front_{side}").id for side in ("left", "right", "bottom", "top")])
    for name, mask in (("robot", robot), ("stand", stand)):
        assert mask.sum() > 30, (name, base)
        r0, r1, c0, c1 = _box(mask)
        assert r0 > 0 and c0 > 0 and r1 < h - 1 and c1 < w - 1, (name, base)  # whole, not cut by the edge
    assert wall.any()
    # the compartment's wall (where the man-way is) across the top: above the stand, which stands before it
    assert np.nonzero(wall)[0].mean() < np.nonzero(stand)[0].mean(), base


def test_the_overview_camera_refuses_points_it_cannot_frame():
    with pytest.raises(ValueError, match="finite"):
        overview_camera(np.array([[0.0, np.nan, 0.0]]), 0.1, np.eye(4), 45.0)
    with pytest.raises(ValueError, match="N >= 1"):
        overview_camera(np.zeros((0, 3)), 0.1, np.eye(4), 45.0)
