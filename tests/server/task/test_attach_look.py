"""ATTACH's look pose from INSERT's own verified path (server.task.phases.attach.look_along_path):
the arm backs along the way it came in, through the real kinematics."""

import numpy as np
import pytest

from manway.planning.ik_numeric import solve_ik_numeric
from manway.planning.passage import GOAL_SEED_Q
from manway.server.task.phases.attach import LOOK_ALONG_M, LOOK_BACK_M, look_along_path
from manway.twin.kinematics import tcp_pose


def way_in(q_att: np.ndarray, backs_m: np.ndarray, across_m: float = 0.0) -> np.ndarray:
    """A joint path (K, 6) [rad] that comes in along the attach pose's tool axis from
    ``backs_m[0]`` back to the attach pose (``across_m`` off the axis until the last point)."""
    tcp_att = tcp_pose(q_att[None])[0]
    qs, q = [], q_att.copy()
    for d in backs_m[::-1]:  # solved from the attach pose outwards, each from the last
        pose = tcp_att.copy()
        pose[:3, 3] += tcp_att[:3, :3] @ np.array([across_m if d > 0 else 0.0, 0.0, -d])
        q = solve_ik_numeric(pose, q)
        assert q is not None
        qs.append(q)
    return np.array(qs[::-1])


def test_the_look_is_the_path_reversed_to_the_look_distance():
    q_att = GOAL_SEED_Q.copy()
    path = way_in(q_att, np.linspace(0.14, 0.0, 29))  # 5 mm apart
    back_path, back = look_along_path(path, q_att)
    assert np.allclose(back_path[0], q_att)
    assert LOOK_BACK_M <= back <= LOOK_BACK_M + 0.0051  # the first point that far back, from the end
    # every point of the way back is one of the path's own, in reverse
    assert all(np.min(np.max(np.abs(path - q), axis=1)) < 1e-12 for q in back_path[1:])
    tcp_att, look = tcp_pose(q_att[None])[0], tcp_pose(back_path[-1:])[0]
    local = tcp_att[:3, :3].T @ (look[:3, 3] - tcp_att[:3, 3])
    assert -local[2] == pytest.approx(back, abs=1e-6) and np.hypot(*local[:2]) < 1e-4


def test_a_short_path_looks_from_as_far_as_it_goes_and_none_below_the_range():
    q_att = GOAL_SEED_Q.copy()
    _, back = look_along_path(way_in(q_att, np.linspace(0.07, 0.0, 15)), q_att)
    assert LOOK_ALONG_M[0] <= back < LOOK_BACK_M and back == pytest.approx(0.07, abs=1e-6)
    assert look_along_path(way_in(q_att, np.linspace(0.05, 0.0, 11)), q_att) is None


def test_no_look_off_the_axis_off_the_path_or_without_one():
    q_att = GOAL_SEED_Q.copy()
    assert look_along_path(way_in(q_att, np.linspace(0.14, 0.0, 29), across_m=0.04), q_att) is None
    path = way_in(q_att, np.linspace(0.14, 0.0, 29))
    assert look_along_path(path, q_att + 0.1) is None  # the arm is not where the path ended
    assert look_along_path(None, q_att) is None and look_along_path(path[-1:], q_att) is None
