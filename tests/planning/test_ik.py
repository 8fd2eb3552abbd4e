"""Closed-form IK of the M1013 against the twin's forward kinematics and its MuJoCo model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from manway.planning.ik import (
    ELBOW_BIT,
    SHOULDER_BIT,
    WRIST_BIT,
    ik_branches,
    joint_variants,
    nearest_ik,
    solve_ik,
    solve_ik_pose,
    variant_count,
)
from manway.twin import constants as c
from manway.twin.errors import InvalidInputError, PlanningError
from manway.twin.kinematics import link_transforms, tcp_pose


def _pose_errors(q: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    got = tcp_pose(q)
    dp = np.linalg.norm(got[:, :3, 3] - targets[:, :3, 3], axis=1)
    cos = (np.einsum("nij,nij->n", got[:, :3, :3], targets[:, :3, :3]) - 1) / 2
    return dp, np.arccos(np.clip(cos, -1, 1))


def test_round_trip_1000_random_poses_finds_every_branch(rng):
    lo, hi = c.JOINT_LIMITS_RAD[:, 0], c.JOINT_LIMITS_RAD[:, 1]
    q_gen = rng.uniform(lo, hi, (1000, 6))
    targets = tcp_pose(q_gen)
    sols = solve_ik(targets)
    # every returned solution reproduces its pose and respects the limits
    dp, dr = _pose_errors(sols.q, targets[sols.pose_index])
    assert dp.max() < 1e-6 and dr.max() < 1e-6
    assert np.all(sols.q >= lo - 1e-9) and np.all(sols.q <= hi + 1e-9)
    for i in range(1000):
        qi = sols.for_pose(i)
        # the configuration that generated the pose is among the solutions
        assert np.abs(qi - q_gen[i]).max(axis=1).min() < 1e-6
        # all 8 geometric branches, each with its 2^5 = 32 joint variants
        assert set(sols.branch[sols.pose_index == i]) == set(range(8))
        assert len(qi) == 256
    # the 8 branches of a pose are geometrically different arms (elbow / wrist frames)
    q8, valid = ik_branches(targets[:50])
    assert valid.all()
    frames = link_transforms(q8.reshape(-1, 6)).reshape(50, 8, 6, 4, 4)
    elbow = frames[:, :, 2, :3, 3]
    for b in range(8):
        other = b ^ SHOULDER_BIT
        assert np.all(np.linalg.norm(elbow[:, b] - elbow[:, other], axis=1) > 1e-3)
    wrist_z5 = frames[:, :, 4, :3, 2]
    flip = np.einsum("nbi,nbi->nb", wrist_z5, wrist_z5[:, [b ^ WRIST_BIT for b in range(8)]])
    assert np.all(flip < 0)  # the wrist flip turns axis 5 over
    assert np.all(np.sign(q8[:, :, 2]) == np.where(np.arange(8) & ELBOW_BIT, -1, 1))


def test_unreachable_poses_give_no_solution(rng):
    far = np.eye(4)
    far[:3, 3] = [1.6, 0.3, 0.4]  # beyond a2 + d4 + d6 + tool from the shoulder
    assert len(solve_ik(far)) == 0
    with pytest.raises(PlanningError, match="out of reach"):
        nearest_ik(far, np.zeros(6))
    # poses that need |q3| > 160 deg (the wrist folded onto the shoulder) are refused
    q = rng.uniform(-np.pi, np.pi, (200, 6))
    q[:, 2] = rng.uniform(np.deg2rad(162), np.deg2rad(179), 200) * rng.choice([-1, 1], 200)
    sols = solve_ik(tcp_pose(q))
    assert len(sols) == 0
    # a pose reachable only with joint 3 inside its limits keeps the in-limit branches
    q_ok = np.deg2rad([10, -20, 100, 30, 40, 50.0])
    assert len(solve_ik_pose(tcp_pose(q_ok)[0])) == 256


def test_solutions_sorted_and_nearest(rng):
    q_gen = np.deg2rad([30, -40, 110, 20, 60, -10.0])
    target = tcp_pose(q_gen)[0]
    sols = solve_ik_pose(target, q_ref=q_gen + 0.01)
    assert np.allclose(sols[0], q_gen, atol=1e-9)
    d = np.abs(sols - q_gen).max(axis=1)
    assert np.all(np.diff(d) >= -1e-12)
    assert np.allclose(nearest_ik(target, q_gen), q_gen, atol=1e-9)


def test_variants_and_counts():
    q = np.array([[0.5, -0.5, 1.0, 0.0, 1.0, 3.0]])
    v, src = joint_variants(q)
    # joint 4 = 0 has three variants (-2pi, 0, 2pi); joints 1, 2, 5, 6 two; joint 3 one
    assert len(v) == 3 * 2**4 == variant_count(q)[0]
    assert np.all(src == 0)
    turns = (v - q) / (2 * np.pi)
    assert np.allclose(turns, np.round(turns), atol=1e-12)
    assert len(np.unique(np.round(v, 9), axis=0)) == len(v)


def test_ik_matches_the_mujoco_model(twin):
    """A solution puts the MJCF's tcp site (not just the DH model) on the target."""
    q_gen = np.deg2rad([15, -30, 95, 10, 50, 20.0])
    target = tcp_pose(q_gen)[0]
    t_world = twin.arm_base_transform()
    for q in solve_ik(target, variants=False).q:
        twin.data.qpos[twin.ids.arm_qpos] = q
        mujoco.mj_kinematics(twin.model, twin.data)
        pos, quat = twin.tcp_pose()
        want = t_world @ target
        assert np.linalg.norm(pos - want[:3, 3]) < 1e-6
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        assert np.abs(rot.reshape(3, 3) - want[:3, :3]).max() < 1e-6


def test_bad_input_is_refused():
    with pytest.raises(InvalidInputError, match="4x4"):
        solve_ik(np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InvalidInputError, match="rotation"):
        solve_ik(bad)
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(InvalidInputError, match="finite"):
        solve_ik(nan)
