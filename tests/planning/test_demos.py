"""Demonstration paths and the tracking expert (planning/demos.py)."""

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.demos import TrackingExpert, densify, optimise_path, path_frames
from manway.twin.errors import InvalidInputError

STEP = float(np.deg2rad(1.19))


def test_densify_keeps_the_vias_and_the_step_limit():
    vias = np.array([np.zeros(6), np.full(6, 0.1), np.array([0.1, 0.1, 0.1, 0.5, 0.1, 0.1])])
    pts = densify(vias, STEP)
    assert np.allclose(pts[0], vias[0]) and np.allclose(pts[-1], vias[-1])
    assert np.any(np.all(np.isclose(pts, vias[1]), axis=1))
    assert np.max(np.abs(np.diff(pts, axis=0))) <= STEP + 1e-12
    assert path_frames(vias, STEP) == pytest.approx((0.1 + 0.4) / STEP)
    assert len(pts) - 1 == pytest.approx(np.ceil(0.1 / STEP) + np.ceil(0.4 / STEP))


def test_optimiser_clears_the_rim_the_straight_line_hits():
    """Home -> the attach pose in a straight joint line drives the held dam into the rim;
    a short search already finds a path with far more clearance, within the frame budget."""
    scene = ps.PassageScene.nominal()
    ck = scene.checker(0.0, holding=True)
    q_goal = ps.goal_configuration(scene, ck, ps.TARGET_SITE_C)
    straight = ck.clearance(densify(np.vstack([ps.HOME_Q, q_goal]), 0.03), 0.1).min()
    assert straight < -0.05  # penetrates by more than 5 cm
    demo = optimise_path(ck, ps.HOME_Q, q_goal, generations=12, clearance_m=0.025, seed=0)
    assert demo.min_clearance_m > straight + 0.04
    assert np.allclose(demo.vias[0], ps.HOME_Q) and np.allclose(demo.vias[-1], q_goal)
    with pytest.raises(InvalidInputError):
        optimise_path(ck, ps.HOME_Q, q_goal, n_vias=0)


def test_tracking_expert_leads_a_perturbed_state_back_to_the_path():
    path = densify(np.array([np.zeros(6), np.full(6, 0.5)]), STEP)
    expert = TrackingExpert([path], STEP)
    q = path[5] + np.array([0.01, -0.01, 0, 0, 0, 0])
    for _ in range(len(path) + 5):
        q = q + expert.act(q[None])[0] * STEP
    assert np.max(np.abs(q - path[-1])) < 1e-9  # ends on the last point, the offset removed
    a = expert.act(np.full((1, 6), 0.5))
    assert np.all(np.abs(a) <= 1.0)
