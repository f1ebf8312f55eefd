"""In-graph GAE (core.rl.returns.gae_advantages) as the meta-gradient uses it: values, special cases, and its
derivatives with respect to the rewards r_φ and the discount γ_φ (docs/method.md §3), in float64."""

from __future__ import annotations

import pytest
import torch

from core.rl.returns import discounted_returns, gae_advantages, reverse_linear_recurrence
from core.shaping.estimators import shaped_advantages

torch.set_num_threads(1)
DTYPE = torch.float64


def _reference_gae(
    rewards: list[list[float]],
    values: list[list[float]],
    next_values: list[list[float]],
    terminated: list[list[bool]],
    ended: list[list[bool]],
    gamma: float,
    gae_lambda: float,
) -> list[list[float]]:
    """A plain-Python loop, env by env, backward in time."""
    steps, envs = len(rewards), len(rewards[0])
    advantages = [[0.0] * envs for _ in range(steps)]
    for env in range(envs):
        running = 0.0
        for t in reversed(range(steps)):
            bootstrap = 0.0 if terminated[t][env] else gamma * next_values[t][env]
            delta = rewards[t][env] + bootstrap - values[t][env]
            carry = 0.0 if ended[t][env] else gamma * gae_lambda * running
            running = delta + carry
            advantages[t][env] = running
    return advantages


def _random_rollout(seed: int, steps: int = 9, envs: int = 3) -> dict[str, torch.Tensor]:
    """Random data with terminations and truncations (truncated = ended but not terminated)."""
    generator = torch.Generator().manual_seed(seed)
    terminated = torch.rand(steps, envs, generator=generator) < 0.15
    truncated = (torch.rand(steps, envs, generator=generator) < 0.15) & ~terminated
    return {
        "rewards": torch.randn(steps, envs, generator=generator, dtype=DTYPE),
        "values": torch.randn(steps, envs, generator=generator, dtype=DTYPE),
        "next_values": torch.randn(steps, envs, generator=generator, dtype=DTYPE),
        "terminated": terminated,
        "episode_ended": terminated | truncated,
    }


