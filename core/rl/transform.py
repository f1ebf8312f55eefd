"""The pluggable reward transform: what PPO trains on, decided by the method, never by PPO itself.

For every PPO iteration the loop calls, in this order: ``before_policy_update`` (the batch was just collected by the
current policy: a method may learn from it before scoring it, as the implicit learner measures its outer
gradient on fresh data), ``training_rewards`` (what PPO trains on), ``discount()``, PPO's own update, and
``after_policy_update`` (learn from the batch PPO just fitted: potentials, z_phi, ...). The primary reward is
recorded by the loop before any transform sees it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from core.config import PPOConfig, ppo_iterations
from core.envs.variables import EnvDescription
from core.rl.experience import ExperienceBatch
from core.rl.networks import ActorCritic


@dataclass(frozen=True, kw_only=True)
class TransformContext:
    """What a transform may know about the run when it is built."""

    env: EnvDescription
    helper_names: tuple[str, ...]
    gamma: float
    """The task discount."""
    gae_lambda: float
    num_envs: int
    reward_clip: float
    """PPO clips its scaled training reward to +-reward_clip."""
    ent_coef: float
    """PPO's entropy bonus coefficient (part of the inner objective)."""
    total_steps: int
    seed: int
    device: torch.device
    ppo: PPOConfig
    """PPO's hyperparameters: the update a meta-learner differentiates (clipping, minibatches, epochs, schedule)."""

    @property
    def num_iterations(self) -> int:
        """PPO iterations of the run (rollouts, rounded up), for schedules that follow PPO's."""
        return ppo_iterations(self.total_steps, self.ppo.batch_size)


@dataclass(frozen=True, kw_only=True)
class ShapingBatch:
    """A collected batch as torch tensors, flattened over time where the transform needs it, plus helper values.

    Shapes: ``[T, N]`` unless noted; ``obs`` ``[T, N, D]`` normalised; ``helper_rewards`` ``[T, N, K]``.
    """

    experience: ExperienceBatch
    """The numpy batch these tensors were made from."""
    obs: torch.Tensor
    next_obs: torch.Tensor
    actions: torch.Tensor
    """``[T, N]`` int64 or ``[T, N, A]`` float: as the policy sampled them."""
    action_features: torch.Tensor
    """``[T, N, F]``: one-hot for discrete actions, the clipped action for continuous ones (reward-model input)."""
    primary_rewards: torch.Tensor
    helper_rewards: torch.Tensor
    terminated: torch.Tensor
    episode_ended: torch.Tensor
    log_probs: torch.Tensor
    """log pi_old(a_t|s_t), from the policy that collected the batch."""
    values: torch.Tensor
    """V(s_t) of the PPO critic."""
    next_values: torch.Tensor
    """V(s_{t+1}) of the PPO critic (the real next state at episode ends)."""
    primary_values: torch.Tensor | None = None
    """V_p(s_t) of the agent's primary value head (transforms with ``primary_value_head``), else None."""
    primary_next_values: torch.Tensor | None = None
    """V_p(s_{t+1}) of that head, else None."""


class RewardTransform:
    """Plain PPO: train on the primary reward r_p, with the task discount. Methods subclass this."""

    primary_value_head: bool = False
    """Whether the agent's critic carries a second head V_p(s) of the primary return (task γ), trained by PPO's
    own minibatch steps on the targets ``primary_returns`` gives."""

    def __init__(self, context: TransformContext) -> None:
        self.context = context

    def primary_returns(self, batch: ShapingBatch) -> torch.Tensor | None:
        """``[T, N]`` targets of the primary value head for this batch (after ``before_policy_update``), or None."""
        del batch
        return None

    def training_rewards(self, batch: ShapingBatch) -> torch.Tensor:
        """The ``[T, N]`` reward PPO trains on (before PPO's reward scaling)."""
        return batch.primary_rewards

    def discount(self) -> float:
        """The discount PPO's GAE uses."""
        return self.context.gamma

    def normalisation_rewards(
        self, batch: ShapingBatch, training_rewards: torch.Tensor
    ) -> torch.Tensor:
        """The ``[T, N]`` rewards whose discounted return's running std scales the training reward (PPO's
        reward normalisation): the training rewards themselves, as gymnasium's NormalizeReward does."""
        del batch
        return training_rewards

    def before_policy_update(self, *, batch: ShapingBatch, agent: ActorCritic) -> dict[str, float]:
        """See a freshly collected batch (``agent`` is the policy that collected it) before it is scored;
        returns metrics (``shaping/...``)."""
        del batch, agent
        return {}

    def after_policy_update(
        self, *, batch: ShapingBatch, agent: ActorCritic, reward_scale: float
    ) -> dict[str, float]:
        """Learn from the batch after PPO has updated the policy; returns metrics (``shaping/...``)."""
        del batch, agent, reward_scale
        return {}

    def reward_terms(self, batch: ShapingBatch) -> dict[str, torch.Tensor]:
        """The learned parts of the reward per step, for inspection: ``helper_weight`` ``[T, N, K]`` (z_phi),
        ``bonus`` ``[T, N]`` (f_phi). Empty when the method learns neither."""
        del batch
        return {}

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint keeps of the transform (learned reward parameters)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        del state

    def training_state(self) -> dict[str, Any]:
        """Everything resuming the run needs of the transform: ``state_dict`` plus optimisers, running
        statistics, counters and generators. Methods with more state than their reward extend it."""
        return {"reward": self.state_dict()}

    def load_training_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`training_state` for a resumed run (whose envs start fresh episodes)."""
        self.load_state_dict(state["reward"])


class NaiveShaping(RewardTransform):
    """Naive shaping: r_p + sum_i r_h_i, every helper weight fixed at 1."""

    def training_rewards(self, batch: ShapingBatch) -> torch.Tensor:
        return batch.primary_rewards + batch.helper_rewards.sum(-1)

    def reward_terms(self, batch: ShapingBatch) -> dict[str, torch.Tensor]:
        return {"helper_weight": torch.ones_like(batch.helper_rewards)}


def one_hot_or_identity(env_actions: np.ndarray, env: EnvDescription) -> np.ndarray:
    """Reward-model action features ``[..., F]``: one-hot of a discrete action, the action itself otherwise."""
    if env.action_kind == "discrete":
        assert env.num_actions is not None
        return np.eye(env.num_actions, dtype=np.float32)[env_actions[..., 0].astype(np.int64)]
    return env_actions.astype(np.float32)
