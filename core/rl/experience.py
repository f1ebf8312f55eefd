"""Stepping environments and collecting on-policy batches.

``LockstepEnvs`` steps a list of envs synchronously and resets an env on the same step its episode ends, keeping
the real final observation (so truncated episodes can bootstrap from it). The stack notes measured gymnasium's
``SyncVectorEnv`` as no faster than one env here and ``AsyncVectorEnv`` as slower on 2 cores, so envs are
stepped in-process; gymnasium 1.x's vector envs also reset on the step *after* an episode ends, which this class
avoids by construction.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from core.events import Episode
from core.rl.networks import NumpyPolicy
from core.rl.normalization import ObservationNormalizer


class StepResult(NamedTuple):
    next_obs: np.ndarray
    """``[N, D]`` observations the next step starts from (reset observations where an episode ended)."""
    final_obs: np.ndarray
    """``[N, D]`` observations this step really reached (the last observation where an episode ended)."""
    rewards: np.ndarray
    true_rewards: np.ndarray
    """Undelayed primary rewards (equal to ``rewards`` without the delay wrapper)."""
    terminated: np.ndarray
    truncated: np.ndarray


class LockstepEnvs:
    """N environments stepped in lockstep, with same-step autoreset."""

    def __init__(
        self, env_fns: Sequence[Callable[[], gym.Env[np.ndarray, Any]]], *, seed: int
    ) -> None:
        self.envs = [fn() for fn in env_fns]
        self.seed = seed
        self._set_spaces(self.envs[0].observation_space, self.envs[0].action_space)

    def _set_spaces(self, observation_space: gym.Space[Any], action_space: gym.Space[Any]) -> None:
        """One env's spaces, and the action bounds continuous actions are clipped to."""
        self.single_observation_space = observation_space
        self.single_action_space = action_space
        self.discrete = isinstance(action_space, gym.spaces.Discrete)
        self._low: np.ndarray | None = None
        self._high: np.ndarray | None = None
        if not self.discrete:
            assert isinstance(action_space, gym.spaces.Box)
            self._low = action_space.low.astype(np.float64)
            self._high = action_space.high.astype(np.float64)

    @property
    def num_envs(self) -> int:
        return len(self.envs)

    def reset(self) -> np.ndarray:
        """Reset every env with seeds ``seed, seed + 1, ...``; returns ``[N, D]``."""
        observations = []
        for i, env in enumerate(self.envs):
            env.action_space.seed(self.seed + i)
            obs, _ = env.reset(seed=self.seed + i)
            observations.append(obs)
        return np.stack(observations).astype(np.float64)

    def step(self, actions: np.ndarray) -> StepResult:
        """Step every env; continuous actions are clipped to the action bounds (CleanRL's ClipAction)."""
        n = self.num_envs
        obs_dim = self.single_observation_space.shape[0]  # type: ignore[index]  # a Box space: shape is a tuple
        next_obs = np.empty((n, obs_dim))
        final_obs = np.empty((n, obs_dim))
        rewards = np.empty(n)
        true_rewards = np.empty(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        if not self.discrete:
            actions = np.clip(actions, self._low, self._high).astype(np.float32)
        for i, env in enumerate(self.envs):
            action = int(actions[i]) if self.discrete else actions[i]
            obs, reward, term, trunc, info = env.step(action)
            final_obs[i] = obs
            rewards[i] = reward
            true_rewards[i] = info.get("true_reward", reward)
            terminated[i], truncated[i] = term, trunc
            if term or trunc:
                obs, _ = env.reset()
            next_obs[i] = obs
        return StepResult(next_obs, final_obs, rewards, true_rewards, terminated, truncated)

    def close(self) -> None:
        for env in self.envs:
            env.close()


class SubprocessEnvs(LockstepEnvs):
    """The same lockstep envs over gymnasium's ``AsyncVectorEnv`` (one subprocess per env), same-step autoreset.

    Worth it only when one env step costs far more than the inter-process round trip: the stack notes measured
    it at 0.4-0.8x of in-process stepping for MuJoCo and 0.14x for CartPole on 2 cores, hence not the default.
    """

    def __init__(
        self, env_fns: Sequence[Callable[[], gym.Env[np.ndarray, Any]]], *, seed: int
    ) -> None:
        self.vector = gym.vector.AsyncVectorEnv(
            list(env_fns), autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
        )
        self.envs = []
        self.seed = seed
        self._num_envs = self.vector.num_envs
        self._set_spaces(self.vector.single_observation_space, self.vector.single_action_space)

    @property
    def num_envs(self) -> int:
        return self._num_envs

    def reset(self) -> np.ndarray:
        obs, _ = self.vector.reset(seed=[self.seed + i for i in range(self.num_envs)])
        return np.asarray(obs, dtype=np.float64)

    def step(self, actions: np.ndarray) -> StepResult:
        if self.discrete:
            actions = actions.astype(np.int64)
        else:
            actions = np.clip(actions, self._low, self._high).astype(np.float32)
        obs, rewards, terminated, truncated, info = self.vector.step(actions)
        next_obs = np.asarray(obs, dtype=np.float64)
        final_obs = next_obs.copy()
        rewards = np.asarray(rewards, dtype=np.float64)
        true_rewards = np.asarray(info.get("true_reward", rewards), dtype=np.float64).copy()
        ended = np.flatnonzero(np.asarray(terminated) | np.asarray(truncated))
        # At an episode end the step's own info and observation sit under final_info / final_obs.
        final_info = info.get("final_info", {})
        for i in ended:
            final_obs[i] = info["final_obs"][i]
            if "true_reward" in final_info:
                true_rewards[i] = final_info["true_reward"][i]
            else:
                true_rewards[i] = rewards[i]
        return StepResult(
            next_obs,
            final_obs,
            rewards,
            true_rewards,
            np.asarray(terminated),
            np.asarray(truncated),
        )

    def close(self) -> None:
        self.vector.close()


def make_lockstep_envs(
    env_fns: Sequence[Callable[[], gym.Env[np.ndarray, Any]]], *, seed: int, mode: str
) -> LockstepEnvs:
    """``sync`` (in-process, the default) or ``async`` (gymnasium's AsyncVectorEnv) stepping."""
    if mode == "sync":
        return LockstepEnvs(env_fns, seed=seed)
    if mode == "async":
        return SubprocessEnvs(env_fns, seed=seed)
    raise ValueError(f"vector_mode must be 'sync' or 'async', got {mode!r}")


class ExperienceBatch(NamedTuple):
    """One on-policy batch, numpy, every array ``[T, N, ...]`` (time × envs)."""

    obs_raw: np.ndarray
    """Raw observations s_t (what helper rewards see)."""
    next_obs_raw: np.ndarray
    """Raw observations s_{t+1} really reached (final observation at episode ends)."""
    obs: np.ndarray
    """Normalised observations the policy acted on, float32."""
    next_obs: np.ndarray
    """Normalised s_{t+1}, float32 (for bootstrapping values)."""
    actions: np.ndarray
    """``[T, N]`` int64 (discrete) or ``[T, N, A]`` float (continuous, unclipped samples)."""
    env_actions: np.ndarray
    """``[T, N, A]`` float: the action as the environment and the helper rewards see it (clipped; a discrete
    action is its index as a number)."""
    rewards: np.ndarray
    """Primary reward r_p as the agent receives it (delayed when the delay wrapper is on)."""
    true_rewards: np.ndarray
    """Undelayed primary reward."""
    terminated: np.ndarray
    episode_ended: np.ndarray
    """Terminated or truncated."""
    episode_step: np.ndarray
    """t, the step's index within its episode (0-based)."""


class ExperienceCollector:
    """Owns the lockstep envs' current state and collects batches of experience with a numpy policy."""

    def __init__(
        self, envs: LockstepEnvs, normalizer: ObservationNormalizer, rng: np.random.Generator
    ) -> None:
        self.envs = envs
        self.normalizer = normalizer
        self.rng = rng
        self.obs_raw = envs.reset()
        self.episode_returns = np.zeros(envs.num_envs)
        self.episode_lengths = np.zeros(envs.num_envs, dtype=np.int64)
        self.env_steps = 0

    def collect(
        self,
        policy: NumpyPolicy,
        num_steps: int,
        report_due: Callable[[], bool] | None = None,
    ) -> Generator[list[Episode], None, tuple[ExperienceBatch, list[Episode]]]:
        """Run ``num_steps`` steps in every env; returns (as the generator's value) the batch and the episodes
        that ended.

        After a step where episodes ended, when ``report_due()`` says so, yields the episodes that ended
        since the last yield (they are also in the returned list). Without ``report_due`` it yields nothing:
        drive it with ``yield from``.
        """
        envs, n = self.envs, self.envs.num_envs
        obs_dim = self.obs_raw.shape[1]
        action_dim = 1 if envs.discrete else envs.single_action_space.shape[0]  # type: ignore[index]  # a Box space: shape is a tuple
        obs_raw = np.empty((num_steps, n, obs_dim))
        next_obs_raw = np.empty((num_steps, n, obs_dim))
        obs = np.empty((num_steps, n, obs_dim), dtype=np.float32)
        next_obs = np.empty((num_steps, n, obs_dim), dtype=np.float32)
        actions = (
            np.empty((num_steps, n), dtype=np.int64)
            if envs.discrete
            else np.empty((num_steps, n, action_dim))
        )
        env_actions = np.empty((num_steps, n, action_dim))
        rewards = np.empty((num_steps, n))
        true_rewards = np.empty((num_steps, n))
        terminated = np.empty((num_steps, n), dtype=bool)
        episode_ended = np.empty((num_steps, n), dtype=bool)
        episode_step = np.empty((num_steps, n), dtype=np.int64)
        episodes: list[Episode] = []
        reported = 0
        low, high = envs._low, envs._high
        for t in range(num_steps):
            self.normalizer.update(self.obs_raw)
            obs_t = self.normalizer.normalize(self.obs_raw)
            action = policy.act(obs_t, self.rng)
            result = envs.step(action)
            obs_raw[t], obs[t], actions[t] = self.obs_raw, obs_t, action
            env_actions[t] = action[:, None] if envs.discrete else np.clip(action, low, high)
            next_obs_raw[t] = result.final_obs
            rewards[t], true_rewards[t] = result.rewards, result.true_rewards
            ended = result.terminated | result.truncated
            terminated[t], episode_ended[t] = result.terminated, ended
            episode_step[t] = self.episode_lengths
            self.env_steps += n
            self.episode_returns += result.true_rewards
            self.episode_lengths += 1
            if ended.any():
                for i in np.flatnonzero(ended):
                    episodes.append(
                        Episode(
                            env_steps=self.env_steps,
                            episode_return=float(self.episode_returns[i]),
                            length=int(self.episode_lengths[i]),
                        )
                    )
                self.episode_returns[ended] = 0.0
                self.episode_lengths[ended] = 0
                # Normalise the final observation with the statistics it would have been seen with.
                next_obs[t] = self.normalizer.normalize(result.final_obs)
            self.obs_raw = result.next_obs
            if t > 0:
                carried = ~episode_ended[t - 1]
                next_obs[t - 1][carried] = obs_t[carried]
            if len(episodes) > reported and report_due is not None and report_due():
                yield episodes[reported:]
                reported = len(episodes)
        last = ~episode_ended[-1]
        next_obs[-1][last] = self.normalizer.normalize(self.obs_raw)[last]
        batch = ExperienceBatch(
            obs_raw=obs_raw,
            next_obs_raw=next_obs_raw,
            obs=obs,
            next_obs=next_obs,
            actions=actions,
            env_actions=env_actions,
            rewards=rewards,
            true_rewards=true_rewards,
            terminated=terminated,
            episode_ended=episode_ended,
            episode_step=episode_step,
        )
        return batch, episodes
