"""Every scene compiles and steps without a MuJoCo warning; generated assets are current."""

import mujoco
import numpy as np
import pytest

from manway.twin import constants as c
from manway.twin.assets_gen import compartment_xml
from manway.twin.model import load_model


def test_compartment_xml_is_generated_from_constants():
    assert c.COMPARTMENT_XML.read_text() == compartment_xml()


@pytest.mark.parametrize("key", c.KEYFRAMES)
def test_scene_steps_two_seconds_without_warnings(key):
    m = load_model()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(key).id)
    d.ctrl[:6] = d.qpos[3:9]
    for _ in range(int(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning), [(i, w.number) for i, w in enumerate(d.warning) if w.number]
    assert np.all(np.isfinite(d.qpos))


def test_twin_steps_two_seconds_under_control(twin):
    twin.reset(seed=3)
    twin.command_twist(0.3, 0.1)
    twin.move_joints(np.deg2rad([10, -10, 130, 5, -25, -80]))
    twin.step(1000)
    assert all(w.number == 0 for w in twin.data.warning)
    assert twin.state().dam_state == "on_stand"


def test_named_sites_cameras_and_keyframes_exist():
    m = load_model()
    for site in (c.SITE_TCP, c.SITE_WAYPOINT, c.SITE_TARGET, c.SITE_SEAT, c.SITE_DAM_GRIP):
        assert m.site(site).id >= 0
    for cam in (c.CAMERA_COLOR, c.CAMERA_DEPTH, c.CAMERA_OVERVIEW):
        assert m.camera(cam).id >= 0
    assert [m.key(i).name for i in range(m.nkey)] == list(c.KEYFRAMES)


def test_waypoint_is_the_manway_centroid(twin):
    pos, _ = twin.site_pose(c.SITE_WAYPOINT)
    want = twin.compartment_transform() @ np.array([*c.MANWAY_CENTER_C, 1.0])
    np.testing.assert_allclose(pos, want[:3], atol=1e-9)


def test_link_masses_are_the_published_ones():
    m = load_model()
    for name, mass in c.LINK_MASSES_KG.items():
        body = "arm_base" if name == "link_0" else name
        assert m.body(body).mass[0] == pytest.approx(mass, abs=1e-6)


def test_keyframes_are_read_from_the_model_by_name(twin):
    from manway.planning.passage import HOME_Q
    from manway.twin.errors import UnknownNameError
    from manway.twin.model import keyframe_arm_q

    with pytest.raises(UnknownNameError,
                       match=r"no key named 'hom'; valid: \['home', 'stow', 'perceive', 'camera_check'\]"):
        keyframe_arm_q("hom")
    k = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_KEY, "perceive")
    assert keyframe_arm_q("perceive") == pytest.approx(twin.model.key_qpos[k][twin.ids.arm_qpos])
    assert np.array_equal(HOME_Q, twin.keyframe_arm_q("home"))
    assert np.allclose(twin.state().q_ref, HOME_Q)  # a reset starts at home
