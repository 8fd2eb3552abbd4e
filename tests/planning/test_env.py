"""The passage MDP: Gymnasium contract, batched and plain environments agree step for step."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from manway.planning import passage as ps
from manway.planning.env import OBS_DIM, EnvConfig, ManwayEnv
from manway.planning.vec_env import ManwayVecEnv
from manway.twin.errors import InvalidInputError


def test_check_env_passes():
    check_env(ManwayEnv(), skip_render_check=True)


def test_observation_layout():
    env = ManwayEnv()
    obs, _ = env.reset(options={"target": ps.TARGET_SITE_C})
    assert obs.shape == (OBS_DIM,)
    assert obs[0] == 0.0
    np.testing.assert_allclose(obs[1:7], ps.HOME_Q, atol=1e-6)
    np.testing.assert_allclose(obs[13:16], env.core.scene.tcp_c(ps.HOME_Q)[0], atol=1e-6)
    np.testing.assert_allclose(obs[16:19], ps.TARGET_SITE_C, atol=1e-6)
    assert obs[19] == 0.0 and obs[24] < 0  # waypoint not passed; TCP in front of the plane
    np.testing.assert_allclose(obs[26:29], [0.05, 0.0, 1.15], atol=1e-6)
    obs, r, term, trunc, info = env.step(np.full(6, 0.5, np.float32))
    np.testing.assert_allclose(obs[1:7], ps.HOME_Q + 0.5 * np.deg2rad(1.19), atol=1e-6)
    np.testing.assert_allclose(obs[7:13], 0.5, atol=1e-6)


def test_action_outside_the_box_raises():
    env = ManwayEnv()
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match="within"):
        env.step(np.full(6, 1.5))


def test_targets_lie_in_the_region_and_are_reachable():
    rng = np.random.default_rng(3)
    t = ps.sample_targets(rng, 500)
    uvw = (t - ps.TARGET_SITE_C) @ ps.region_axes().T
    assert np.all(np.abs(uvw[:, :2]) <= ps.REGION_UV_M + 1e-12)
    assert np.all((uvw[:, 2] >= 0) & (uvw[:, 2] <= ps.REGION_W_M[1] + 1e-12))
    scene = ps.PassageScene.nominal()
    ck = scene.checker(0.015)
    for p in t[:10]:
        q = ps.goal_configuration(scene, ck, p)
        assert np.linalg.norm(scene.tcp_c(q)[0] - p) < 1e-6


def test_vec_and_plain_envs_agree_step_for_step():
    n, cfg = 4, EnvConfig()
    vec = ManwayVecEnv(n, cfg, seed=11)
    rng = np.random.default_rng(5)
    targets = ps.sample_targets(rng, n)
    vec.set_targets(targets)
    vobs = vec.reset()
    plain = [ManwayEnv(cfg) for _ in range(n)]
    pobs = np.array([e.reset(options={"target": targets[i]})[0] for i, e in enumerate(plain)])
    np.testing.assert_array_equal(vobs, pobs)
    ends = {"collided": 0, "truncated": 0}
    for _ in range(230):
        a = rng.uniform(-1, 1, (n, 6)).astype(np.float32)
        a[0] = [0, 1, 0, 0, 0, 0]  # copy 0 drives into a collision, again and again
        vobs, vrew, vdone, vinfo = vec.step(a)
        for i, e in enumerate(plain):
            o, r, term, trunc, info = e.step(a[i])
            assert vrew[i] == pytest.approx(r, abs=1e-4)
            assert vdone[i] == (term or trunc)
            if term or trunc:
                np.testing.assert_allclose(vinfo[i]["terminal_observation"], o, atol=1e-6)
                assert vinfo[i]["TimeLimit.truncated"] == trunc
                ends["collided" if info["collided"] else "truncated"] += 1
                o, _ = e.reset(options={"target": vec.core.target[i]})
            np.testing.assert_allclose(vobs[i], o, atol=1e-6)
    assert ends["collided"] >= 2 and ends["truncated"] >= 1


def test_scene_moves_with_the_compartment():
    from manway.twin.transforms import planar

    rng = np.random.default_rng(9)
    q = ps.HOME_Q + rng.uniform(-1.2, 1.2, (200, 6))
    a, b = ps.PassageScene.nominal(), ps.PassageScene.at(planar(2.45, -0.2, 0.15))
    np.testing.assert_allclose(a.tcp_c(q), b.tcp_c(q), atol=1e-12)  # the policy's view is in C
    cols = a.checker(0.015).in_collision(q)
    assert 0 < cols.sum() < len(q)
    np.testing.assert_array_equal(cols, b.checker(0.015).in_collision(q))


def test_a_start_pool_replaces_home_for_its_share_of_episodes():
    from manway.planning.env import PassageCore, record_states

    core = PassageCore(64, EnvConfig(max_steps=40), seed=3)
    rng = np.random.default_rng(0)
    pool = record_states(lambda obs: np.full((len(obs), 6), 0.5), core, ps.sample_targets(rng, 64), 0.1, rng, every=8)
    assert 64 < len(pool["q"]) <= 64 * 5 and set(np.unique(pool["t"])) <= {0, 8, 16, 24, 32}
    assert np.sum(pool["t"] == 0) == 64 and np.sum(pool["t"] == 32) < 64  # ended episodes stop recording
    core.set_start_pool(pool, p=1.0)
    core.reset_idx(np.arange(64))
    assert not np.allclose(core.q, ps.HOME_Q)  # most starts are mid-episode states
    k = np.flatnonzero(np.any(np.abs(core.q - ps.HOME_Q) > 1e-9, axis=1))[0]
    j = np.flatnonzero(np.all(np.isclose(pool["q"], core.q[k]), axis=1))[0]
    assert core.t[k] == pool["t"][j] and np.allclose(core.target[k], pool["target"][j])
    core.reset_idx(np.arange(64), ps.sample_targets(rng, 64))  # given targets: always from home
    assert np.allclose(core.q, ps.HOME_Q) and np.all(core.t == 0)
    core.set_start_pool(pool, p=0.0)
    core.reset_idx(np.arange(64))
    assert np.allclose(core.q, ps.HOME_Q)
    with pytest.raises(InvalidInputError, match="one non-zero length"):
        core.set_start_pool({**pool, "t": pool["t"][:3]})


def test_the_goal_observation_reads_zero_error_on_the_attach_pose():
    """At the goal configuration of a target 20 mm off the site along u: no position or
    orientation error, the target's offset in the seat frame x 10, the buffer as in Eq. 15."""
    from manway.planning.env import GOAL_OBS_DIM, PassageCore

    cfg = EnvConfig(observation="goal", success_angle_deg=3.0)
    core = PassageCore(1, cfg)
    target = ps.TARGET_SITE_C + np.array([0.02, 0.0, 0.0]) @ ps.region_axes()
    q = ps.goal_configuration(core.scene, core.checker, target)
    core.reset_idx(np.array([0]), target[None])
    core.q[0] = q
    core.pts, core.rot = core.scene.points_and_tool_c(core.q)
    obs = core.observe()[0]
    assert obs.shape == (GOAL_OBS_DIM,)
    np.testing.assert_allclose(obs[0:6], q, atol=1e-6)
    np.testing.assert_allclose(obs[15:18], [0.2, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(obs[18:27], 0.0, atol=1e-6)  # position and orientation error
    assert obs[27] == pytest.approx(1.0)
    assert obs[36] > 0 > obs[32]  # the TCP beyond the man-way plane, the elbow before it
    # 20 mm short along the seat normal: the error points out of the seat, the fine copy scaled
    core.reset_idx(np.array([0]), (target - 0.02 * ps.SEAT_NORMAL_C)[None])
    core.q[0] = q
    core.pts, core.rot = core.scene.points_and_tool_c(core.q)
    obs = core.observe()[0]
    np.testing.assert_allclose(obs[18:21], [0.0, 0.0, -0.02], atol=1e-6)
    np.testing.assert_allclose(obs[21:24], [0.0, 0.0, -0.4], atol=1e-5)


def test_success_can_demand_the_orientation_too():
    from manway.planning.env import PassageCore

    core = PassageCore(2, EnvConfig(success_angle_deg=3.0))
    q = ps.goal_configuration(core.scene, core.checker, ps.TARGET_SITE_C)
    turned = q.copy()
    turned[5] += np.deg2rad(5.0)  # the last joint turns the tool about its own axis: TCP stays
    pts, rot = core.scene.points_and_tool_c(np.stack([q, turned]))
    dist = np.linalg.norm(pts[:, 2] - ps.TARGET_SITE_C, axis=1)
    assert np.all(dist < 1e-6)
    assert core.succeeded(dist, rot).tolist() == [True, False]
    assert PassageCore(2, EnvConfig()).succeeded(dist, rot).tolist() == [True, True]  # the paper's test


def test_the_ablation_options_change_the_query_and_the_targets():
    from manway.planning.env import PassageCore

    core = PassageCore(64, EnvConfig(holding=False, margin_m=0.0, target_set="paper5"), seed=2)
    assert not core.checker.holding and core.checker.margin_m == 0.0
    core.reset_idx(np.arange(64))
    fixed = ps.fixed_targets()
    assert all(np.min(np.linalg.norm(fixed - t, axis=1)) < 1e-12 for t in core.target)
    assert len({tuple(t) for t in core.target}) == 5
    for bad in (dict(observation="absolute"), dict(target_set="paper"), dict(success_angle_deg=0.0)):
        with pytest.raises(InvalidInputError):
            EnvConfig(**bad)
