"""The distractor scene: it compiles and steps, its layout keeps the robot's working area
clear, an occluder hides part of the wall, wall textures are swapped by name."""

import mujoco
import numpy as np
import pytest

from manway.twin import distractors as dis
from manway.twin.errors import UnknownNameError
from manway.twin.twin import Twin


@pytest.fixture(scope="module")
def dtwin():
    t = Twin(dis.SCENE_DISTRACTORS_XML)
    yield t
    t.close()


def test_the_scene_steps_without_warnings_and_the_nominal_has_no_distractors(dtwin):
    dtwin.reset(5)
    dtwin.step(500)
    assert all(w.number == 0 for w in dtwin.data.warning)
    assert Twin().distractors is None


def test_a_layout_keeps_the_working_area_and_the_robot_clear(dtwin):
    for seed in range(6):
        dtwin.reset(seed)
        tc = np.linalg.inv(dtwin.compartment_transform())
        start = dtwin.base_pose()[:2]
        for name, mid in dtwin.distractors.mocap.items():
            p = dtwin.data.mocap_pos[mid]
            if p[2] < -1 or dis.RADIUS_M[name] == 0:
                continue
            loc = tc @ np.array([p[0], p[1], 0.0, 1.0])
            (x0, x1), (y0, y1) = dis.CLEAR_C
            assert not (x0 < loc[0] < x1 and y0 < loc[1] < y1), name
            assert np.hypot(*(p[:2] - start)) > 1.0 + dis.RADIUS_M[name] - 1e-9, name


def test_an_occluder_hides_part_of_the_wall_and_parks_again(dtwin):
    from manway.perception.dataset import place_view

    dtwin.reset(7)
    dtwin.distractors.park(dtwin.data)
    cam = place_view(dtwin, 2.2, 0.0)
    mujoco.mj_forward(dtwin.model, dtwin.data)
    clear = dtwin.render_rgbd(noise=False).depth
    dtwin.distractors.place_occluder(dtwin.data, "cabinet", cam, dtwin.compartment_transform(), 0.4, 1.0)
    hidden = dtwin.render_rgbd(noise=False).depth
    nearer = (hidden > 0) & (clear > 0) & (hidden < clear - 0.3)
    assert 0.05 < nearer.mean() < 0.6
    dtwin.distractors.park(dtwin.data, ("cabinet",))
    mujoco.mj_kinematics(dtwin.model, dtwin.data)
    assert np.allclose(dtwin.render_rgbd(noise=False).depth, clear)


def test_wall_textures_are_set_by_name_and_unknown_ones_raise(dtwin):
    m = dtwin.model
    mat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, "sg_steel")
    dis.set_wall_look(m, dis.WallLook("wall_checker", (1.0, 1.0, 1.0)))
    assert m.texture(int(m.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB])).name == "wall_checker"
    dis.set_wall_look(m, dis.WallLook(None, (0.5, 0.5, 0.5)))
    assert m.texture(int(m.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB])).name == "steel_tex"
    with pytest.raises(UnknownNameError, match="wall_plates"):
        dis.set_wall_look(m, dis.WallLook("no_such", (1, 1, 1)))
    assert not set(dis.WALL_TEXTURES_TRAIN) & set(dis.WALL_TEXTURES_HELD_OUT)
    with pytest.raises(UnknownNameError, match="toolbox"):
        dtwin.distractors.place(dtwin.data, "anvil", (0, 0, 0))
