"""Checkpoints: the policy, its observation statistics and the method's learned reward, loadable to act."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.config import TrainConfig, config_to_dict, json_ready
from core.envs.registry import describe_env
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
    training_state: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (temporary file, then rename) and return its path; temporary files that
    earlier writes cut short left in the same folder are removed.

    ``training_state`` is what resuming needs beyond acting (:func:`load_training_state` reads it back).
    Every value is a tensor or a plain Python value, so the file loads with ``weights_only=True``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": config_to_dict(config),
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
            "stats": _tensors(normalizer.stats.state_dict()),
        },
        "transform": transform_state,
    }
    if training_state is not None:
        payload["training_state"] = _tensors(training_state)
    tmp = path.with_suffix(path.suffix + ".tmp")
    # A write cut short (a killed worker, a full disk) leaves its temporary file; the folder has one writer, the
    # run, so any other temporary file in it is such a leftover.
    for stale in path.parent.glob(f"*{path.suffix}.tmp"):
        if stale != tmp:
            stale.unlink(missing_ok=True)
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def _tensors(value: Any) -> Any:
    """numpy arrays (in nested dicts and lists) as tensors and numpy scalars as Python numbers:
    ``torch.load(weights_only=True)`` refuses numpy objects."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.copy())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _tensors(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_tensors(v) for v in value)
    return value


RESUME_CONFIG_IGNORED = ("run_dir", "checkpoint_every_steps", "device", "torch_threads")
"""Config fields a resumed run may change: where and how often it saves, and where it computes."""


def load_training_state(path: str | Path, config: TrainConfig) -> dict[str, Any]:
    """The training state of a checkpoint, for resuming ``config``'s run from it.

    Raises:
        ValueError: the file is not a checkpoint, holds no training state (written before resuming
            existed), or belongs to a run with another configuration (named field by field).
    """
    payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a RewardLab checkpoint")
    state: dict[str, Any] | None = payload.get("training_state")
    if state is None:
        raise ValueError(f"{path}: the checkpoint holds no training state to resume from")
    saved = {k: v for k, v in payload["config"].items() if k not in RESUME_CONFIG_IGNORED}
    wanted = {k: v for k, v in config_to_dict(config).items() if k not in RESUME_CONFIG_IGNORED}
    differ = sorted(
        k
        for k in saved.keys() | wanted.keys()
        if json_ready(saved.get(k)) != json_ready(wanted.get(k))
    )
    if differ:
        raise ValueError(
            f"{path}: the checkpoint was written by a run with a different {', '.join(differ)}"
        )
    return state


def checkpoint_resumable(path: str | Path) -> bool:
    """Whether ``path`` is a checkpoint a run can resume from (it exists and holds a training state)."""
    try:
        payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError):
        return False
    return (
        isinstance(payload, dict)
        and payload.get("format") == CHECKPOINT_FORMAT
        and payload.get("training_state") is not None
    )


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

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        *,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """Stable-Baselines3's ``predict``: ``(action, None)`` for one observation ``[D]`` or a batch
        ``[B, D]`` (``state`` and ``episode_start`` are accepted for its signature; the policy has no memory).
        Actions are what the env takes: an index for a discrete space, the action clipped to a box's bounds."""
        del state, episode_start
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        actions = self.act(obs[None] if single else obs, deterministic=deterministic)
        if self.agent.discrete:
            actions = actions.astype(np.int64)
        else:
            low, high = self.action_bounds
            actions = np.clip(actions, low, high)
        return (actions[0] if single else actions), None

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box's bounds the run's env has (continuous actions)."""
        description = describe_env(self.env_id)
        return (
            np.asarray(description.action_low, dtype=np.float64),
            np.asarray(description.action_high, dtype=np.float64),
        )


def load_policy(path: str | Path) -> Policy:
    """Load a checkpoint written by :func:`save_checkpoint` (tensors and plain values only: nothing in the
    file is unpickled as code, so a checkpoint from elsewhere is safe to load)."""
    payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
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
