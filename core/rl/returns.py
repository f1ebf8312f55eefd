"""Generalised advantage estimation as a pure, differentiable function (Schulman et al., 2016)."""

from __future__ import annotations

import torch


def gae_advantages(
    *,
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    episode_ended: torch.Tensor,
    gamma: float | torch.Tensor,
    gae_lambda: float,
    parallel: bool = False,
) -> torch.Tensor:
    """GAE advantages, differentiable in ``rewards`` and ``gamma`` (the in-graph GAE of docs/method.md §3).

    δ_t = r_t + γ (1 − term_t) V(s_{t+1}) − V(s_t);   A_t = δ_t + γ λ (1 − end_t) A_{t+1}

    ``next_values[t]`` is the value of the observation that step t really reached (the final observation when the
    episode ended there), so a truncated episode bootstraps from its last state and a terminated one bootstraps
    nothing. ``episode_ended`` (terminated or truncated) cuts the recursion between episodes; the last row
    bootstraps through ``next_values`` as any other step does.

    Args:
        rewards, values, next_values: ``[T, N]`` (time × envs).
        terminated, episode_ended: ``[T, N]`` booleans or 0/1 floats.
        gamma: the discount; a 0-d tensor (``gamma_phi``) keeps the graph to it.
        gae_lambda: λ in [0, 1]; λ = 1 gives Monte-Carlo returns minus V, λ = 0 gives TD(0) errors.
        parallel: run the recursion as ``reverse_linear_recurrence``'s log-depth scan instead of CleanRL's
            backward loop: the same numbers to rounding, and what the meta-gradient uses, since it
            differentiates GAE twice and a T-step loop in the graph would cost more than PPO's whole update.
            PPO's own advantages keep the loop, exact to the order of CleanRL's operations.

    Returns:
        ``[T, N]`` advantages; add ``values`` for the λ-returns that train the critic.
    """
    assert (
        rewards.shape
        == values.shape
        == next_values.shape
        == terminated.shape
        == episode_ended.shape
    ), (
        f"shape mismatch: rewards {tuple(rewards.shape)}, values {tuple(values.shape)}, "
        f"next_values {tuple(next_values.shape)}, terminated {tuple(terminated.shape)}, "
        f"episode_ended {tuple(episode_ended.shape)}"
    )
    not_terminal = 1.0 - terminated.to(rewards.dtype)
    carries = 1.0 - episode_ended.to(rewards.dtype)
    deltas = rewards + gamma * not_terminal * next_values - values
    decay = gamma * gae_lambda * carries
    if parallel:
        return reverse_linear_recurrence(deltas, decay * torch.ones_like(deltas))
    steps = rewards.shape[0]
    advantages: list[torch.Tensor] = [torch.zeros_like(deltas[0])] * steps
    running = torch.zeros_like(deltas[0])
    for t in range(steps - 1, -1, -1):
        running = deltas[t] + decay[t] * running
        advantages[t] = running
    return torch.stack(advantages)


def reverse_linear_recurrence(inputs: torch.Tensor, decays: torch.Tensor) -> torch.Tensor:
    """y_t = x_t + c_t y_{t+1} (y_T = 0) along dim 0, by a log-depth parallel scan (Hillis & Steele, 1986).

    ⌈log₂ T⌉ vectorised steps instead of T sequential ones, so differentiating through it twice (as the
    meta-gradient does) costs a few dozen tensor operations rather than tens of thousands. Each step combines a
    suffix with the one ``offset`` later: (c, x) ∘ (c', x') = (c c', x + c x'); decays are products of
    numbers in [0, 1], so nothing overflows.

    Args:
        inputs: x, ``[T, ...]``.
        decays: c, ``[T, ...]`` (same shape).

    Returns:
        y, ``[T, ...]``, with the graph of both arguments.
    """
    if inputs.shape != decays.shape:
        raise ValueError(f"inputs {tuple(inputs.shape)} and decays {tuple(decays.shape)} differ")
    steps = inputs.shape[0]
    total, factor = inputs, decays
    offset = 1
    while offset < steps:
        tail_total = torch.cat([total[offset:], torch.zeros_like(total[:offset])])
        tail_factor = torch.cat([factor[offset:], torch.zeros_like(factor[:offset])])
        total = total + factor * tail_total
        factor = factor * tail_factor
        offset *= 2
    return total


def discounted_returns(
    *, rewards: torch.Tensor, episode_ended: torch.Tensor, gamma: float | torch.Tensor
) -> torch.Tensor:
    """D_t = r_t + γ (1 − end_{t−1}) D_{t−1}, D_{−1} = 0: the running discounted return PPO's reward scaler keeps.

    gymnasium's ``NormalizeReward`` (and ``core.rl.normalization.ReturnScaler``) divides rewards by the standard
    deviation of exactly these sums. Forward in time, reset after every episode end; differentiable in the
    rewards and γ. ``[T, N]`` in, ``[T, N]`` out.
    """
    carries = 1.0 - episode_ended.to(rewards.dtype)
    previous_carries = torch.cat([torch.zeros_like(carries[:1]), carries[:-1]])
    decays = gamma * previous_carries * torch.ones_like(rewards)
    return reverse_linear_recurrence(rewards.flip(0), decays.flip(0)).flip(0)
