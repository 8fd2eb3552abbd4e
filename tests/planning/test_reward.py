"""Reward terms on hand-made states: distance term, collision penalty, waypoint once."""

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.env import EnvConfig, PassageCore
from manway.planning.reward import (
    OPENING_RADIUS_M,
    ORIENT_RAMP_M,
    PLANE_X_M,
    RewardWeights,
    orientation_potential,
    passes_waypoint,
    reward,
)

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


def test_success_term_is_off_at_the_paper_weights_and_paid_when_set():
    tcp, tgt = np.zeros((2, 3)), np.array([[0.005, 0.0, 0.0], [0.3, 0.0, 0.0]])
    ok = np.array([True, False])
    t = reward(tcp, tgt, np.zeros(2, bool), np.zeros(2, bool), np.array([0, 0]), succeeded=ok)
    assert t.r4.tolist() == [1.0, 0.0] and t.total == pytest.approx([-0.01, -0.6])
    t = reward(tcp, tgt, np.zeros(2, bool), np.zeros(2, bool), np.array([0, 0]), RewardWeights(success=200.0),
               succeeded=ok)
    assert t.total == pytest.approx([200.0 - 0.01, -0.6])


def test_core_pays_the_success_term_on_the_step_that_ends_within_the_radius():
    core = PassageCore(1, EnvConfig(weights=RewardWeights(success=200.0)), seed=0)
    core.reset_idx(np.array([0]), None)
    core.target[0] = core.scene.tcp_c(core.q[:1] + 0.5 * core.cfg.max_step_rad * np.eye(6)[:1])[0]
    rew, term, _, info = core.step(0.5 * np.eye(6)[:1])
    assert info["success"].tolist() == [True] and term.tolist() == [True]
    assert info["r4"].tolist() == [1.0]
    assert rew[0] == pytest.approx(200.0 - 2 * info["distance_m"][0])


def test_orientation_potential_ramps_in_near_the_target():
    theta = np.array([0.2, 0.2, 0.2, 0.0])
    d = np.array([ORIENT_RAMP_M + 0.01, ORIENT_RAMP_M / 2, 0.0, 0.0])
    assert orientation_potential(theta, d) == pytest.approx([0.0, -0.1, -0.2, 0.0])


def test_core_pays_the_orientation_shaping_as_a_potential_difference():
    from manway.planning.env import tool_angle_rad

    w = RewardWeights(orientation=50.0)
    core = PassageCore(1, EnvConfig(weights=w), seed=0)
    goal = ps.goal_configuration(core.scene, core.checker, ps.TARGET_SITE_C)
    q0 = goal.copy()
    q0[5] -= 0.1  # the wrist turned 0.1 rad off the attach orientation, the TCP where it was
    core.reset_idx(np.array([0]), ps.TARGET_SITE_C[None] + [0.0, 0.0, 0.02])
    core.q[0] = q0
    core.pts = core.scene.points_c(core.q)
    p0, r0 = core.scene.points_and_tool_c(core.q)
    assert tool_angle_rad(r0)[0] == pytest.approx(0.1, abs=1e-6)
    a = np.zeros((1, 6))
    a[0, 5] = 1.0  # turning back towards the attach orientation
    rew, _, _, info = core.step(a)
    p1, r1 = core.scene.points_and_tool_c(core.q)
    d0, d1 = (np.linalg.norm(core.target - p[:, 2], axis=1) for p in (p0, p1))
    want = orientation_potential(tool_angle_rad(r1), d1) - orientation_potential(tool_angle_rad(r0), d0)
    assert info["r5"][0] == pytest.approx(want[0]) and want[0] > 0
    assert rew[0] == pytest.approx(50.0 * want[0] - 2 * info["distance_m"][0])
    # at the paper's weights the term is not paid
    core2 = PassageCore(1, EnvConfig(), seed=0)
    core2.reset_idx(np.array([0]), core.target.copy())
    core2.q[0] = q0
    core2.pts = core2.scene.points_c(core2.q)
    assert core2.step(a)[3]["r5"].tolist() == [0.0]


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
