"""Commands outside limits or malformed are refused whole; the servo holds its limits."""

import numpy as np
import pytest

from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, LimitError, StateError


@pytest.mark.parametrize(
    "q",
    [
        [0, 0, np.deg2rad(160) + 1e-6, 0, 0, 0],
        [0, -2 * np.pi - 1e-6, 0, 0, 0, 0],
        [np.inf, 0, 0, 0, 0, 0],
    ],
)
def test_out_of_limit_goals_raise_and_change_nothing(twin, q):
    before = twin.state().q_ref
    with pytest.raises(InvalidInputError):
        twin.move_joints(q)
    np.testing.assert_array_equal(twin.state().q_ref, before)
    assert not twin.arm_moving


@pytest.mark.parametrize("q", [[0, 0, 0, 0, 0], [np.nan] * 6, "abc", [[0] * 6]])
def test_malformed_goals_name_what_was_expected(twin, q):
    with pytest.raises(InvalidInputError, match="q_goal"):
        twin.move_joints(q)


def test_limit_error_names_the_joint_and_its_range(twin):
    with pytest.raises(LimitError, match=r"joint_3.*outside \[-2\.792527, 2\.792527\] rad"):
        twin.move_joints([0, 0, 3.0, 0, 0, 0])


def test_trajectory_faster_than_the_velocity_limit_is_rejected(twin):
    q0 = twin.state().q_ref
    q1 = q0 + np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    with pytest.raises(LimitError, match="joint_4"):
        twin.follow_trajectory([0.0, 0.1], [q0, q1])  # 5 rad/s > 3.93 rad/s
    assert not twin.arm_moving


def test_trajectory_must_start_at_the_arm(twin):
    q0 = twin.state().q_ref + 0.1
    with pytest.raises(InvalidInputError, match="start within 0.01 rad"):
        twin.follow_trajectory([0.0, 1.0], [q0, q0])


def test_big_move_respects_velocity_limits_and_arrives(twin):
    goal = np.deg2rad([90, -30, 100, 60, -60, 0])
    dq = np.abs(goal - twin.state().q_ref)
    dur = twin.move_joints(goal, speed=1.0)
    peak = np.zeros(6)
    for _ in range(int((dur + 0.5) / c.TIMESTEP_S)):
        twin.step()
        peak = np.maximum(peak, np.abs(twin.state().qdot))
    assert np.all(peak <= c.VELOCITY_LIMITS_RAD_S * 1.02), peak / c.VELOCITY_LIMITS_RAD_S
    # at full speed the joint with the farthest way (in time) runs at its limit, less the
    # 5 % headroom, and every joint at its own minimum-jerk peak 1.875 |dq| / T
    slowest = int(np.argmax(dq / c.VELOCITY_LIMITS_RAD_S))
    assert peak[slowest] >= 0.9 * c.VELOCITY_LIMITS_RAD_S[slowest], peak / c.VELOCITY_LIMITS_RAD_S
    np.testing.assert_allclose(peak, 1.875 * dq / dur, rtol=0.05, atol=0.01)
    np.testing.assert_allclose(twin.state().q, goal, atol=1e-3)


def test_servo_tracks_within_one_mrad_in_steady_state(twin):
    goal = np.deg2rad([20, 10, 100, 0, 30, 0])
    dur = twin.move_joints(goal)
    twin.step(int((dur + 1.5) / c.TIMESTEP_S))
    err = np.abs(twin.state().q - goal)
    assert np.all(err < 1e-3), err


def test_base_twist_limits(twin):
    with pytest.raises(LimitError, match="1.5 m/s"):
        twin.command_twist(1.6, 0.0)
    with pytest.raises(InvalidInputError):
        twin.command_twist(np.nan, 0.0)


def test_base_follows_twist_as_a_differential_drive(twin):
    twin.reset()
    x0, y0, yaw0 = twin.base_pose()
    twin.command_twist(0.5, 0.0)
    twin.step(1000)  # 2 s: 0.5 s of ramp at 1 m/s^2, then 0.5 m/s
    x, y, yaw = twin.base_pose()
    assert x - x0 == pytest.approx(0.875, abs=0.01)
    assert abs(y - y0) < 1e-3 and abs(yaw - yaw0) < 1e-3  # no sideways motion
    odo = twin.odometry()
    assert np.allclose(odo, twin.base_pose(), atol=2e-3)


def test_stop_latches_and_refuses_motion_until_released(twin):
    twin.move_joints(np.deg2rad([30, 0, 90, 0, 0, 0]))
    twin.command_twist(0.5, 0.0)
    twin.step(200)
    twin.stop()
    with pytest.raises(StateError):
        twin.move_joints(np.zeros(6))
    with pytest.raises(StateError):
        twin.command_twist(0.1, 0.0)
    twin.step(500)
    assert np.all(np.abs(twin.state().qdot) < 0.01)
    twin.release_stop()
    q = twin.state().q
    twin.step(250)
    np.testing.assert_allclose(twin.state().q, q, atol=1e-3)  # release does not resume motion
