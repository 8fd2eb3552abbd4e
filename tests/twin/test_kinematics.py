"""Forward kinematics: the MJCF arm equals the published modified-DH table."""

import mujoco
import numpy as np
import pytest

from manway.twin import constants as c
from manway.twin.kinematics import flange_pose, link_transforms, tcp_pose
from manway.twin.model import Ids, load_model


def test_mjcf_equals_dh_table_at_100_random_configurations(rng):
    m = load_model()
    d = mujoco.MjData(m)
    ids = Ids.of(m)
    qs = rng.uniform(c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1], (100, 6))
    frames = link_transforms(qs)
    tcp = tcp_pose(qs)
    base_inv = None
    for k, q in enumerate(qs):
        d.qpos[ids.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        if base_inv is None:
            tb = np.eye(4)
            tb[:3, :3] = d.xmat[ids.arm_base_body].reshape(3, 3)
            tb[:3, 3] = d.xpos[ids.arm_base_body]
            base_inv = np.linalg.inv(tb)
        for i, link in enumerate(c.ARM_LINKS):
            b = m.body(link).id
            p = base_inv[:3, :3] @ d.xpos[b] + base_inv[:3, 3]
            r = base_inv[:3, :3] @ d.xmat[b].reshape(3, 3)
            np.testing.assert_allclose(p, frames[k, i, :3, 3], atol=1e-6)
            np.testing.assert_allclose(r, frames[k, i, :3, :3], atol=1e-6)
        ptcp = base_inv[:3, :3] @ d.site_xpos[ids.tcp] + base_inv[:3, 3]
        np.testing.assert_allclose(ptcp, tcp[k, :3, 3], atol=1e-6)


def test_zero_pose_flange_matches_the_spec():
    np.testing.assert_allclose(flange_pose(np.zeros(6))[0, :3, 3], [0, 0.0345, 1.4525], atol=1e-12)


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((2, 7)), np.zeros((2, 3, 6))])
def test_fk_rejects_wrong_shapes(bad):
    with pytest.raises(ValueError, match="shape"):
        link_transforms(bad)
