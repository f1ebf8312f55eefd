"""LIRPG (Zheng et al. 2018): an intrinsic reward f_η learned through one differentiable look-ahead policy step.

PPO trains on the mixed reward r_mix = r_p + λ f_η (``mixed``) or λ f_η alone (``intrinsic_only``, their
LIRPG_In), with f_η(s, a) = tanh(MLP_η([s, a])) ∈ (−1, 1). After PPO's update, η takes one Adam step on

    θ'(η)  = θ − α ∇_θ L_mix(θ, η)                         (one look-ahead step, create_graph=True)
    L_ex   = L^CLIP(θ'(η); Â_ex)                            (extrinsic PPO loss at the look-ahead parameters)
    η     ← η − β Adam(∇_η L_ex)

where L_mix is PPO's clipped surrogate on A_mix = GAE(scaled, clipped r_mix; PPO's critic, task γ) computed in
the graph and standardised over the batch (as the reference implementation does, and as PPO's own update does),
and Â_ex = GAE(r_p; V_ex, task γ), standardised and detached, with its own extrinsic critic V_ex (the primary
value head ``ImplicitShaping`` uses too, trained by PPO's minibatch steps). The policy is π_θ'(a|s) by
``torch.func.functional_call``.

Differences from the reference implementation (Hwhitetooth/lirpg, TensorFlow PPO2), stated: it takes the
look-ahead inside every PPO minibatch with the Adam-preconditioned step; here it is one full-batch plain gradient
step after PPO's epochs, the same place the other learned-reward methods take their outer step, which keeps the
shared PPO loop unchanged. The defaults follow the reference's run_mujoco.py: β = 1e-4, α = PPO's 3e-4, λ = 1.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from core.baselines.configs import LirpgConfig, LirpgVariant
from core.rl.adam import Adam
from core.rl.networks import ActorCritic, mlp
from core.rl.ppo import clipped_surrogate_loss
from core.rl.returns import gae_advantages
from core.rl.transform import RewardTransform, ShapingBatch, TransformContext
from core.shaping.estimators import standardised_advantages
from core.shaping.primary_critic import PrimaryCritic, PrimaryTargets

# -- the math --------------------------------------------------------------------------------------------------


def mixed_rewards(
    *,
    primary_rewards: torch.Tensor,
    intrinsic_rewards: torch.Tensor,
    variant: LirpgVariant,
    intrinsic_coef: float,
) -> torch.Tensor:
    """r_mix = r_p + λ f (mixed) or λ f (intrinsic_only), ``[T, N]``; keeps f's graph."""
    if variant == "mixed":
        return primary_rewards + intrinsic_coef * intrinsic_rewards
    return intrinsic_coef * intrinsic_rewards


class _PolicyLogProb(nn.Module):
    """log π_θ(a|s) as a module's forward, so ``functional_call`` can evaluate it at other parameters."""

    def __init__(self, agent: ActorCritic) -> None:
        super().__init__()
        self.agent = agent

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.agent.log_prob_entropy(obs, actions)[0]


def policy_parameter_dict(agent: ActorCritic) -> dict[str, torch.Tensor]:
    """θ by name as ``functional_call`` on ``_PolicyLogProb(agent)`` expects it (actor and log std only)."""
    policy = {id(p) for p in agent.policy_parameters()}
    return {f"agent.{name}": p for name, p in agent.named_parameters() if id(p) in policy}


