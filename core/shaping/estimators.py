"""Sampled estimators of the implicit meta-gradient's pieces from PPO batches (docs/method.md, "Estimators").

All functions are pure and batch-shape agnostic (``[B]`` or ``[T, N]``). The learner composes them as

    # g_p on the NEXT batch, collected by the policy PPO's update produced (on-policy there: w = 1)
    w'     = importance_weights(log_prob=..., old_log_prob=...)
    g_p    = ∇_θ primary_surrogate(weights=w', primary_advantages=Â_p)        # Â_p standardised, detached
    # L(θ, φ) on the batch PPO just fitted: the update PPO really made, differentiable in φ
    r̃_φ    = scale_following_rewards(r_φ, reward_scale=s, ...)               # PPO's reward scaling, in graph
    A_φ    = shaped_advantages(shaped_rewards=r̃_φ, ..., learned_gamma=γ_φ)   # in-graph GAE
    Â_φ    = minibatch_standardised(A_φ, order=..., minibatch_size=...)      # PPO's per-minibatch statistics
    L      = clipped_inner_surrogate(log_prob=..., old_log_prob=..., advantages=Â_φ, clip_coef=ε, ...)
    ∇_θL   = implicit.gradient_with_graph(L, θ)
    result = implicit.implicit_gradient(outer_gradient=flatten(g_p),
                                        matvec=implicit.fisher_matvec(kl, θ),     # or negated_hessian_matvec
                                        mixed_vjp=implicit.hessian_phi_theta_vjp(∇_θL, φ),
                                        solve=implicit.make_linear_solver(...))

θ is the ACTOR's parameters only; r_p, r_h, the critics and old log-probs come from the batches.
``inner_surrogate`` (raw advantages, truncated importance weights, no clipping) is the surrogate of earlier
versions, kept as the ``outer_surrogate="raw"`` ablation: its mixed derivative rewards any change of φ that
makes PPO's step larger, whatever the primary return gains.
"""

from __future__ import annotations

import torch

from core.rl.ppo import clipped_surrogate_loss
from core.rl.returns import discounted_returns, gae_advantages

DEFAULT_MAX_IMPORTANCE_WEIGHT = 2.0
"""Truncation c of π_θ/π_old. After PPO's clipped epochs most ratios stay within 1 ± ε (ε = 0.2), so c = 2 binds
only on the few outliers that would dominate the variance (ACER truncates at 10, V-trace at 1)."""


def standardised_advantages(
    advantages: torch.Tensor, *, scale: bool = True, eps: float = 1e-8
) -> torch.Tensor:
    """Â = (A − mean A) / (std A + ε) over the whole batch, detached: the primary advantages of g_p.

    Centring matters for the meta-gradient: a raw A_p has a positive mean while the policy improves (V_p lags),
    and that bias pushes every helper toward "more reward". (The shaped advantages A_φ are standardised too, but
    inside the graph and per minibatch, as PPO does: ``minibatch_standardised``.) ``scale=False`` only centres
    (an unbiased baseline up to O(1/B); scaling divides g_p by std A_p, which with Adam on φ changes little).

    Args:
        advantages: ``[...]``, any batch shape; the statistics are over all entries.
        scale: divide by the (population) standard deviation.
        eps: guards a zero std.
    """
    advantages = advantages.detach()
    centred = advantages - advantages.mean()
    return centred / (advantages.std(correction=0) + eps) if scale else centred


def importance_weights(
    *,
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    max_weight: float | None = DEFAULT_MAX_IMPORTANCE_WEIGHT,
) -> torch.Tensor:
    """w_t with value min(ρ_t, c) and ∇_θ w_t = min(ρ_t, c) ∇_θ log π_θ(a_t|s_t), ρ_t = π_θ/π_old (Remark 1).

    Implemented as w = sg(min(ρ, c)) · exp(log π − sg(log π)), so every derivative order keeps the structure of
    ρ itself (∇²w = w (∇² log π + ∇ log π ∇ log πᵀ)) with ρ truncated: unlike ``clamp(ρ, max=c)``, a truncated
    sample still contributes its (capped) score instead of a zero gradient. With ``max_weight=None`` it is the
    plain ratio ρ. Used for g_p and inside the inner surrogate L, so g_p, H_θ and B see the same weights.

    Args:
        log_prob: log π_θ(a_t|s_t) at the current θ, with a graph to θ, ``[...]``.
        old_log_prob: log π_old(a_t|s_t) of the behaviour policy that collected the batch, ``[...]``.
        max_weight: c > 0, or None for no truncation.
    """
    if log_prob.shape != old_log_prob.shape:
        raise ValueError(
            f"log_prob {tuple(log_prob.shape)} and old_log_prob {tuple(old_log_prob.shape)} must match"
        )
    if max_weight is None:
        return torch.exp(log_prob - old_log_prob.detach())
    if max_weight <= 0:
        raise ValueError(f"max_weight must be > 0 or None, got {max_weight}")
    ratio = torch.exp(log_prob.detach() - old_log_prob.detach())
    return ratio.clamp(max=max_weight) * torch.exp(log_prob - log_prob.detach())


