"""The batched passage environment behind the stable-baselines3 ``VecEnv`` interface.

One :meth:`step_wait` steps every copy with numpy through the shared
:class:`planning.env.PassageCore`, so its semantics are those of :class:`ManwayEnv`;
finished copies restart at once (their last observation in
``infos[i]["terminal_observation"]``, a time-limit end flagged ``TimeLimit.truncated``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from manway.planning.env import EnvConfig, ManwayEnv, PassageCore, action_space, observation_space


class ManwayVecEnv(VecEnv):
    """``num_envs`` copies of the passage MDP; targets drawn from the region per episode."""

    def __init__(self, num_envs: int = 512, config: EnvConfig | None = None, seed: int | None = None):
        config = EnvConfig() if config is None else config
        self.config = config
        self.render_mode = None
        self.core = PassageCore(num_envs, config, seed)
        super().__init__(num_envs, observation_space(config), action_space())
        self._actions: np.ndarray | None = None
        self.episode_returns = np.zeros(num_envs)
        self._pending_targets: np.ndarray | None = None

    # --- VecEnv ---------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        seed = self._seeds[0] if any(s is not None for s in self._seeds) else None
        if seed is not None:
            self.core.seed(seed)
        self._reset_seeds()
        targets, self._pending_targets = self._pending_targets, None
        self.core.reset_idx(np.arange(self.num_envs), targets)
        self.episode_returns[:] = 0.0
        return self.core.observe()

    def set_targets(self, targets: np.ndarray) -> None:
        """Targets (num_envs, 3) [m] in C for the next :meth:`reset` (evaluation, tests)."""
        self._pending_targets = np.asarray(targets, float).reshape(self.num_envs, 3)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        rew, term, trunc, info = self.core.step(self._actions)
        self.episode_returns += rew
        done = term | trunc
        obs = self.core.observe()
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        idx = np.flatnonzero(done)
        if idx.size:
            for i in idx:
                infos[i] = {"terminal_observation": obs[i].copy(), "TimeLimit.truncated": bool(trunc[i]),
                            "success": bool(info["success"][i]), "collided": bool(info["collided"][i]),
                            "passed": bool(info["passed"][i]), "distance_m": float(info["distance_m"][i]),
                            "episode": {"r": float(self.episode_returns[i]), "l": int(self.core.t[i])}}
            self.episode_returns[idx] = 0.0
            self.core.reset_idx(idx)
            obs[idx] = self.core.observe()[idx]
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self, attr_name)] * len(self._idx(indices))

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._idx(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._idx(indices))

    def _idx(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)


__all__ = ["ManwayVecEnv", "ManwayEnv", "EnvConfig"]