@pytest.mark.parametrize("parallel", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    ("gamma", "gae_lambda"), [(0.99, 0.95), (0.7, 0.5), (0.9, 1.0), (0.9, 0.0)]
)
def test_gae_equals_a_plain_python_reference_loop(
    seed: int, gamma: float, gae_lambda: float, parallel: bool
) -> None:
    rollout = _random_rollout(seed)
    assert rollout["terminated"].any() and (rollout["episode_ended"] & ~rollout["terminated"]).any()
    expected = _reference_gae(
        rollout["rewards"].tolist(),
        rollout["values"].tolist(),
        rollout["next_values"].tolist(),
        rollout["terminated"].tolist(),
        rollout["episode_ended"].tolist(),
        gamma,
        gae_lambda,
    )
    got = gae_advantages(
        **rollout,
        gamma=torch.tensor(gamma, dtype=DTYPE),
        gae_lambda=gae_lambda,
        parallel=parallel,
    )
    torch.testing.assert_close(got, torch.tensor(expected, dtype=DTYPE), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("steps", [1, 2, 7, 64, 1000])
def test_the_parallel_scan_solves_the_linear_recurrence(steps: int) -> None:
    generator = torch.Generator().manual_seed(steps)
    inputs = torch.randn(steps, 3, generator=generator, dtype=DTYPE)
    decays = torch.rand(steps, 3, generator=generator, dtype=DTYPE)
    decays[steps // 2] = 0.0  # an episode boundary
    expected = torch.zeros_like(inputs)
    running = torch.zeros(3, dtype=DTYPE)
    for t in reversed(range(steps)):
        running = inputs[t] + decays[t] * running
        expected[t] = running
    torch.testing.assert_close(
        reverse_linear_recurrence(inputs, decays), expected, rtol=1e-12, atol=1e-12
    )


def test_discounted_returns_are_the_reward_scalers_running_sums() -> None:
    rollout = _random_rollout(7, steps=40, envs=2)
    rewards, ended = rollout["rewards"], rollout["episode_ended"]
    expected = torch.zeros_like(rewards)
    running = torch.zeros(2, dtype=DTYPE)
    for t in range(rewards.shape[0]):  # as core.rl.normalization.ReturnScaler.observe
        running = running * 0.9 + rewards[t]
        expected[t] = running
        running = torch.where(ended[t], 0.0, running)
    got = discounted_returns(rewards=rewards, episode_ended=ended, gamma=0.9)
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)


def _hand_case(*, terminated_at_1: bool) -> torch.Tensor:
    """r = (1, 1, 1), V = (1, 2, 3), V(next) = (2, 10, 4), γ = 0.5, λ = 1, the episode ends at t = 1."""
    return gae_advantages(
        rewards=torch.tensor([[1.0], [1.0], [1.0]], dtype=DTYPE),
        values=torch.tensor([[1.0], [2.0], [3.0]], dtype=DTYPE),
        next_values=torch.tensor([[2.0], [10.0], [4.0]], dtype=DTYPE),
        terminated=torch.tensor([[False], [terminated_at_1], [False]]),
        episode_ended=torch.tensor([[False], [True], [False]]),
        gamma=0.5,
        gae_lambda=1.0,
    )


def test_termination_bootstraps_nothing() -> None:
    """δ = (1 + 1 − 1, 1 + 0 − 2, 1 + 2 − 3) = (1, −1, 0); A₁ = δ₁ (cut), A₀ = 1 + 0.5·(−1) = 0.5."""
    torch.testing.assert_close(
        _hand_case(terminated_at_1=True), torch.tensor([[0.5], [-1.0], [0.0]], dtype=DTYPE)
    )


def test_truncation_bootstraps_the_next_value() -> None:
    """δ₁ = 1 + 0.5·10 − 2 = 4 (the final observation's value), A₀ = 1 + 0.5·4 = 3."""
    torch.testing.assert_close(
        _hand_case(terminated_at_1=False), torch.tensor([[3.0], [4.0], [0.0]], dtype=DTYPE)
    )


def _consistent_rollout(seed: int) -> dict[str, torch.Tensor]:
    """next_values[t] = values[t+1] inside an episode, as a real rollout has; the value after a termination is
    garbage (1e3) to show it is ignored."""
    generator = torch.Generator().manual_seed(seed)
    steps = 8
    terminated = torch.zeros(steps, 2, dtype=torch.bool)
    ended = torch.zeros(steps, 2, dtype=torch.bool)
    terminated[2, 0] = ended[2, 0] = (
        True  # env 0: terminates at 2, truncated at 5, runs past the end
    )
    ended[5, 0] = True
    terminated[6, 1] = ended[6, 1] = True  # env 1: terminates at 6
    values = torch.randn(steps, 2, generator=generator, dtype=DTYPE)
    final_values = torch.randn(steps, 2, generator=generator, dtype=DTYPE)
    next_values = torch.cat([values[1:], final_values[-1:]], dim=0)
    next_values = torch.where(ended, final_values, next_values)
    next_values = torch.where(terminated, torch.full_like(next_values, 1e3), next_values)
    return {
        "rewards": torch.randn(steps, 2, generator=generator, dtype=DTYPE),
        "values": values,
        "next_values": next_values,
        "terminated": terminated,
        "episode_ended": ended,
    }


def test_gae_with_lambda_one_equals_monte_carlo_returns_minus_values() -> None:
    rollout = _consistent_rollout(0)
    gamma = 0.9
    rewards, values, next_values = rollout["rewards"], rollout["values"], rollout["next_values"]
    steps, envs = rewards.shape
    expected = torch.zeros_like(rewards)
    for env in range(envs):
        for t in range(steps):
            end = t
            while end < steps - 1 and not rollout["episode_ended"][end, env]:
                end += 1
            discounted = sum(gamma ** (k - t) * float(rewards[k, env]) for k in range(t, end + 1))
            if not rollout["terminated"][end, env]:
                discounted += gamma ** (end - t + 1) * float(next_values[end, env])
            expected[t, env] = discounted - values[t, env]
    got = gae_advantages(**rollout, gamma=gamma, gae_lambda=1.0)
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)


