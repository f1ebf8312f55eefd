"""A continuous-action CartPole: CartPole-v1's physics driven by a force in [-10 N, 10 N]."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

FORCE_SCALE_NEWTONS = 10.0
"""Force applied for action +1; the action in [-1, 1] scales it linearly (CartPole-v1's force_mag)."""


class ContinuousCartPoleEnv(CartPoleEnv):
    """CartPole-v1 with a ``Box(-1, 1, (1,))`` action: force = 10 N * clip(action, -1, 1).

    Same masses, pole length, 0.02 s Euler step, termination (|x| > 2.4, |theta| > 12 degrees), +1 reward per
    step and 500-step limit as CartPole-v1; only the action is continuous, so the discrete env's bang-bang
    control is the extreme case a = +-1.
    """

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__(render_mode=render_mode)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        assert self.state is not None, "Call reset before using step method."
        force = FORCE_SCALE_NEWTONS * float(
            np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1, 1)
        )
        x, x_dot, theta, theta_dot = self.state
        cos_theta, sin_theta = np.cos(theta), np.sin(theta)
        temp = (force + self.polemass_length * theta_dot**2 * sin_theta) / self.total_mass
        theta_acc = (self.gravity * sin_theta - cos_theta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * cos_theta**2 / self.total_mass)
        )
        x_acc = temp - self.polemass_length * theta_acc * cos_theta / self.total_mass
        # Explicit Euler, as CartPole-v1's default kinematics integrator.
        x, x_dot = x + self.tau * x_dot, x_dot + self.tau * x_acc
        theta, theta_dot = theta + self.tau * theta_dot, theta_dot + self.tau * theta_acc
        self.state = np.array((x, x_dot, theta, theta_dot), dtype=np.float64)
        terminated = bool(abs(x) > self.x_threshold or abs(theta) > self.theta_threshold_radians)
        if self.render_mode == "human":
            self.render()  # type: ignore[no-untyped-call]  # gymnasium leaves CartPoleEnv.render unannotated
        return np.array(self.state, dtype=np.float32), 1.0, terminated, False, {}
