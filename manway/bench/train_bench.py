"""``manway bench train``: frames per second of the batched passage env alone and under PPO.

The environment alone is stepped with uniformly random actions (all 512 copies per call,
resets included); PPO is timed on a short :func:`stable_baselines3.PPO.learn` at the
Table 1 settings (collection + 8 epochs of 8 mini-batches), one torch thread.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def bench_train(args) -> dict:
    import torch

    from manway.planning.train_policy import TrainConfig, _make_model
    from manway.planning.vec_env import ManwayVecEnv

    torch.set_num_threads(1)
    cfg = TrainConfig()
    venv = ManwayVecEnv(cfg.num_envs, seed=int(getattr(args, "seed", 0) or 0))
    venv.reset()
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (50, cfg.num_envs, 6)).astype(np.float32)
    venv.step(acts[0])
    t0 = time.perf_counter()
    for a in acts:
        venv.step(a)
    env_sps = len(acts) * cfg.num_envs / (time.perf_counter() - t0)
    print(f"env alone: {env_sps:.0f} frames/s", file=sys.stderr)
    model = _make_model(cfg, venv)
    frames = 2 * cfg.num_envs * cfg.n_steps
    t0 = time.perf_counter()
    model.learn(total_timesteps=frames)
    ppo_sps = model.num_timesteps / (time.perf_counter() - t0)
    print(f"PPO: {ppo_sps:.0f} frames/s", file=sys.stderr)
    return {"env_steps_per_s": round(env_sps, 1), "ppo_steps_per_s": round(ppo_sps, 1),
            "num_envs": cfg.num_envs}
