"""Running mean and variance (Chan et al.'s parallel update), as gymnasium's normalisation wrappers keep them."""

from __future__ import annotations

import numpy as np


class RunningMeanStd:
    """Mean and variance of a stream of arrays of shape ``shape``, updated batch by batch."""

    def __init__(self, shape: tuple[int, ...] = (), epsilon: float = 1e-4) -> None:
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = epsilon

    def update(self, batch: np.ndarray) -> None:
        """Fold a batch ``[B, *shape]`` into the statistics."""
        batch_count = batch.shape[0]
        if batch_count == 1:  # the one-env case, every step: skip numpy's reductions
            batch_mean, batch_var = batch[0], 0.0
        else:
            batch_mean, batch_var = batch.mean(axis=0), batch.var(axis=0)
        delta = batch_mean - self.mean
        total = self.count + batch_count
        self.mean = self.mean + delta * batch_count / total
        m2 = (
            self.var * self.count
            + batch_var * batch_count
            + delta**2 * self.count * batch_count / total
        )
        self.var = m2 / total
        self.count = total

    def state_dict(self) -> dict[str, np.ndarray | float]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load_state_dict(self, state: dict[str, np.ndarray | float]) -> None:
        self.mean = np.asarray(state["mean"], dtype=np.float64).copy()
        self.var = np.asarray(state["var"], dtype=np.float64).copy()
        self.count = float(state["count"])


class ObservationNormalizer:
    """(obs - mean) / sqrt(var + eps), clipped; a no-op when disabled."""

    def __init__(self, obs_dim: int, *, enabled: bool, clip: float, epsilon: float = 1e-8) -> None:
        self.enabled = enabled
        self.clip = clip
        self.epsilon = epsilon
        self.stats = RunningMeanStd((obs_dim,))

    def update(self, obs: np.ndarray) -> None:
        if self.enabled:
            self.stats.update(obs.astype(np.float64, copy=False))

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``[B, D]`` raw observations to the float32 inputs the networks see."""
        if not self.enabled:
            return obs.astype(np.float32, copy=False)
        scaled = (obs - self.stats.mean) / np.sqrt(self.stats.var + self.epsilon)
        clipped: np.ndarray = np.clip(scaled, -self.clip, self.clip).astype(np.float32)
        return clipped


class ReturnScaler:
    """Scale rewards by the running std of their discounted return (gymnasium's NormalizeReward).

    The statistics are updated per step exactly as the wrapper does; the whole rollout is then divided by the
    one scale reached at its end (a constant, so a differentiable shaped reward keeps its graph).
    """

    def __init__(
        self, num_envs: int, *, enabled: bool, gamma: float, epsilon: float = 1e-8
    ) -> None:
        self.enabled = enabled
        self.gamma = gamma
        self.epsilon = epsilon
        self.stats = RunningMeanStd(())
        self.discounted = np.zeros(num_envs, dtype=np.float64)

    def observe(self, rewards: np.ndarray, episode_ended: np.ndarray) -> float:
        """Fold a rollout's rewards ``[T, N]`` into the statistics; returns the scale 1/std to apply."""
        if not self.enabled:
            return 1.0
        returns = np.empty_like(rewards, dtype=np.float64)
        for t in range(rewards.shape[0]):
            self.discounted = self.discounted * self.gamma + rewards[t]
            returns[t] = self.discounted
            self.discounted = np.where(episode_ended[t], 0.0, self.discounted)
        # Chan's batch update is exact, so one update with every step's return equals per-step updates.
        self.stats.update(returns.reshape(-1))
        return float(1.0 / np.sqrt(self.stats.var + self.epsilon))

    def state_dict(self) -> dict[str, np.ndarray | float]:
        """The running statistics (the per-env discounted sums belong to episodes a resumed run restarts)."""
        return self.stats.state_dict()

    def load_state_dict(self, state: dict[str, np.ndarray | float]) -> None:
        self.stats.load_state_dict(state)
        self.discounted = np.zeros_like(self.discounted)
