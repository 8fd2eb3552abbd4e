"""OMPL baselines on the twin's collision query: windows, seeds, exact solutions, verified paths."""

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.ompl_planners import WINDOW_PAD_RAD, joint_window, plan, verify_plan
from manway.planning.trajectory import verify
from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, UnknownNameError, VerificationError

FIXED_UVW = np.array([[0.0, 0.0, 0.0], [0.03, -0.03, 0.02], [-0.03, 0.03, 0.03]])
SEEDS = (1, 0, 0)  # OMPL is seeded per run, so each solve takes the same samples (~1-3 s at load 7)


@pytest.fixture(scope="module")
def checker():
    return ps.PassageScene.nominal().checker(0.015)


def test_the_window_pads_the_span_of_start_and_goal_by_a_quarter_turn():
    start = np.array([0.0, -0.5, 2.0, 0.0, 1.0, -1.0])
    goal = np.array([1.0, 0.5, 1.0, 3.0, 1.0, 5.5])
    w = joint_window(start, goal)
    half = np.pi / 2
    assert WINDOW_PAD_RAD == pytest.approx(half)
    np.testing.assert_allclose(w[0], [-half, 1.0 + half])  # joint 1: goal above start
    np.testing.assert_allclose(w[1], [-0.5 - half, 0.5 + half])
    np.testing.assert_allclose(w[3], [-half, 3.0 + half])
    np.testing.assert_allclose(w[4], [1.0 - half, 1.0 + half])  # start = goal: the pad both ways
    lo3, hi3 = c.JOINT_LIMITS_RAD[2]
    np.testing.assert_allclose(w[2], [1.0 - half, hi3])  # clipped at joint 3's +160 deg
    np.testing.assert_allclose(w[5], [-1.0 - half, c.JOINT_LIMITS_RAD[5, 1]])  # clipped at +360 deg
    np.testing.assert_allclose(joint_window(goal, start), w)  # the order does not matter
    np.testing.assert_allclose(joint_window(start, goal, pad_rad=0.0)[:, 0], np.minimum(start, goal))


@pytest.mark.parametrize("bad", [dict(pad_rad=-0.1), dict(q_goal=np.full(6, 7.0)), dict(q_goal=np.zeros(5))])
def test_the_window_refuses_bad_input(bad):
    kw = dict(q_start=np.zeros(6), q_goal=np.ones(6)) | bad
    with pytest.raises(InvalidInputError):
        joint_window(**kw)


def test_a_fair_rrtconnect_solves_three_fixed_targets_within_its_budget(checker):
    """The windowed RRTConnect (range 0.1 rad, 15 mm margin) finds verified passages with the
    held dam to three fixed targets within its budget; the same seed gives the same raw path."""
    scene = ps.PassageScene.nominal()
    ckv = scene.checker(0.010)
    for k, (uvw, seed) in enumerate(zip(FIXED_UVW, SEEDS, strict=True)):
        target = ps.TARGET_SITE_C + uvw @ ps.region_axes()
        goal = ps.goal_configuration(scene, checker, target)
        r = plan("rrtconnect", checker, ps.HOME_Q, goal, budget_s=30.0, seed=seed)
        assert r.exact, r.status
        tr, _ = verify_plan(r, ckv)  # raises VerificationError on any collision within 10 mm
        assert np.linalg.norm(scene.tcp_c(tr.qs[-1])[0] - target) < 1e-6
        if k == 0:
            again = plan("rrtconnect", checker, ps.HOME_Q, goal, budget_s=30.0, seed=seed, simplify=False)
            np.testing.assert_array_equal(again.raw_path, r.raw_path)


def test_free_query_is_solved_exactly_and_verifies(checker):
    goal = ps.HOME_Q + np.array([0.6, 0.2, -0.3, 0.5, 0.4, -0.5])
    assert not checker.in_collision(goal)[0]
    for planner in ("rrtconnect", "prmstar"):
        r = plan(planner, checker, ps.HOME_Q, goal, budget_s=0.5, seed=0, bounds="limits", range_rad=None)
        assert r.exact, r.status
        np.testing.assert_allclose(r.path[0], ps.HOME_Q, atol=1e-9)
        np.testing.assert_allclose(r.path[-1], goal, atol=1e-9)
        assert verify(r.path, checker, margin_m=0.01).min_clearance_m > 0.01


def test_goal_in_collision_is_no_exact_solution(checker):
    scene = ps.PassageScene.nominal()
    goal = ps.goal_configuration(scene, checker, ps.TARGET_SITE_C)
    goal[0] += 0.4  # the forearm through the front wall
    assert checker.in_collision(goal)[0]
    r = plan("rrtconnect", checker, ps.HOME_Q, goal, budget_s=0.2)
    assert not r.exact and r.path is None
    with pytest.raises(VerificationError, match="no exact path"):
        verify_plan(r, checker)


def test_unknown_planner_and_bad_settings_are_refused(checker):
    with pytest.raises(UnknownNameError, match="rrtconnect"):
        plan("rrtstar", checker, ps.HOME_Q, ps.HOME_Q, 1.0)
    for kw in (dict(budget_s=0.0), dict(budget_s=1.0, bounds="box"), dict(budget_s=1.0, range_rad=-1.0),
               dict(budget_s=1.0, resolution_rad=0.5)):
        with pytest.raises(InvalidInputError):
            plan("rrtconnect", checker, ps.HOME_Q, ps.HOME_Q + 0.1, **kw)


def test_prm_star_runs_query_after_query_on_a_cpu_budget(checker):
    """PRM* grows its roadmap in a second thread: on a Python CPU-clock condition it hung on
    the second query; it runs on OMPL's wall clock instead and returns each time."""
    goal = ps.goal_configuration(ps.PassageScene.nominal(), checker, ps.TARGET_SITE_C)
    for seed in (1, 2):
        r = plan("prmstar", checker, ps.HOME_Q, goal, 0.5, seed=seed, clock="cpu", bounds="window",
                 range_rad=0.1, resolution_rad=0.01)
        assert r.planning_s < 5.0
