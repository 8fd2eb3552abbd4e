"""Reward terms on hand-made states: distance term, collision penalty, waypoint once."""

import numpy as np
import pytest

from planning import passage as ps
from planning.env import EnvConfig, PassageCore
from planning.reward import OPENING_RADIUS_M, PLANE_X_M, RewardWeights, passes_waypoint, reward

W = np.array([PLANE_X_M, 0.0, 1.15])


def test_passes_waypoint_inside_opening_inwards_only():
    p0 = np.array([W + [-0.02, 0.05, 0.0], W + [-0.02, OPENING_RADIUS_M + 0.01, 0.0],
                   W + [0.02, 0.0, 0.0], W + [-0.05, 0.0, 0.0], W + [-0.01, 0.0, 0.0]])
    p1 = np.array([W + [0.02, 0.05, 0.0], W + [0.02, OPENING_RADIUS_M + 0.01, 0.0],
                   W + [-0.02, 0.0, 0.0], W + [-0.01, 0.0, 0.0], W + [0.0, 0.0, 0.0]])
    # inside & inwards; outside the rim; outwards; not reaching the plane; landing on it
    assert passes_waypoint(p0, p1).tolist() == [True, False, False, False, True]


def test_distance_and_collision_terms():
    tcp = np.array([[0.0, 0.0, 1.0], [0.3, 0.1, 0.9]])
    tgt = np.array([[0.3, 0.4, 1.0], [0.3, 0.1, 0.9]])
    col = np.array([False, True])
    t = reward(tcp, tgt, col, np.zeros(2, bool), np.array([150, 150]))
    assert t.r1 == pytest.approx([-0.5, 0.0])
    assert t.r2.tolist() == [0.0, -1.0]
    assert t.total == pytest.approx([-1.0, -80.0])
    # the project's option: a collision also costs the distance term of the remaining steps
    tgt2 = tgt + [0.0, 0.0, 0.1]
    w = RewardWeights(collision_charges_remaining=True)
    t2 = reward(tcp, tgt2, col, np.zeros(2, bool), np.array([150, 150]), w)
    d = np.linalg.norm(tgt2 - tcp, axis=1)
    assert t2.total == pytest.approx([-2 * d[0], -2 * d[1] - 80 - 2 * d[1] * 150])


def test_waypoint_term_and_ablation():
    tcp, tgt = np.zeros((1, 3)), np.zeros((1, 3))
    t = reward(tcp, tgt, np.array([False]), np.array([True]), np.array([0]))
    assert t.r3.tolist() == [1.0] and t.total.tolist() == [100.0]
    t = reward(tcp, tgt, np.array([False]), np.array([True]), np.array([0]), use_waypoint=False)
    assert t.r3.tolist() == [0.0] and t.total.tolist() == [0.0]


def _core_before_plane() -> tuple[PassageCore, np.ndarray]:
    """A core whose TCP sits just before the man-way plane, and the action that crosses it."""
    core = PassageCore(1, EnvConfig(), seed=0)
    core.reset_idx(np.array([0]), ps.TARGET_SITE_C[None])
    goal = ps.goal_configuration(core.scene, core.checker, ps.TARGET_SITE_C)
    # walk home -> goal in joint space to the last frame before the TCP crosses the plane
    qs = ps.HOME_Q + np.linspace(0, 1, 400)[:, None] * (goal - ps.HOME_Q)
    x = core.scene.tcp_c(qs)[:, 0]
    k = int(np.argmax(x >= PLANE_X_M)) - 1
    dq = qs[k + 1] - qs[k]
    a = dq / core.cfg.max_step_rad
    assert np.max(np.abs(a)) <= 1.0
    core.q[0] = qs[k]
    core.pts = core.scene.points_c(core.q)
    return core, a


def test_core_pays_the_waypoint_once():
    core, a = _core_before_plane()
    rew, term, trunc, info = core.step(a[None])
    if info["collided"][0]:  # the straight joint path may touch the rim; then only r2 counts
        pytest.skip("joint-space straight line collides at the rim")
    assert info["r3"].tolist() == [1.0]
    d = info["distance_m"][0]
    assert rew[0] == pytest.approx(100.0 - 2 * d)
    assert core.passed[0]
    # step back out and in again: no second waypoint reward
    core.step(-a[None])
    rew, term, trunc, info = core.step(a[None])
    assert info["r3"].tolist() == [0.0]
    assert rew[0] == pytest.approx(-2 * info["distance_m"][0])


def test_core_collision_penalty_and_termination():
    core = PassageCore(1, EnvConfig(), seed=0)
    core.reset_idx(np.array([0]), ps.TARGET_SITE_C[None])
    a = np.array([[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]])  # shoulder forward until the arm hits something
    for _ in range(400):
        rew, term, trunc, info = core.step(a)
        if term[0]:
            break
    assert info["collided"][0] and term[0] and not trunc[0]
    assert rew[0] == pytest.approx(-80.0 - 2 * info["distance_m"][0])
    assert core.checker.in_collision(core.q)[0]
