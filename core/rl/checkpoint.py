"""Checkpoints: the policy, its observation statistics and the method's learned reward, loadable to act."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.config import TrainConfig
from core.rl.networks import ActorCritic
from core.rl.normalization import ObservationNormalizer

CHECKPOINT_FORMAT = "rewardlab-checkpoint/1"


def save_checkpoint(
    path: Path,
    *,
    config: TrainConfig,
    agent: ActorCritic,
    normalizer: ObservationNormalizer,
    transform_state: dict[str, Any],
    env_steps: int,
) -> Path:
    """Write a checkpoint atomically (temporary file, then rename) and return its path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": _config_to_dict(config),
        "env_steps": env_steps,
        "agent": {
            "state_dict": agent.state_dict(),
            "obs_dim": agent.obs_dim,
            "action_dim": agent.action_dim,
            "discrete": agent.discrete,
            "value_heads": agent.value_heads,
            "hidden_sizes": list(config.ppo.hidden_sizes),
            "activation": config.ppo.activation,
        },
        "obs_normalizer": {
            "enabled": normalizer.enabled,
            "clip": normalizer.clip,
            "stats": normalizer.stats.state_dict(),
        },
        "transform": transform_state,
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def _config_to_dict(config: TrainConfig) -> dict[str, Any]:
    data = dataclasses.asdict(config)
    if config.method_config is not None:
        data["method_config"] = dataclasses.asdict(config.method_config)
    return data


class Policy:
    """A loaded policy: raw observations in, environment actions out, exactly as during training."""

    def __init__(
        self, agent: ActorCritic, normalizer: ObservationNormalizer, payload: dict[str, Any]
    ) -> None:
        self.agent = agent
        self.normalizer = normalizer
        self.payload = payload
        self._numpy_policy = agent.numpy_policy()

    @property
    def env_id(self) -> str:
        return str(self.payload["config"]["env_id"])

    @property
    def env_steps(self) -> int:
        return int(self.payload["env_steps"])

    def act(
        self, obs: np.ndarray, *, deterministic: bool = True, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Actions for ``[B, D]`` raw observations (the Gaussian mean when deterministic)."""
        normalized = self.normalizer.normalize(np.asarray(obs, dtype=np.float64))
        return self._numpy_policy.act(
            normalized,
            rng if rng is not None else np.random.default_rng(0),
            deterministic=deterministic,
        )


def load_policy(path: str | Path) -> Policy:
    """Load a checkpoint written by :func:`save_checkpoint`."""
    payload = torch.load(Path(path), map_location="cpu", weights_only=False)
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a RewardLab checkpoint (format {payload.get('format')!r})")
    spec = payload["agent"]
    agent = ActorCritic(
        obs_dim=spec["obs_dim"],
        action_dim=spec["action_dim"],
        discrete=spec["discrete"],
        hidden_sizes=spec["hidden_sizes"],
        activation=spec["activation"],
        value_heads=spec.get("value_heads", 1),
    )
    agent.load_state_dict(spec["state_dict"])
    norm_spec = payload["obs_normalizer"]
    normalizer = ObservationNormalizer(
        spec["obs_dim"], enabled=norm_spec["enabled"], clip=norm_spec["clip"]
    )
    normalizer.stats.load_state_dict(norm_spec["stats"])
    return Policy(agent, normalizer, payload)
