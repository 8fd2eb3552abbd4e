"""The damped-least-squares IK's pose error at tiny and near-pi rotations."""

import numpy as np

from manway.planning import passage as ps
from manway.planning.ik_numeric import pose_error, solve_ik_numeric, tcp_jacobian
from manway.twin.transforms import make_transform


def test_pose_error_resolves_tiny_rotations():
    # arccos of the trace cannot see rotations below ~2e-8 rad; the solver's tolerance is 1e-9
    rot = make_transform(np.zeros(3), np.array([np.cos(5e-10), np.sin(5e-10), 0.0, 0.0]))
    np.testing.assert_allclose(pose_error(np.eye(4), rot)[3:], [1e-9, 0.0, 0.0], rtol=1e-6, atol=1e-15)
    assert np.allclose(pose_error(np.eye(4), np.eye(4)), 0.0)
    half = make_transform(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))  # pi about z
    np.testing.assert_allclose(np.abs(pose_error(np.eye(4), half)[3:]), [0, 0, np.pi], atol=1e-9)


def test_solver_reaches_its_tolerance_from_a_yawed_base():
    # the attach pose seen from the IRM's base pose, C (-0.938, 0.002, 5.5 deg): with the
    # arccos error the solver stalled at ~3e-8 rad and returned None here (12 of 40 targets)
    scene = ps.PassageScene.nominal((-0.938, 0.002, float(np.deg2rad(5.5))))
    seed = np.array([0.088, 0.91, 1.192, 3.053, -0.519, 0.154])  # a seed 0.1 rad away
    for p in ps.sample_targets(np.random.default_rng(3), 12):
        t = scene.target_pose_arm(p)
        q = solve_ik_numeric(t, seed)
        assert q is not None
        assert np.linalg.norm(pose_error(tcp_jacobian(q)[0], t)) < 1e-9
