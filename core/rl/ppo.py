"""PPO's losses as pure functions and the minibatch update (Schulman et al., 2017; CleanRL's implementation)."""

from __future__ import annotations

from typing import NamedTuple

import torch

from core.config import PPOConfig
from core.rl.adam import Adam, views_like
from core.rl.networks import ActorCritic
from core.rl.ppo_gradient import GradientTargets, Minibatch, ppo_loss_gradient


def clipped_surrogate_loss(
    *,
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    clip_coef: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """L^CLIP to minimise: −mean min(ρ A, clip(ρ, 1 − ε, 1 + ε) A), ρ = π_θ(a|s) / π_old(a|s).

    Returns:
        The loss, the approximate KL ((ρ − 1) − log ρ, Schulman's k3 estimator), and the fraction of samples
        whose ratio was clipped, all 0-d tensors.
    """
    log_ratio = log_prob - old_log_prob
    ratio = log_ratio.exp()
    unclipped = ratio * advantages
    clipped = ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef) * advantages
    loss = -torch.min(unclipped, clipped).mean()
    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        clip_fraction = ((ratio - 1.0).abs() > clip_coef).float().mean()
    return loss, approx_kl, clip_fraction


def value_loss(
    *,
    values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    clip_coef: float | None,
    per_column: bool = False,
) -> torch.Tensor:
    """½ mean (V − R)², or with clipping ½ mean max((V − R)², (V_old + clip(V − V_old, −ε, ε) − R)²).

    ``per_column``: ``[B, H]`` inputs (several value heads) give the ``[H]`` losses, one per head.
    """
    unclipped = (values - returns).pow(2)
    if clip_coef is None:
        squares = unclipped
    else:
        clipped_values = old_values + (values - old_values).clamp(-clip_coef, clip_coef)
        squares = torch.max(unclipped, (clipped_values - returns).pow(2))
    return 0.5 * (squares.mean(0) if per_column else squares.mean())


class PPOBatch(NamedTuple):
    """The flat ``[B, ...]`` tensors one PPO update consumes."""

    obs: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    primary_values: torch.Tensor | None = None
    """V_p(s) of the agent's second value head when the batch was collected, or None (one head)."""
    primary_returns: torch.Tensor | None = None
    """The targets of that head (primary λ-returns), trained with the same loss, clip and weight as head 0."""


def ppo_update(
    *,
    agent: ActorCritic,
    optimizer: Adam,
    batch: PPOBatch,
    config: PPOConfig,
    generator: torch.Generator,
) -> dict[str, float]:
    """``num_epochs`` passes of shuffled minibatch steps on the PPO loss; returns the last epoch's mean stats.

    Each step's gradient is :func:`core.rl.ppo_gradient.ppo_loss_gradient`: the loss of
    :func:`clipped_surrogate_loss` and :func:`value_loss` differentiated by hand (tested against autograd).
    """
    size = batch.obs.shape[0]
    mb = config.minibatch_size
    params = [p for p in agent.parameters() if p.requires_grad]
    # The gradients live in one buffer, so clipping them is two ops; each parameter's .grad is a view of it.
    flat_grad = torch.zeros(
        sum(p.numel() for p in params), dtype=params[0].dtype, device=params[0].device
    )
    grad_views = views_like(flat_grad, params)
    targets = GradientTargets.of(agent, dict(zip(params, grad_views, strict=True)))
    for param, view in zip(params, grad_views, strict=True):
        param.grad = view  # rewritten in place by every minibatch; the optimiser reads it there
    vclip = config.clip_coef if config.clip_value_loss else None
    primary = batch.primary_returns is not None and batch.primary_values is not None
    if primary:
        # Both heads' targets side by side, so one value loss per minibatch serves the two of them.
        assert batch.primary_values is not None
        assert batch.primary_returns is not None
        old_values = torch.stack([batch.values, batch.primary_values], dim=-1)
        returns = torch.stack([batch.returns, batch.primary_returns], dim=-1)
    else:
        old_values, returns = batch.values, batch.returns
    columns = (batch.obs, batch.actions, batch.log_probs, batch.advantages, old_values, returns)
    stats = torch.zeros(6)
    num_minibatches = 0
    for epoch in range(config.num_epochs):
        # The returned stats are the last epoch's: without early stopping, only that epoch records them.
        records = config.target_kl is not None or epoch == config.num_epochs - 1
        stats.zero_()
        num_minibatches = 0
        order = torch.randperm(size, generator=generator)
        # One gather per column and epoch; each minibatch is then a slice (a view, no copy).
        shuffled = [column[order] for column in columns]
        epoch_kls = []
        for start in range(0, size, mb):
            obs, actions, old_log_prob, adv, old_value, target = (
                column[start : start + mb] for column in shuffled
            )
            if config.normalize_advantages and adv.numel() > 1:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            with torch.no_grad():
                forward = ppo_loss_gradient(
                    agent,
                    Minibatch(obs, actions, old_log_prob, adv, old_value, target),
                    clip_coef=config.clip_coef,
                    clip_value_loss=config.clip_value_loss,
                    ent_coef=config.ent_coef,
                    vf_coef=config.vf_coef,
                    grads=targets,
                )
                # ‖g‖ clipped to max_grad_norm (torch's clip_grad_norm_, over the one buffer).
                total_norm = torch.linalg.vector_norm(flat_grad)
                flat_grad.mul_(torch.clamp(config.max_grad_norm / (total_norm + 1e-6), max=1.0))
            optimizer.step()
            if records:
                with torch.no_grad():
                    # The loss's terms, by the functions the gradient differentiates.
                    pg_loss, approx_kl, clip_fraction = clipped_surrogate_loss(
                        log_prob=forward.log_prob,
                        old_log_prob=old_log_prob,
                        advantages=adv,
                        clip_coef=config.clip_coef,
                    )
                    value_losses = value_loss(
                        values=forward.values if primary else forward.values[:, 0],
                        old_values=old_value,
                        returns=target,
                        clip_coef=vclip,
                        per_column=primary,
                    ).reshape(-1)
                stats += torch.stack(
                    [
                        pg_loss,
                        value_losses[0],
                        forward.entropy.mean(),
                        approx_kl,
                        clip_fraction,
                        value_losses[1] if primary else torch.zeros(()),
                    ]
                )
                epoch_kls.append(approx_kl)
            num_minibatches += 1
        if config.target_kl is not None and torch.stack(epoch_kls).mean().item() > config.target_kl:
            break
    optimizer.zero_grad(set_to_none=True)
    means = (stats / max(num_minibatches, 1)).tolist()
    explained = explained_variance(batch.values, batch.returns)
    stats_out = {
        "train/policy_loss": means[0],
        "train/value_loss": means[1],
        "train/entropy": means[2],
        "train/approx_kl": means[3],
        "train/clip_fraction": means[4],
        "train/explained_variance": explained,
    }
    if primary:
        stats_out["train/primary_value_loss"] = means[5]
    return stats_out


def explained_variance(predictions: torch.Tensor, targets: torch.Tensor) -> float:
    """1 − Var[y − ŷ] / Var[y] (SB3's diagnostic); nan when the targets are constant."""
    var_y = targets.var()
    if var_y.item() == 0:
        return float("nan")
    return float(1.0 - (targets - predictions).var() / var_y)
