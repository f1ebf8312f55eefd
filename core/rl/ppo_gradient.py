"""The PPO loss's gradient written out by hand: the same loss as ``core.rl.ppo``'s functions, without autograd.

For a 64x64 actor-critic on a 64-sample minibatch, autograd's bookkeeping (recording the graph, then walking it
node by node) costs several times the arithmetic. The loss is small enough to differentiate by hand:

    L = L^CLIP(θ) − c_H · mean_i H(π_θ(·|s_i)) + c_V · Σ_heads ½ mean_i ℓ_V(V_ψ(s_i))

    ∂L^CLIP/∂log π_i = −(1/n) A_i ρ_i [ρ_i A_i ≤ clip(ρ_i, 1 − ε, 1 + ε) A_i]        (ρ_i = π_θ / π_old)
    Gaussian, z = (a − μ)/σ:  ∂log π/∂μ_j = z_j/σ_j,  ∂log π/∂log σ_j = z_j² − 1,  ∂H/∂log σ_j = 1
    categorical, logits u:    ∂log π/∂u_k = [k = a] − p_k,  ∂H/∂u_k = −p_k (log p_k + H)

and back through each MLP layer by layer (tanh' = 1 − h², relu' = [h > 0]). ``tests/core/test_ppo_gradient.py``
checks every piece against autograd on the reference losses, in float64.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from core.rl.networks import LOG_2PI, ActorCritic


@dataclass(frozen=True)
class Minibatch:
    """One minibatch of ``ppo_update``: advantages already standardised if the config asks for it."""

    obs: torch.Tensor
    actions: torch.Tensor
    old_log_probs: torch.Tensor
    advantages: torch.Tensor
    old_values: torch.Tensor
    """``[n]`` for one value head, ``[n, H]`` for several (the critic's columns)."""
    returns: torch.Tensor
    """Same shape as ``old_values``."""


class Forward(NamedTuple):
    """What the gradient's forward pass computed, for the update's statistics."""

    log_prob: torch.Tensor
    """``[n]``: log π_θ(a_i|s_i)."""
    entropy: torch.Tensor
    """H(π_θ(·|s_i)): ``[n]``, or 0-d for a Gaussian (its entropy does not depend on s)."""
    values: torch.Tensor
    """``[n, H]``: every value head."""


def layers_of(net: nn.Sequential) -> list[tuple[nn.Linear, str | None]]:
    """An MLP from ``core.rl.networks.mlp`` as (linear, activation after it or None) pairs."""
    pairs: list[tuple[nn.Linear, str | None]] = []
    for module in net:
        if isinstance(module, nn.Linear):
            pairs.append((module, None))
        elif isinstance(module, nn.Tanh | nn.ReLU) and pairs and pairs[-1][1] is None:
            pairs[-1] = (pairs[-1][0], "tanh" if isinstance(module, nn.Tanh) else "relu")
        else:
            raise TypeError(f"not an MLP of Linear and Tanh/ReLU layers: {module!r}")
    return pairs


@dataclass(frozen=True)
class GradientTargets:
    """Where :func:`ppo_loss_gradient` writes ∂L/∂θ: each MLP's layers with the tensors for their ∂L/∂W and
    ∂L/∂b, and ∂L/∂log σ. Built once per update (the layers and the tensors stay the same across minibatches)."""

    actor: list[tuple[nn.Linear, str | None]]
    critic: list[tuple[nn.Linear, str | None]]
    actor_weights: list[torch.Tensor]
    actor_biases: list[torch.Tensor]
    critic_weights: list[torch.Tensor]
    critic_biases: list[torch.Tensor]
    log_std: torch.Tensor | None
    """None for a categorical policy (no log σ)."""

    @classmethod
    def of(cls, agent: ActorCritic, grads: Mapping[torch.Tensor, torch.Tensor]) -> GradientTargets:
        """The targets ``grads[param]`` for every trainable parameter of ``agent``."""
        actor, critic = layers_of(agent.actor), layers_of(agent.critic)
        return cls(
            actor=actor,
            critic=critic,
            actor_weights=[grads[linear.weight] for linear, _ in actor],
            actor_biases=[grads[linear.bias] for linear, _ in actor],
            critic_weights=[grads[linear.weight] for linear, _ in critic],
            critic_biases=[grads[linear.bias] for linear, _ in critic],
            log_std=None if agent.discrete else grads[agent.log_std],
        )


def mlp_forward_keeping(
    layers: list[tuple[nn.Linear, str | None]], x: torch.Tensor
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The MLP's output and each layer's input (x, then the hidden activations), for :func:`mlp_backward`."""
    inputs = []
    for linear, activation in layers:
        inputs.append(x)
        x = torch.addmm(linear.bias, x, linear.weight.t())
        if activation == "tanh":
            x = torch.tanh(x)
        elif activation == "relu":
            x = torch.relu(x)
    return x, inputs


def mlp_backward(
    layers: list[tuple[nn.Linear, str | None]],
    inputs: list[torch.Tensor],
    grad_out: torch.Tensor,
    weight_grads: list[torch.Tensor],
    bias_grads: list[torch.Tensor],
) -> None:
    """Backpropagate ∂L/∂output through the MLP, writing ∂L/∂W and ∂L/∂b into the given tensors.

    Layer l computes y = act(x Wᵀ + b): ∂L/∂W = gᵀ x, ∂L/∂b = Σ_rows g, ∂L/∂x = g W, with g = ∂L/∂(x Wᵀ + b).
    A hidden layer's output is the next layer's input, so its activation's derivative comes from that.
    """
    grad = grad_out
    for index in range(len(layers) - 1, -1, -1):
        linear, _ = layers[index]
        x = inputs[index]
        torch.mm(grad.t(), x, out=weight_grads[index])
        torch.sum(grad, dim=0, out=bias_grads[index])
        if index == 0:
            break
        grad = grad.mm(linear.weight)
        previous_activation = layers[index - 1][1]
        if previous_activation == "tanh":
            grad = grad * (1.0 - x * x)
        elif previous_activation == "relu":
            grad = grad * (x > 0)


def policy_log_prob_grad(
    *,
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    clip_coef: float,
) -> torch.Tensor:
    """∂L^CLIP/∂log π_θ(a_i|s_i), ``[n]``, of ``core.rl.ppo.clipped_surrogate_loss``.

    The gradient flows where min(ρA, clip(ρ)A) takes ρA: inside the trust region (where both are equal) and
    on the pessimistic side outside it; there it is −ρA/n, as ∂ρ/∂log π = ρ.
    """
    ratio = (log_prob - old_log_prob).exp()
    unclipped = ratio * advantages
    clipped = ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef) * advantages
    return torch.where(unclipped <= clipped, unclipped, 0.0) * (-1.0 / log_prob.shape[0])


def value_output_grad(
    *,
    values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    clip_coef: float | None,
) -> torch.Tensor:
    """The gradient in ``values`` of ``core.rl.ppo.value_loss`` per column, over ``[n, H]`` inputs.

    ½ mean max((V − R)², (V_clip − R)²) with V_clip = V_old + clip(V − V_old, −ε, ε): the gradient is the
    larger square's residual over n (times [V_clip not clamped] for the clipped one).
    """
    n = values.shape[0]
    residual = values - returns
    if clip_coef is None:
        return residual / n
    delta = values - old_values
    clipped_residual = old_values + delta.clamp(-clip_coef, clip_coef) - returns
    clipped_grad = clipped_residual * (delta.abs() <= clip_coef)
    # On a tie (V_clip = V up to rounding) torch splits the gradient between the two equal residuals.
    return torch.where(residual.pow(2) >= clipped_residual.pow(2), residual, clipped_grad) / n


def ppo_loss_gradient(
    agent: ActorCritic,
    minibatch: Minibatch,
    *,
    clip_coef: float,
    clip_value_loss: bool,
    ent_coef: float,
    vf_coef: float,
    grads: GradientTargets,
) -> Forward:
    """∂L/∂θ for every trainable parameter of ``agent``, written into ``grads``' tensors; returns the forward
    pass's log-probabilities, entropies and values (the loss's terms are ``core.rl.ppo``'s functions of them).
    Needs no autograd graph: call it under ``torch.no_grad()``.
    """
    n = minibatch.obs.shape[0]
    out, actor_inputs = mlp_forward_keeping(grads.actor, minibatch.obs)

    if agent.discrete:
        log_softmax = torch.log_softmax(out, dim=-1)
        probs = log_softmax.exp()
        actions = minibatch.actions.long().unsqueeze(-1)
        log_prob = log_softmax.gather(-1, actions).squeeze(-1)
        entropy = -(probs * log_softmax).sum(-1)
        grad_log_prob = policy_log_prob_grad(
            log_prob=log_prob,
            old_log_prob=minibatch.old_log_probs,
            advantages=minibatch.advantages,
            clip_coef=clip_coef,
        )
        # ∂ log π/∂u = onehot(a) − p;  −c_H ∂ mean H/∂u = (c_H / n) p (log p + H).
        grad_out = -probs * grad_log_prob.unsqueeze(-1)
        grad_out.scatter_add_(-1, actions, grad_log_prob.unsqueeze(-1))
        if ent_coef != 0.0:
            grad_out += (ent_coef / n) * probs * (log_softmax + entropy.unsqueeze(-1))
    else:
        log_std = agent.log_std
        inv_std = torch.exp(-log_std)
        z = (minibatch.actions - out) * inv_std
        log_prob = -(0.5 * z.pow(2) + log_std + 0.5 * LOG_2PI).sum(-1)
        grad_log_prob = policy_log_prob_grad(
            log_prob=log_prob,
            old_log_prob=minibatch.old_log_probs,
            advantages=minibatch.advantages,
            clip_coef=clip_coef,
        )
        weighted_z = grad_log_prob.unsqueeze(-1) * z
        grad_out = weighted_z * inv_std
        # ∂ log π/∂ log σ = z² − 1;  the entropy Σ (log σ + const) adds −c_H to each log σ.
        log_std_grad = grads.log_std
        assert log_std_grad is not None
        torch.sub((weighted_z * z).sum(0), grad_log_prob.sum(), out=log_std_grad)
        if ent_coef != 0.0:
            log_std_grad.sub_(ent_coef)
        entropy = (log_std + 0.5 * (1.0 + LOG_2PI)).sum()

    values, critic_inputs = mlp_forward_keeping(grads.critic, minibatch.obs)
    old_values, returns = minibatch.old_values, minibatch.returns
    if old_values.dim() == 1:
        old_values, returns = old_values.unsqueeze(-1), returns.unsqueeze(-1)
    grad_values = value_output_grad(
        values=values,
        old_values=old_values,
        returns=returns,
        clip_coef=clip_coef if clip_value_loss else None,
    )

    mlp_backward(grads.actor, actor_inputs, grad_out, grads.actor_weights, grads.actor_biases)
    mlp_backward(
        grads.critic,
        critic_inputs,
        grad_values * vf_coef,
        grads.critic_weights,
        grads.critic_biases,
    )
    return Forward(log_prob=log_prob, entropy=entropy, values=values)
