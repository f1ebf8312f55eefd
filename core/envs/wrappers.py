"""Environment wrappers: the delayed-reward setting of the paper's Sec. 4.3 (LIRPG's protocol)."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np


class DelayedReward(gym.Wrapper[np.ndarray, Any, np.ndarray, Any]):
    """Accumulate the reward over ``delay`` steps and release the sum every ``delay``-th step or at episode end.

    Every other step returns 0. ``info["true_reward"]`` always carries the undelayed reward of the step, so
    the true episode return can be reported (docs/method.md §10).
    """

    def __init__(self, env: gym.Env[np.ndarray, Any], delay: int) -> None:
        if delay < 1:
            raise ValueError(f"delay must be >= 1, got {delay}")
        super().__init__(env)
        self.delay = delay
        self._pending = 0.0
        self._steps = 0

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        self._pending = 0.0
        self._steps = 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        true_reward = float(reward)
        self._pending += true_reward
        self._steps += 1
        released = 0.0
        if self._steps % self.delay == 0 or terminated or truncated:
            released, self._pending = self._pending, 0.0
        info = {**info, "true_reward": true_reward}
        return obs, released, terminated, truncated, info
