"""Sensor faults: a biased depth reads long by what was asked; a misreported pose keeps the
image and moves the reported cameras together."""

import numpy as np
import pytest

from manway.twin.sensor_faults import biased_depth, misreported_pose, mount_error
from manway.twin.transforms import rotation_angle_deg


def test_bias_and_scale_apply_to_valid_depth_only(twin):
    f = twin.render_rgbd(noise=False)
    b = biased_depth(f, 0.02, 0.01)
    ok = f.depth > 0
    np.testing.assert_allclose(b.depth[ok], f.depth[ok] * 1.01 + 0.02, rtol=1e-6)
    assert np.all(b.depth[~ok] == 0)


def test_a_misreported_pose_moves_both_cameras_by_the_mount_error(twin):
    f = twin.render_rgbd(noise=False)
    d = mount_error(0.5, 0.01, np.random.default_rng(1))
    assert np.linalg.norm(d[:3, 3]) == pytest.approx(0.01) and rotation_angle_deg(d[:3, :3], np.eye(3)) == \
        pytest.approx(0.5)
    m = misreported_pose(f, d)
    np.testing.assert_allclose(m.t_world_depth @ d, f.t_world_depth, atol=1e-12)
    rel0 = np.linalg.inv(f.t_world_depth) @ f.t_world_color
    np.testing.assert_allclose(np.linalg.inv(m.t_world_depth) @ m.t_world_color, rel0, atol=1e-12)
    assert m.depth is f.depth and m.color is f.color