def test_gae_with_lambda_zero_equals_td_errors() -> None:
    rollout = _random_rollout(3)
    gamma = 0.8
    not_terminal = 1.0 - rollout["terminated"].to(DTYPE)
    td_errors = (
        rollout["rewards"] + gamma * not_terminal * rollout["next_values"] - rollout["values"]
    )
    torch.testing.assert_close(gae_advantages(**rollout, gamma=gamma, gae_lambda=0.0), td_errors)


def test_gae_gradients_in_rewards_and_gamma_match_finite_differences() -> None:
    rollout = _random_rollout(4, steps=6, envs=2)
    rewards = rollout.pop("rewards").requires_grad_(True)
    gamma = torch.tensor(0.93, dtype=DTYPE, requires_grad=True)

    def advantages(rewards_: torch.Tensor, gamma_: torch.Tensor) -> torch.Tensor:
        return gae_advantages(rewards=rewards_, gamma=gamma_, gae_lambda=0.9, **rollout)

    def parallel(rewards_: torch.Tensor, gamma_: torch.Tensor) -> torch.Tensor:
        return gae_advantages(
            rewards=rewards_, gamma=gamma_, gae_lambda=0.9, parallel=True, **rollout
        )

    assert torch.autograd.gradgradcheck(parallel, (rewards, gamma), eps=1e-6, atol=1e-8, rtol=1e-6)
    assert torch.autograd.gradcheck(advantages, (rewards, gamma), eps=1e-6, atol=1e-9, rtol=1e-7)
    assert torch.autograd.gradgradcheck(
        advantages, (rewards, gamma), eps=1e-6, atol=1e-8, rtol=1e-6
    )


def test_gae_gradient_in_gamma_on_a_hand_case() -> None:
    """One env, no ends, V ≡ 0: δ = r, A₀ = r₀ + γλ r₁, so dA₀/dγ = λ r₁ = 0.5 · 2 = 1."""
    gamma = torch.tensor(0.9, dtype=DTYPE, requires_grad=True)
    advantages = gae_advantages(
        rewards=torch.tensor([[1.0], [2.0]], dtype=DTYPE),
        values=torch.zeros(2, 1, dtype=DTYPE),
        next_values=torch.zeros(2, 1, dtype=DTYPE),
        terminated=torch.zeros(2, 1, dtype=torch.bool),
        episode_ended=torch.zeros(2, 1, dtype=torch.bool),
        gamma=gamma,
        gae_lambda=0.5,
    )
    (derivative,) = torch.autograd.grad(advantages[0, 0], gamma)
    assert float(derivative) == pytest.approx(1.0)


def test_shaped_advantages_detach_the_critic_and_keep_the_reward_graph() -> None:
    rollout = _random_rollout(5)
    values = rollout["values"].clone().requires_grad_(True)
    next_values = rollout["next_values"].clone().requires_grad_(True)
    rewards = rollout["rewards"].clone().requires_grad_(True)
    gamma = torch.tensor(0.95, dtype=DTYPE, requires_grad=True)
    advantages = shaped_advantages(
        shaped_rewards=rewards,
        values=values,
        next_values=next_values,
        terminated=rollout["terminated"],
        episode_ended=rollout["episode_ended"],
        learned_gamma=gamma,
        gae_lambda=0.95,
    )
    reward_grad, gamma_grad, value_grad, next_value_grad = torch.autograd.grad(
        advantages.sum(), [rewards, gamma, values, next_values], allow_unused=True
    )
    assert value_grad is None and next_value_grad is None
    assert reward_grad is not None and gamma_grad is not None
    # Not normalised: a constant shift c of r_φ shifts A_φ by c Σ_k (γλ)^k, never to zero.
    shifted = shaped_advantages(
        shaped_rewards=rewards + 1.0,
        values=values,
        next_values=next_values,
        terminated=rollout["terminated"],
        episode_ended=rollout["episode_ended"],
        learned_gamma=gamma,
        gae_lambda=0.95,
    )
    assert bool(((shifted - advantages) >= 1.0 - 1e-12).all())
