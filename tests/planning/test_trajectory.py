"""Trajectory verification: dense collision checks with the margin, limits, timing, execution."""

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.trajectory import densify, execute, time_parameterize, verify
from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, VerificationError


@pytest.fixture(scope="module")
def scene_checker():
    scene = ps.PassageScene.nominal()
    return scene, scene.checker(0.01)


def test_a_trajectory_through_the_wall_is_rejected(scene_checker):
    scene, ck = scene_checker
    goal = ps.goal_configuration(scene, ck, ps.TARGET_SITE_C)
    through = goal.copy()
    through[0] += 0.4  # swing the forearm sideways through the front wall
    assert not ck.in_collision(goal)[0]
    with pytest.raises(VerificationError, match="wall_front|rim"):
        verify(np.array([goal, through]), ck)


def test_collisions_between_the_given_points_are_found(scene_checker):
    scene, ck = scene_checker
    goal = ps.goal_configuration(scene, ck, ps.TARGET_SITE_C)
    path = np.array([ps.HOME_Q, goal])  # both ends free; the straight joint line hits the rim
    assert not ck.in_collision(path).any()
    with pytest.raises(VerificationError, match="rim"):
        verify(path, ck)


def test_joint_limits_are_checked(scene_checker):
    _, ck = scene_checker
    q = ps.HOME_Q.copy()
    q[2] = np.deg2rad(170)
    with pytest.raises(VerificationError, match="joint_3"):
        verify(np.array([ps.HOME_Q, q]), ck)


def test_free_path_is_timed_within_the_velocity_limits(scene_checker):
    _, ck = scene_checker
    path = np.array([ps.HOME_Q, ps.HOME_Q + [0.4, -0.1, 0.2, 0.5, 0.3, -0.6]])
    tr = verify(path, ck)
    assert np.max(np.abs(np.diff(tr.qs, axis=0))) <= 0.005 + 1e-12
    vel = np.abs(np.diff(tr.qs, axis=0)) / np.diff(tr.times)[:, None]
    assert np.all(vel <= c.VELOCITY_LIMITS_RAD_S * (1 + 1e-9))
    assert np.max(vel / c.VELOCITY_LIMITS_RAD_S) > 0.8  # and not needlessly slow
    assert tr.min_clearance_m > 0.01
    back = tr.reversed()
    np.testing.assert_array_equal(back.qs, tr.qs[::-1])
    assert back.duration_s == pytest.approx(tr.duration_s)


def test_time_parameterize_short_paths_and_bad_input():
    qs = densify(np.array([np.zeros(6), np.full(6, 0.01)]))
    t = time_parameterize(qs)
    assert t[0] == 0 and np.all(np.diff(t) > 0)
    with pytest.raises(InvalidInputError):
        time_parameterize(qs, speed=1.5)
    with pytest.raises(InvalidInputError):
        densify(np.zeros((3, 5)))


def test_execute_runs_only_verified_trajectories(twin):
    q0 = twin.state().q
    with pytest.raises(InvalidInputError, match="VerifiedTrajectory"):
        execute(twin, (np.array([0.0, 1.0]), np.array([q0, q0])))
    tr = verify(np.array([q0, q0 + [0.3, 0.0, 0.0, 0.0, 0.0, 0.2]]), twin.checker)
    dur = execute(twin, tr)
    twin.step(int((dur + 0.3) / c.TIMESTEP_S))
    np.testing.assert_allclose(twin.state().q, tr.qs[-1], atol=2e-3)


def _verify_point_by_point(path, ck, margin_m):
    """What verify did before the whole-path query: every dense point by in_collision, then
    min_clearance; the error message or the clearance."""
    dense = densify(path)
    saved = ck.margin_m
    ck.set_margin(margin_m)
    try:
        col = ck.in_collision(dense)
        if col.any():
            k = int(np.argmax(col))
            return f"dense point {k} of {len(dense)} collides within {margin_m} m: {ck.contacts(dense[k])[:3]}"
        return ck.min_clearance(dense)
    finally:
        ck.set_margin(saved)


@pytest.mark.parametrize("margin_m", [0.0, 0.010, 0.015])
def test_verify_raises_where_the_point_by_point_check_does(margin_m):
    """The committed policy's passages jittered towards the rim and stepped into contact: verify
    names the same first point and pairs as the point-by-point check, or reports its clearance."""
    from tests.twin import path_cases

    ck = ps.PassageScene.nominal().checker(0.015)
    raised = 0
    cases = path_cases.near_contact(path_cases.passages(2, seed=77 + int(margin_m * 1e3)), seed=5)
    for path in cases:
        want = _verify_point_by_point(path, ck, margin_m)
        if isinstance(want, str):
            raised += 1
            with pytest.raises(VerificationError) as e:
                verify(path, ck, margin_m)
            assert str(e.value) == want
        else:
            tr = verify(path, ck, margin_m)
            assert abs(tr.min_clearance_m - want) < 1e-9
        assert ck.margin_m == 0.015  # the checker's own margin is back
    assert 0 < raised < len(cases)
