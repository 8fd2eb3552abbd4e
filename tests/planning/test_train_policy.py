"""Training settings from the command line (planning/train_policy.py)."""

import argparse

import pytest

from manway.planning.train_policy import FINETUNE, FINETUNE_SUCCESS_WEIGHT, TrainConfig, config_from_args
from manway.twin.errors import InvalidInputError


def _args(**kw) -> argparse.Namespace:
    base = dict(no_waypoint=False, demos=False, finetune=False, charge_remaining=False, success_bonus=None,
                minutes=None, steps=None, lr=None, seed=None, resume=None)
    return argparse.Namespace(**{**base, **kw})


def test_default_is_the_papers_table_1_and_reward():
    cfg = config_from_args(_args())
    assert (cfg.num_envs, cfg.n_steps, cfg.n_epochs, cfg.learning_rate, cfg.gae_lambda) == (512, 32, 8, 1e-3, 0.85)
    w = cfg.env.weights
    assert (w.distance, w.collision, w.waypoint, w.success, w.collision_charges_remaining) == (2, 80, 100, 0, False)
    assert cfg.env.max_steps == 200 and cfg.demos is None


def test_finetune_settings_apply_with_demos_and_with_resume():
    for cfg in (config_from_args(_args(demos=True)), config_from_args(_args(finetune=True, resume="clone"))):
        for k, v in FINETUNE.items():
            assert getattr(cfg, k) == v, k
        assert cfg.env.weights.success == FINETUNE_SUCCESS_WEIGHT and cfg.env.weights.collision_charges_remaining
        assert cfg.env.max_steps == 300
    assert config_from_args(_args(demos=True)).demos is not None
    assert config_from_args(_args(finetune=True, resume="clone")).demos is None  # no second cloning


def test_finetune_without_a_policy_to_start_from_is_refused():
    with pytest.raises(InvalidInputError, match="--resume"):
        config_from_args(_args(finetune=True))


def test_explicit_settings_override_the_preset():
    cfg = config_from_args(_args(finetune=True, resume="clone", lr=3e-6, success_bonus=0.0))
    assert cfg.learning_rate == 3e-6 and cfg.env.weights.success == 0.0


def test_a_non_positive_action_noise_is_refused_before_anything_runs():
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(InvalidInputError, match="action_noise"):
            TrainConfig(action_noise=bad)
    assert TrainConfig(action_noise=0.03).action_noise == 0.03
