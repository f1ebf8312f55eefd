"""V_p, the primary-return critic of the meta-learners: the outer objective's advantages under the TASK discount.

Never the learned γ_φ: that biases the meta-gradient toward myopic policies (Bonnet et al. 2022; docs/method.md).
V_p is the second value head of the agent's critic (``ActorCritic(value_heads=2)``), trained by PPO's own
minibatch steps with the same loss, clip, weight and learning-rate schedule as PPO's critic: a critic that lagged
PPO's would hand the outer step advantages of lower quality than the ones the inner step used. This module turns
the head's values into the advantages and regression targets of one batch.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from core.rl.normalization import ReturnScaler
from core.rl.ppo import explained_variance
from core.rl.returns import gae_advantages
from core.rl.transform import ShapingBatch, TransformContext


class PrimaryTargets(NamedTuple):
    """GAE of one batch on the primary reward, all ``[T, N]`` and detached."""

    advantages: torch.Tensor
    """A_p = GAE(r_p, V_p; task γ, λ), r_p scaled by the running std of its own discounted return."""
    returns: torch.Tensor
    """λ-returns A_p + V_p(s): the regression targets of the V_p head."""
    values: torch.Tensor
    """V_p(s_t) when the batch was collected."""

    def explained_variance(self) -> dict[str, float]:
        """``shaping/primary_explained_variance`` of V_p on this batch (SB3's diagnostic), if defined."""
        explained = explained_variance(self.values.flatten(), self.returns.flatten())
        return {} if explained != explained else {"shaping/primary_explained_variance": explained}


class PrimaryCritic:
    """Primary advantages and targets from the V_p head; r_p scaled as PPO scales its own training reward."""

    def __init__(self, context: TransformContext) -> None:
        self.context = context
        # r_p is scaled by the running std of its own discounted return, so V_p regresses targets of order 1.
        self.scaler = ReturnScaler(context.num_envs, enabled=True, gamma=context.gamma)

    def targets(self, batch: ShapingBatch) -> PrimaryTargets:
        """A_p, the λ-returns and V_p(s) of a batch. Call once per batch: it folds r_p into the scaler."""
        if batch.primary_values is None or batch.primary_next_values is None:
            raise ValueError(
                "the batch carries no primary values: build the agent with value_heads=2"
            )
        scale = self.scaler.observe(
            batch.primary_rewards.double().cpu().numpy(), batch.episode_ended.cpu().numpy()
        )
        values = batch.primary_values.detach()
        with torch.no_grad():
            advantages = gae_advantages(
                rewards=batch.primary_rewards * scale,
                values=values,
                next_values=batch.primary_next_values.detach(),
                terminated=batch.terminated,
                episode_ended=batch.episode_ended,
                gamma=self.context.gamma,
                gae_lambda=self.context.gae_lambda,
            )
        return PrimaryTargets(advantages=advantages, returns=advantages + values, values=values)
