"""The camera check against the robot's deck: a sound camera verifies; a mounting error,
a depth bias and a scale error are measured and corrected; a gross one is refused."""

import mujoco
import numpy as np
import pytest

from manway.perception.camcheck import IDENTITY, Calibration, apply_calibration, camera_check
from manway.twin.errors import InvalidInputError
from manway.twin.sensor_faults import biased_depth, misreported_pose, mount_error
from manway.twin.transforms import planar, rotation_angle_deg


@pytest.fixture(scope="module")
def check_view(scene_twin):
    t = scene_twin
    t.reset(61)
    k = mujoco.mj_name2id(t.model, mujoco.mjtObj.mjOBJ_KEY, "camera_check")
    t.data.qpos[t.ids.arm_qpos] = t.model.key_qpos[k][t.ids.arm_qpos]
    mujoco.mj_forward(t.model, t.data)
    return t.render_rgbd(), planar(*t.base_pose()), t.model


def _check(frame, base, model):
    return camera_check(frame.depth, frame.k_depth, np.linalg.inv(base) @ frame.t_world_depth, model)


def test_a_sound_camera_verifies_with_no_correction(check_view):
    frame, base, model = check_view
    chk = _check(frame, base, model)
    assert chk.verified and chk.correctable and chk.reason == "ok"
    assert chk.translation_m < 0.002 and chk.rotation_deg < 0.05
    assert abs(chk.bias_m) < 0.002 and abs(chk.scale) < 0.002


def test_mount_bias_and_scale_errors_are_measured_and_corrected(check_view):
    frame, base, model = check_view
    delta = mount_error(0.5, 0.01, np.random.default_rng(7))
    bad = misreported_pose(biased_depth(frame, 0.02, 0.02), delta)
    chk = _check(bad, base, model)
    assert chk.verified and chk.correctable
    err = np.linalg.inv(chk.delta) @ delta
    assert np.linalg.norm(err[:3, 3]) < 0.002 and rotation_angle_deg(err[:3, :3], np.eye(3)) < 0.05
    assert chk.bias_m == pytest.approx(0.02, abs=0.002) and chk.scale == pytest.approx(0.02, abs=0.002)
    fixed = apply_calibration(bad, Calibration.from_check(chk))
    assert np.max(np.abs(fixed.t_world_depth - frame.t_world_depth)) < 0.003
    ok = frame.depth > 0
    assert np.median(np.abs(fixed.depth[ok] - frame.depth[ok])) < 0.002


def test_a_gross_mount_error_is_refused_for_recalibration(check_view):
    frame, base, model = check_view
    chk = _check(misreported_pose(frame, mount_error(4.0, 0.05, np.random.default_rng(8))), base, model)
    assert not chk.correctable
    with pytest.raises(InvalidInputError, match="not usable"):
        Calibration.from_check(chk)


def test_identity_changes_nothing_and_no_depth_fails(check_view):
    frame, base, model = check_view
    assert apply_calibration(frame, IDENTITY) is frame
    chk = _check(biased_depth(frame, 0.0, -1.0), base, model)  # every depth 0: no points
    assert not chk.verified and chk.reason == "too_few_reference_points"