def primary_surrogate(*, weights: torch.Tensor, primary_advantages: torch.Tensor) -> torch.Tensor:
    """J̃_p(θ) = mean_t w_t Â_p,t, whose θ-gradient is the primary policy gradient g_p (Eq. (1)).

    Args:
        weights: ``importance_weights(...)``, ``[...]``, with a graph to θ.
        primary_advantages: Â_p from ``standardised_advantages`` (GAE on r_p with V_p and the TASK γ), ``[...]``.

    Returns:
        0-d tensor; ``flatten_tensors(torch.autograd.grad(it, θ))`` is g_p for ``implicit_gradient``.
    """
    if weights.shape != primary_advantages.shape:
        raise ValueError(
            f"weights {tuple(weights.shape)} and primary_advantages {tuple(primary_advantages.shape)} must match"
        )
    return (weights * primary_advantages.detach()).mean()


def shaped_advantages(
    *,
    shaped_rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    episode_ended: torch.Tensor,
    learned_gamma: torch.Tensor | float,
    gae_lambda: float,
) -> torch.Tensor:
    """A_φ = GAE(r_φ, V_φ; γ_φ, λ) inside the autograd graph, differentiable in φ.

    δ_t = r_φ,t + γ_φ (1 − term_t) V(s_{t+1}) − V(s_t);   A_t = δ_t + γ_φ λ (1 − end_t) A_{t+1}

    The critic values are detached (V_φ is trained separately on detached targets), so φ enters through r_φ and
    γ_φ only. Computed by a log-depth scan (``gae_advantages(..., parallel=True)``): the meta-gradient
    differentiates it twice, and a T-step Python loop would cost more than PPO's whole update.

    Args:
        shaped_rewards: r_φ, ``[T, N]``, with a graph to φ.
        values, next_values: V_φ(s_t) and V_φ of the observation reached (the final one at episode end), ``[T, N]``.
        terminated, episode_ended: ``[T, N]`` booleans; see ``core.rl.returns.gae_advantages``.
        learned_gamma: γ_φ, a 0-d tensor to keep the graph (or a float when γ is fixed).
        gae_lambda: λ.

    Returns:
        A_φ, ``[T, N]``, with a graph to φ.
    """
    return gae_advantages(
        parallel=True,
        rewards=shaped_rewards,
        values=values.detach(),
        next_values=next_values.detach(),
        terminated=terminated,
        episode_ended=episode_ended,
        gamma=learned_gamma,
        gae_lambda=gae_lambda,
    )


def inner_surrogate(
    *,
    weights: torch.Tensor,
    shaped_advantages: torch.Tensor,
    entropy: torch.Tensor | None = None,
    entropy_coef: float = 0.0,
) -> torch.Tensor:
    """L_raw(θ, φ) = mean_t w_t A_φ,t + c_H mean_t H[π_θ(·|s_t)]: the raw surrogate (the ``raw`` ablation).

    Raw advantages and no clipping: NOT the objective PPO maximises (``clipped_inner_surrogate`` is). Its mixed
    derivative B grows with the scale and the mean of A_φ, which PPO's step ignores, so it pushes positive
    constant helpers up and negative ones down (docs/method.md). Its θ-Hessian is
    E[A_φ w (∇² log π + ∇ log π ∇ log πᵀ)] + c_H ∇²H.

    Args:
        weights: ``importance_weights(...)``, ``[...]``, with a graph to θ.
        shaped_advantages: A_φ from ``shaped_advantages`` (graph to φ, not normalised), ``[...]``.
        entropy: per-sample policy entropy with a graph to θ, ``[...]``, or None.
        entropy_coef: c_H (PPO's ent_coef).

    Returns:
        0-d tensor with graphs to θ and φ; pass it to ``implicit.gradient_with_graph(L, θ)``.
    """
    if weights.shape != shaped_advantages.shape:
        raise ValueError(
            f"weights {tuple(weights.shape)} and shaped_advantages {tuple(shaped_advantages.shape)} must match"
        )
    surrogate = (weights * shaped_advantages).mean()
    if entropy is not None and entropy_coef != 0.0:
        surrogate = surrogate + entropy_coef * entropy.mean()
    return surrogate


