"""The base as the robot knows it: the mean of noisy localiser fixes, in C, with its sigma."""

import numpy as np
import pytest

from manway.planning.passage import BASE_POSE_C
from manway.server.task.localise import FIXES, estimate, fix_sensor, mean_pose, offset_in_base
from manway.twin.errors import InvalidInputError
from manway.twin.transforms import planar, planar_of


def test_the_mean_of_fixes_wraps_the_heading_and_refuses_no_fixes():
    zs = np.array([[1.0, 2.0, np.pi - 0.01], [1.2, 2.2, -np.pi + 0.01]])
    m = mean_pose(zs)
    assert m[:2] == pytest.approx([1.1, 2.1]) and abs(abs(m[2]) - np.pi) < 1e-9  # not 0
    with pytest.raises(InvalidInputError, match=r"shape \(K, 3\)"):
        mean_pose(np.zeros((0, 3)))


def test_the_estimate_is_off_the_truth_by_about_its_sigma_and_names_the_offset():
    comp = np.array([2.6, 0.0, 0.0])
    truth_c = planar_of(planar(*BASE_POSE_C) @ planar(0.0, 0.01, np.radians(0.5)))  # 10 mm left, 0.5 deg
    truth_w = planar_of(planar(*comp) @ planar(*truth_c))
    errs = []
    for k in range(30):
        fix = fix_sensor(7, k)
        zs = np.array([fix.measure(truth_w) for _ in range(FIXES)])
        pose_w, est = estimate(zs, fix.sigma, comp, 3.9)
        errs.append(pose_w - truth_w)
    errs = np.array(errs)
    assert est.fixes == FIXES and est.sigma_xy_m == pytest.approx(0.005 / np.sqrt(FIXES))
    assert 0.4 * est.sigma_xy_m < errs[:, :2].std() < 2.0 * est.sigma_xy_m  # noisy, as the sigma says
    assert np.abs(errs[:, 2]).max() > 0  # not the truth
    assert est.offset_lateral_m == pytest.approx(0.01, abs=0.004) and est.offset_yaw_deg == pytest.approx(0.5, abs=0.15)
    assert offset_in_base(np.array(BASE_POSE_C)) == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)


def test_fixes_are_reproducible_per_scene_and_fresh_per_look():
    a, b, c = fix_sensor(3, 0).measure(np.zeros(3)), fix_sensor(3, 0).measure(np.zeros(3)), fix_sensor(3, 1).measure(
        np.zeros(3))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_two_looks_at_a_standing_base_fuse_and_a_moved_base_stands_alone():
    from manway.server.task.localise import fuse

    comp, truth = np.array([2.6, 0.0, 0.0]), np.array([1.66, 0.002, 0.096])
    fix_a, fix_b = fix_sensor(9, 0), fix_sensor(9, 1)
    _, a = estimate(np.array([fix_a.measure(truth) for _ in range(FIXES)]), fix_a.sigma, comp, 3.9)
    _, b = estimate(np.array([fix_b.measure(truth) for _ in range(FIXES)]), fix_b.sigma, comp, 3.9)
    pose_w, both = fuse(a, b, comp)
    assert both.fixes == 2 * FIXES and both.sigma_xy_m == pytest.approx(a.sigma_xy_m / np.sqrt(2))
    assert pose_w == pytest.approx((a.pose_w.array() + b.pose_w.array()) / 2)
    moved = truth + [0.0, 0.0, np.radians(0.3)]  # slipped 0.3 deg in between: ~7 sigma of the difference
    _, c = estimate(np.array([fix_b.measure(moved) for _ in range(FIXES)]), fix_b.sigma, comp, 3.9)
    assert fuse(a, c, comp) is None
