"""PPO learns with a fixed seed and a small budget, to thresholds chance cannot reach.

The two 100k-step CartPole checks take about 2-3 minutes each on a busy core: they are marked slow and run by
``bash benchmarks/learning_checks.sh``; the short Hopper check stays in the default suite.
"""

import numpy as np
import pytest

from core import Metrics, TrainConfig, make_env, train


def _episode_returns(config: TrainConfig) -> list[float]:
    return [ep.episode_return for e in train(config) if isinstance(e, Metrics) for ep in e.episodes]


def _random_policy_return(env_id: str, episodes: int, seed: int) -> float:
    env = make_env(env_id)
    env.action_space.seed(seed)
    returns = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return float(np.mean(returns))


@pytest.mark.slow
def test_ppo_solves_cartpole_within_100k_steps():
    returns = _episode_returns(TrainConfig(env_id="CartPole-v1", total_steps=100_000, seed=1))
    assert np.mean(returns[-20:]) >= 450


@pytest.mark.slow
def test_ppo_balances_the_continuous_cartpole_within_100k_steps():
    returns = _episode_returns(
        TrainConfig(env_id="ContinuousCartPole-v0", total_steps=100_000, seed=1)
    )
    assert np.mean(returns[-20:]) >= 400


def test_short_hopper_run_is_clearly_above_the_random_policy():
    random_return = _random_policy_return("Hopper-v5", episodes=20, seed=0)
    returns = _episode_returns(TrainConfig(env_id="Hopper-v5", total_steps=20_480, seed=1))
    learned = np.mean(returns[-20:])
    assert learned > 3 * random_return and learned > 150, (learned, random_return)
