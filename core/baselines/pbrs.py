"""Dynamic potential-based reward shaping (Devlin & Kudenko 2012) with a potential built from the helper.

F_t = γ Φ(s_{t+1}, t+1) − Φ(s_t, t), and PPO trains on r_p + F. The potential is time-varying ("dynamic"):

    Φ(s_t, t) = r_h,t−1 = Σ_i r_h,i(s_{t−1}, a_{t−1}, s_t),   Φ(s_0, 0) = 0,   Φ(terminal) = 0,

the helper paid on the transition that ARRIVED in s_t. This is a function of the state reached and the time step
(the helper of the paper's experiments reads the last action, which is part of the history at time t), it needs no
look-ahead, so it is available at every step of a batch, including the last one and a time-limit truncation,
which bootstraps through Φ(s_T, T) = r_h,T−1. The first row of a batch takes r_h,t−1 from the previous batch
(carried per env). Along an episode the shaping telescopes exactly: Σ_{t<T} γ^t F_t = γ^T Φ(s_T, T) − Φ(s_0, 0),
so it leaves the optimal policy unchanged; whatever it helps, it helps through the temporal shape of the reward
(F_t = γ r_h,t − r_h,t−1), not its sum, which is the limit of potential-based shaping the paper cites
(Wiewiora 2003).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from core.baselines.potentials import PotentialShaping
from core.rl.networks import ActorCritic
from core.rl.transform import ShapingBatch, TransformContext


def arrival_potentials(
    *, helper: torch.Tensor, episode_step: torch.Tensor, previous_helper: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Φ(s_t, t) = r_h,t−1 (0 at an episode's first step) and Φ(s_{t+1}, t+1) = r_h,t, each ``[T, N]``.

    Args:
        helper: r_h,t summed over helpers, ``[T, N]``.
        episode_step: t within the episode, ``[T, N]`` (0 where an episode starts).
        previous_helper: r_h of the step before row 0 in each env (the previous batch's last row), ``[N]``.

    Returns:
        (potentials, next_potentials); the terminal potential is applied by ``potential_based_shaping``.
    """
    if helper.shape != episode_step.shape or previous_helper.shape != helper.shape[1:]:
        raise ValueError(
            f"helper {tuple(helper.shape)}, episode_step {tuple(episode_step.shape)} and previous_helper "
            f"{tuple(previous_helper.shape)} must be [T, N], [T, N] and [N]"
        )
    arrived_with = torch.cat([previous_helper.unsqueeze(0), helper[:-1]], 0)
    potentials = torch.where(episode_step == 0, torch.zeros_like(helper), arrived_with)
    return potentials, helper


class DynamicPBRS(PotentialShaping):
    """PPO on r_p + γ Φ(s', t+1) − Φ(s, t) with the arrival potential Φ(s_t, t) = r_h,t−1 (no parameters)."""

    def __init__(self, context: TransformContext) -> None:
        super().__init__(context)
        self.previous_helper = torch.zeros(context.num_envs, device=context.device)
        """Σ_i r_h,i of each env's last step in the previous batch (the potential of row 0)."""

    def potentials(self, batch: ShapingBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """Φ(s_t, t) = r_h,t−1 and Φ(s_{t+1}, t+1) = r_h,t: F_t = γ (1 − term_t) r_h,t − r_h,t−1."""
        helper = batch.helper_rewards.sum(-1)
        episode_step = torch.as_tensor(
            np.asarray(batch.experience.episode_step), device=helper.device
        )
        return arrival_potentials(
            helper=helper, episode_step=episode_step, previous_helper=self.previous_helper
        )

    def after_policy_update(
        self, *, batch: ShapingBatch, agent: ActorCritic, reward_scale: float
    ) -> dict[str, float]:
        del agent, reward_scale
        shaping, potentials = self.shaping(batch)
        # The next batch's first potential: the helper of this batch's last step (unless it ended there,
        # where the next row starts an episode and its potential is 0 anyway).
        self.previous_helper = batch.helper_rewards.sum(-1)[-1].clone()
        return {
            "shaping/potential_mean": float(potentials.mean()),
            "shaping/shaping_reward_mean": float(shaping.mean()),
        }

    def state_dict(self) -> dict[str, Any]:
        return {"previous_helper": self.previous_helper.cpu()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.previous_helper = state["previous_helper"].to(self.context.device)