def lookahead_extrinsic_loss(
    *,
    agent: ActorCritic,
    batch: ShapingBatch,
    training_rewards: torch.Tensor,
    extrinsic_advantages: torch.Tensor,
    reward_scale: float,
    reward_clip: float,
    gamma: float,
    gae_lambda: float,
    clip_coef: float,
    ent_coef: float,
    step_size: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """L_ex(θ'(η)) with θ' = θ − α ∇_θ L_mix(θ, η): the loss whose η-gradient is LIRPG's meta-gradient.

    L_mix(θ, η) = L^CLIP(θ; std(A_mix(η))) − c_H mean H[π_θ],  A_mix = GAE(clip(r_mix · scale); V, γ, λ);
    L_ex(θ')    = L^CLIP(θ'; Â_ex), both with ρ = π/π_old on the batch's actions.

    Args:
        agent: the actor-critic at θ (after PPO's update); its critic values come from ``batch``.
        batch: the collected batch (normalised obs, actions, old log-probs, PPO critic values, termination flags).
        training_rewards: r_mix with a graph to η, ``[T, N]``.
        extrinsic_advantages: Â_ex, standardised and detached, ``[T, N]``.
        reward_scale: the scale PPO applied to this batch's training rewards.
        reward_clip: PPO's clip of the scaled rewards.
        gamma, gae_lambda: the GAE of PPO (task γ).
        clip_coef: surrogate clipping ε.
        ent_coef: PPO's entropy coefficient (part of L_mix).
        step_size: α.

    Returns:
        (L_ex as a 0-d tensor with a graph to η, stats).
    """
    obs, actions = batch.obs.flatten(0, 1), batch.actions.flatten(0, 1)
    old_log_probs = batch.log_probs.flatten().detach()
    mixed_advantages = gae_advantages(
        rewards=(training_rewards * reward_scale).clamp(-reward_clip, reward_clip),
        values=batch.values.detach(),
        next_values=batch.next_values.detach(),
        terminated=batch.terminated,
        episode_ended=batch.episode_ended,
        gamma=gamma,
        gae_lambda=gae_lambda,
    ).flatten()
    mixed_advantages = (mixed_advantages - mixed_advantages.mean()) / (
        mixed_advantages.std() + 1e-8
    )
    theta = policy_parameter_dict(agent)
    log_prob, entropy = agent.log_prob_entropy(obs, actions)
    mixed_loss, _, _ = clipped_surrogate_loss(
        log_prob=log_prob,
        old_log_prob=old_log_probs,
        advantages=mixed_advantages,
        clip_coef=clip_coef,
    )
    mixed_loss = mixed_loss - ent_coef * entropy.mean()
    gradients = torch.autograd.grad(
        mixed_loss,
        list(theta.values()),
        create_graph=True,
        allow_unused=True,
        materialize_grads=True,
    )
    lookahead = {
        name: param - step_size * grad
        for (name, param), grad in zip(theta.items(), gradients, strict=True)
    }
    new_log_prob = torch.func.functional_call(_PolicyLogProb(agent), lookahead, (obs, actions))
    extrinsic_loss, approx_kl, clip_fraction = clipped_surrogate_loss(
        log_prob=new_log_prob,
        old_log_prob=old_log_probs,
        advantages=extrinsic_advantages.flatten().detach(),
        clip_coef=clip_coef,
    )
    stats = {
        "mixed_loss": float(mixed_loss.detach()),
        "lookahead_approx_kl": float(approx_kl),
        "lookahead_clip_fraction": float(clip_fraction),
    }
    return extrinsic_loss, stats


# -- the transform ---------------------------------------------------------------------------------------------


class LirpgShaping(RewardTransform):
    """PPO on r_p + λ f_η (or λ f_η); η learned through a differentiable look-ahead step after every update."""

    primary_value_head = True

    def __init__(self, context: TransformContext, config: LirpgConfig) -> None:
        super().__init__(context)
        self.config = config
        env = context.env
        feature_dim = env.num_actions if env.action_kind == "discrete" else env.action_dim
        assert feature_dim is not None
        self.intrinsic_net = mlp(
            env.obs_dim + feature_dim,
            config.intrinsic_hidden_sizes,
            1,
            activation="tanh",
            out_gain=1.0,
        ).to(context.device)
        # Adam's default eps: the meta-gradient scales with α (about 1e-4 here), and eps = 1e-5 would damp it.
        self.intrinsic_optimizer = Adam(
            self.intrinsic_net.parameters(), lr=config.intrinsic_learning_rate
        )
        self.primary_critic = PrimaryCritic(context)
        self.targets: PrimaryTargets | None = None

    def intrinsic_rewards(self, batch: ShapingBatch) -> torch.Tensor:
        """f_η(s, a) = tanh(MLP_η([s, a])), ``[T, N]``, with a graph to η."""
        inputs = torch.cat([batch.obs, batch.action_features], -1)
        return torch.tanh(self.intrinsic_net(inputs).squeeze(-1))

    def training_rewards(self, batch: ShapingBatch) -> torch.Tensor:
        """r_p + λ f_η (mixed) or λ f_η (intrinsic_only)."""
        return mixed_rewards(
            primary_rewards=batch.primary_rewards,
            intrinsic_rewards=self.intrinsic_rewards(batch),
            variant=self.config.lirpg_variant,
            intrinsic_coef=self.config.intrinsic_coef,
        )

    def primary_returns(self, batch: ShapingBatch) -> torch.Tensor | None:
        """The extrinsic λ-returns of the batch: the targets of V_ex, PPO's second value head."""
        if self.targets is None:
            self.targets = self.primary_critic.targets(batch)
        return self.targets.returns

    def after_policy_update(
        self, *, batch: ShapingBatch, agent: ActorCritic, reward_scale: float
    ) -> dict[str, float]:
        context = self.context
        # 1. Extrinsic advantages from V_ex and the task γ (r_p scaled by its own return std, as V_ex is fit).
        targets = self.targets if self.targets is not None else self.primary_critic.targets(batch)
        self.targets = None
        # 2. The meta-gradient through one look-ahead step, and one Adam step on η.
        intrinsic = self.intrinsic_rewards(batch)
        training_rewards = mixed_rewards(
            primary_rewards=batch.primary_rewards,
            intrinsic_rewards=intrinsic,
            variant=self.config.lirpg_variant,
            intrinsic_coef=self.config.intrinsic_coef,
        )
        loss, lookahead_stats = lookahead_extrinsic_loss(
            agent=agent,
            batch=batch,
            training_rewards=training_rewards,
            extrinsic_advantages=standardised_advantages(targets.advantages),
            reward_scale=reward_scale,
            reward_clip=context.reward_clip,
            gamma=context.gamma,
            gae_lambda=context.gae_lambda,
            clip_coef=self.config.lookahead_clip_coef,
            ent_coef=context.ent_coef,
            step_size=self.config.lookahead_learning_rate,
        )
        eta = list(self.intrinsic_net.parameters())
        gradients = torch.autograd.grad(loss, eta, allow_unused=True, materialize_grads=True)
        self.intrinsic_optimizer.zero_grad(set_to_none=True)
        for param, grad in zip(eta, gradients, strict=True):
            param.grad = grad
        self.intrinsic_optimizer.step()
        critic_stats = targets.explained_variance()
        grad_norm = torch.linalg.vector_norm(torch.cat([g.reshape(-1) for g in gradients]))
        return critic_stats | {
            "shaping/intrinsic_reward_mean": float(intrinsic.detach().mean()),
            "shaping/intrinsic_reward_std": float(intrinsic.detach().std()),
            "shaping/lookahead_extrinsic_loss": float(loss.detach()),
            "shaping/meta_gradient_norm": float(grad_norm),
            "shaping/lookahead_approx_kl": lookahead_stats["lookahead_approx_kl"],
        }

    def state_dict(self) -> dict[str, Any]:
        return {
            "intrinsic_net": self.intrinsic_net.state_dict(),
            "variant": self.config.lirpg_variant,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.intrinsic_net.load_state_dict(state["intrinsic_net"])

    def training_state(self) -> dict[str, Any]:
        return {
            **super().training_state(),
            "optimizer": self.intrinsic_optimizer.state_dict(),
            "primary_scaler": self.primary_critic.scaler.state_dict(),
        }

    def load_training_state(self, state: dict[str, Any]) -> None:
        super().load_training_state(state)
        self.intrinsic_optimizer.load_state_dict(state["optimizer"])
        self.primary_critic.scaler.load_state_dict(state["primary_scaler"])
