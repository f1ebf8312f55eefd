"""Synthetic batches and transform contexts for the tests of reward transforms (no environment stepped)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from core.config import PPOConfig
from core.envs.registry import describe_env
from core.rl.networks import ActorCritic
from core.rl.transform import ShapingBatch, TransformContext


def synthetic_context(
    env_id: str = "CartPole-v1", num_envs: int = 1, gamma: float = 0.99, num_steps: int = 32
) -> TransformContext:
    return TransformContext(
        ppo=PPOConfig(num_envs=num_envs, num_steps=num_steps, num_minibatches=4, gamma=gamma),
        env=describe_env(env_id),
        helper_names=("h",),
        gamma=gamma,
        gae_lambda=0.95,
        num_envs=num_envs,
        reward_clip=10.0,
        ent_coef=0.0,
        total_steps=1000,
        seed=0,
        device=torch.device("cpu"),
    )


def synthetic_batch(
    *,
    steps: int,
    envs: int,
    agent: ActorCritic,
    generator: torch.Generator,
    helper: torch.Tensor | None = None,
    terminated: torch.Tensor | None = None,
    truncated: torch.Tensor | None = None,
    episode_step: np.ndarray | None = None,
    dtype: torch.dtype = torch.float32,
    behaviour_offset: float = 0.05,
    primary_rewards: torch.Tensor | None = None,
) -> ShapingBatch:
    """A synthetic CartPole-shaped batch; ``next_obs[t] == obs[t + 1]`` wherever the episode goes on.

    ``behaviour_offset`` lowers the old log-probs by up to that much (0: the agent collected the batch itself);
    ``primary_rewards`` replaces the uniform random primary rewards.
    """
    obs_all = torch.randn(steps + 1, envs, agent.obs_dim, generator=generator, dtype=dtype)
    terminated = torch.zeros(steps, envs, dtype=dtype) if terminated is None else terminated
    truncated = torch.zeros(steps, envs, dtype=dtype) if truncated is None else truncated
    ended = ((terminated + truncated) > 0).to(dtype)
    next_obs = obs_all[1:].clone()
    final = torch.randn(steps, envs, agent.obs_dim, generator=generator, dtype=dtype)
    next_obs = torch.where(ended.bool().unsqueeze(-1), final, next_obs)
    obs = obs_all[:-1]
    if agent.discrete:
        actions = torch.randint(0, agent.action_dim, (steps, envs), generator=generator)
        features = torch.eye(agent.action_dim, dtype=dtype)[actions]
    else:
        actions = torch.randn(steps, envs, agent.action_dim, generator=generator, dtype=dtype)
        features = actions.clamp(-1, 1)
    with torch.no_grad():
        log_probs, _ = agent.log_prob_entropy(obs.flatten(0, 1), actions.flatten(0, 1))
        all_values = agent.values(obs.flatten(0, 1)).reshape(steps, envs, -1)
        all_next_values = agent.values(next_obs.flatten(0, 1)).reshape(steps, envs, -1)
    values, next_values = all_values[..., 0], all_next_values[..., 0]
    primary = agent.value_heads > 1
    if helper is None:
        helper = torch.randn(steps, envs, 1, generator=generator, dtype=dtype)
    experience = SimpleNamespace(
        episode_step=episode_step if episode_step is not None else np.zeros((steps, envs), np.int64)
    )
    return ShapingBatch(
        experience=experience,  # type: ignore[arg-type]  # only episode_step is read
        obs=obs,
        next_obs=next_obs,
        actions=actions,
        action_features=features,
        primary_rewards=torch.rand(steps, envs, generator=generator, dtype=dtype)
        if primary_rewards is None
        else primary_rewards,
        helper_rewards=helper,
        terminated=terminated,
        episode_ended=ended,
        # The behaviour policy differs a little from the agent's, as after PPO's epochs.
        log_probs=log_probs.reshape(steps, envs)
        - behaviour_offset * torch.rand(steps, envs, dtype=dtype),
        values=values,
        next_values=next_values,
        primary_values=all_values[..., 1] if primary else None,
        primary_next_values=all_next_values[..., 1] if primary else None,
    )
