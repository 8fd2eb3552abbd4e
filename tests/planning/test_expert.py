"""The passage expert: its paths keep their clearance, and following them reaches the seat."""

import numpy as np
import pytest

from manway.planning import passage as ps
from manway.planning.env import EnvConfig, PassageCore
from manway.planning.expert import LEG_CLEARANCE_M, PathExpert, target_path
from manway.planning.train_policy import load_settings
from manway.twin.errors import InvalidInputError

STEP = float(np.deg2rad(1.19))


@pytest.fixture(scope="module")
def passage_vias():
    """The committed policy's passage (planned by plan_passage at 50 mm, in its record)."""
    return np.array(load_settings("passage_dagger")["dagger"]["passage"]["vias_rad"])


def test_the_expert_leads_perturbed_states_back_and_stops_on_the_goal():
    a = np.linspace(np.zeros(6), np.full(6, 0.3), 40)
    b = np.linspace(np.zeros(6), np.array([0.2, -0.2, 0.1, 0.0, 0.4, 0.0]), 25)
    expert = PathExpert([a, b], STEP)
    q = np.stack([a[3] + 0.01, b[2] - 0.01])
    for _ in range(60):
        act = expert.act(q)
        assert np.all(np.abs(act) <= 1.0)
        q = q + act * STEP
    np.testing.assert_allclose(q, np.stack([a[-1], b[-1]]), atol=1e-9)  # each on its own path's end
    with pytest.raises(InvalidInputError):
        PathExpert([], STEP)


def test_a_target_path_keeps_its_clearance_and_the_expert_reaches_the_seat(passage_vias):
    scene = ps.PassageScene.nominal()
    ck0 = scene.checker(0.0)
    seeds = np.vstack([ps.goal_configuration(scene, ck0, ps.TARGET_SITE_C), ps.GOAL_SEED_Q])
    targets = ps.TARGET_SITE_C + np.array([[0.03, -0.03, 0.0], [-0.035, 0.02, 0.03]]) @ ps.region_axes()
    paths = [target_path(passage_vias, scene, ck0, p, seeds) for p in targets]
    for p, path in zip(targets, paths, strict=True):
        assert path is not None
        np.testing.assert_allclose(path[0], ps.HOME_Q, atol=1e-9)
        assert np.max(np.abs(np.diff(path, axis=0))) <= STEP + 1e-9
        assert np.linalg.norm(scene.tcp_c(path[-1])[0] - p) < 1e-6
        assert ck0.clearance(path[:-30], 0.1, include_seat=True).min() >= LEG_CLEARANCE_M - 0.002
        assert ck0.clearance(path, 0.1).min() >= LEG_CLEARANCE_M - 0.002
    cfg = EnvConfig(max_steps=300, observation="goal", success_angle_deg=ps.SUCCESS_ANGLE_DEG)
    core = PassageCore(2, cfg)
    core.reset_idx(np.arange(2), targets)
    expert = PathExpert(paths, STEP)
    done, ok = np.zeros(2, bool), np.zeros(2, bool)
    for _ in range(cfg.max_steps):
        _, term, trunc, info = core.step(expert.act(core.q), with_reward=False)
        assert not np.any(info["collided"] & ~done)
        ok |= info["success"] & ~done
        done |= term | trunc
        if done.all():
            break
    assert ok.all()


def test_a_target_beyond_reach_gets_no_path(passage_vias):
    scene = ps.PassageScene.nominal()
    far = ps.TARGET_SITE_C + np.array([0.0, 0.0, 0.6])
    assert target_path(passage_vias, scene, scene.checker(0.0), far, ps.GOAL_SEED_Q) is None