def scale_following_rewards(
    shaped_rewards: torch.Tensor,
    *,
    reward_scale: float,
    episode_ended: torch.Tensor,
    gamma: float,
    reward_clip: float,
    eps: float = 1e-8,
) -> torch.Tensor:
    """r̃_φ = clip(r_φ · s · sg(σ_φ) / σ_φ, ±c): the reward PPO trained on, with its scaling differentiable.

    PPO divides its training reward by the running std of its discounted return (``ReturnScaler``) and clips it
    to ±c, so at the scaler's fixed point a reward multiplied by k > 0 trains exactly as before. σ_φ is the std
    over this batch of the discounted returns of r_φ (``core.rl.returns.discounted_returns``, task γ, as the
    scaler computes them); at the current φ the value is exactly PPO's s · r_φ, and the derivative carries the
    scaler's response: ∂/∂φ of (k r_φ) · s σ/(kσ) is zero. Without it the critic values (detached, fitted at the
    old scale) turn a pure rescaling into a change of A_φ, and z of a constant helper on CartPole drifts.

    Args:
        shaped_rewards: r_φ, ``[T, N]``, with a graph to φ.
        reward_scale: s, the scale PPO applied to this batch (1 when PPO does not scale rewards).
        episode_ended: ``[T, N]`` booleans.
        gamma: the discount of PPO's reward scaler (the task γ).
        reward_clip: c, PPO's clip of the scaled rewards.
        eps: guards a zero std (a batch of constant returns).

    Returns:
        r̃_φ, ``[T, N]``, with a graph to φ.
    """
    returns = discounted_returns(rewards=shaped_rewards, episode_ended=episode_ended, gamma=gamma)
    spread = returns.std(correction=0) + eps
    return (shaped_rewards * (reward_scale * spread.detach() / spread)).clamp(
        -reward_clip, reward_clip
    )


def minibatch_standardised(
    advantages: torch.Tensor, *, order: torch.Tensor, minibatch_size: int, eps: float = 1e-8
) -> torch.Tensor:
    """Â_t = (A_t − mean_m A) / (std_m A + ε) over the minibatch m holding t, inside the graph (as PPO does).

    PPO's update standardises each minibatch's advantages with that minibatch's mean and (Bessel-corrected)
    std, so its step does not depend on the scale or the mean of A_φ; differentiating anything else
    differentiates an update PPO does not make. ``order`` is a permutation of the flat batch split into
    consecutive minibatches, as one of PPO's epochs shuffles it.

    Args:
        advantages: A_φ, flat ``[B]``, with a graph to φ.
        order: ``[B]`` int64, a permutation of ``range(B)``.
        minibatch_size: PPO's minibatch size; must divide B. Below 2, A is returned unchanged (PPO skips it).
        eps: PPO's 1e-8.

    Returns:
        Â, ``[B]``, in the original order, with a graph to φ.
    """
    size = advantages.shape[0]
    if advantages.dim() != 1 or order.shape != (size,):
        raise ValueError(
            f"advantages must be flat [B] and order a [B] permutation, got {tuple(advantages.shape)} "
            f"and {tuple(order.shape)}"
        )
    if minibatch_size < 2:
        return advantages
    if size % minibatch_size:
        raise ValueError(f"minibatch_size {minibatch_size} does not divide the batch of {size}")
    groups = advantages[order].view(-1, minibatch_size)
    standardised = (groups - groups.mean(1, keepdim=True)) / (groups.std(1, keepdim=True) + eps)
    inverse = torch.empty_like(order)
    inverse[order] = torch.arange(size, device=order.device)
    return standardised.reshape(-1)[inverse]


def clipped_inner_surrogate(
    *,
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    clip_coef: float,
    entropy: torch.Tensor | None = None,
    entropy_coef: float = 0.0,
) -> torch.Tensor:
    """L(θ, φ) = mean_t min(ρ_t Â_t, clip(ρ_t, 1 ± ε) Â_t) + c_H mean_t H[π_θ(·|s_t)]: what PPO maximises.

    ρ_t = π_θ(a_t|s_t) / π_old(a_t|s_t), the full ratio PPO uses (no truncation); Â from
    ``minibatch_standardised``. With equal minibatches the mean over the batch is the mean of PPO's minibatch
    objectives. A sample whose ratio is clipped contributes no θ-gradient, hence nothing to H_θ or B: the
    meta-gradient sees the samples PPO's update could still move. The entropy bonus is part of the curvature,
    not of B (it does not depend on φ).

    Args:
        log_prob: log π_θ(a_t|s_t) with a graph to θ, ``[B]``.
        old_log_prob: log π_old(a_t|s_t) of the policy that collected the batch, ``[B]``.
        advantages: Â_φ with a graph to φ, ``[B]``.
        clip_coef: ε.
        entropy: per-sample entropy with a graph to θ, ``[B]``, or None.
        entropy_coef: c_H (PPO's ent_coef).

    Returns:
        0-d tensor with graphs to θ and φ.
    """
    if log_prob.shape != advantages.shape:
        raise ValueError(
            f"log_prob {tuple(log_prob.shape)} and advantages {tuple(advantages.shape)} must match"
        )
    loss, _, _ = clipped_surrogate_loss(
        log_prob=log_prob,
        old_log_prob=old_log_prob.detach(),
        advantages=advantages,
        clip_coef=clip_coef,
    )
    surrogate = -loss
    if entropy is not None and entropy_coef != 0.0:
        surrogate = surrogate + entropy_coef * entropy.mean()
    return surrogate
