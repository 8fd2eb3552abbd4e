"""OMPL baselines on the twin's collision query: exact solutions only, verified paths."""

import numpy as np
import pytest

from planning import passage as ps
from planning.ompl_planners import plan
from planning.trajectory import verify
from twin.errors import UnknownNameError


@pytest.fixture(scope="module")
def checker():
    return ps.PassageScene.nominal().checker(0.015)


@pytest.mark.parametrize("planner", ["rrtconnect", "prmstar"])
def test_free_query_is_solved_exactly_and_verifies(planner, checker):
    goal = ps.HOME_Q + np.array([0.6, 0.2, -0.3, 0.5, 0.4, -0.5])
    assert not checker.in_collision(goal)[0]
    r = plan(planner, checker, ps.HOME_Q, goal, budget_s=0.5, seed=0, resolution_rad=0.02)
    assert r.exact, r.status
    np.testing.assert_allclose(r.path[0], ps.HOME_Q, atol=1e-9)
    np.testing.assert_allclose(r.path[-1], goal, atol=1e-9)
    tr = verify(r.path, checker, margin_m=0.01)
    assert tr.min_clearance_m > 0.01


def test_goal_in_collision_is_no_exact_solution(checker):
    scene = ps.PassageScene.nominal()
    goal = ps.goal_configuration(scene, checker, ps.TARGET_SITE_C)
    goal[0] += 0.4  # the forearm through the front wall
    assert checker.in_collision(goal)[0]
    r = plan("rrtconnect", checker, ps.HOME_Q, goal, budget_s=0.2)
    assert not r.exact and r.path is None


def test_unknown_planner_names_the_valid_ones(checker):
    with pytest.raises(UnknownNameError, match="rrtconnect"):
        plan("rrtstar", checker, ps.HOME_Q, ps.HOME_Q, 1.0)
