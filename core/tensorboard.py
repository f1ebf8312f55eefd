"""Training events as TensorBoard event files, with Stable-Baselines3's key names where one exists.

    writer = TensorBoardWriter("tb/hopper")
    for event in core.train(config):
        writer.write(event)
    writer.close()

The x axis is env steps (SB3's ``num_timesteps``). ``rollout/ep_rew_mean`` is the true (primary) return, as
RewardLab's ``rollout/episode_return`` is; every finished episode is also a point of ``episode/return`` and
``episode/length``. Needs the ``tensorboard`` package (``pip install rewardlab[tensorboard]``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from core.events import Episode, EpisodesEnded, Event, Metrics, RunFinished

SB3_KEYS: Mapping[str, tuple[str, float]] = {
    "rollout/episode_return": ("rollout/ep_rew_mean", 1.0),
    "rollout/episode_length": ("rollout/ep_len_mean", 1.0),
    "time/steps_per_second": ("time/fps", 1.0),
    "time/elapsed_seconds": ("time/time_elapsed", 1.0),
    "train/policy_loss": ("train/policy_gradient_loss", 1.0),
    "train/entropy": ("train/entropy_loss", -1.0),  # SB3 logs the entropy term of the loss: -H
}
"""RewardLab key -> (SB3's key, factor). Keys SB3 shares (``train/value_loss``, ``train/approx_kl``,
``train/clip_fraction``, ``train/explained_variance``, ``train/learning_rate``) and keys it has no word for
(``shaping/...``, per-helper weights) are written under their own names."""


def tensorboard_key(key: str, value: float) -> tuple[str, float]:
    """The TensorBoard tag and value for one of core's metric values."""
    name, factor = SB3_KEYS.get(key, (key, 1.0))
    return name, value * factor


class TensorBoardWriter:
    """Writes core's events to ``logdir`` as they come (flushed every ``flush_secs`` by TensorBoard)."""

    def __init__(self, logdir: str | Path, *, flush_secs: int = 10) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as error:  # torch's writer needs the tensorboard package
            raise ImportError(
                "writing TensorBoard files needs the tensorboard package: pip install 'rewardlab[tensorboard]'"
            ) from error
        self.logdir = Path(logdir)
        self._writer = SummaryWriter(log_dir=str(self.logdir), flush_secs=flush_secs)

    def write(self, event: Event) -> None:
        if isinstance(event, Metrics):
            self.write_scalars(event.env_steps, event.values)
            self.write_episodes(event.episodes)
        elif isinstance(event, EpisodesEnded):
            self.write_episodes(event.episodes)
        elif isinstance(event, RunFinished):
            self._writer.flush()

    def write_scalars(self, step: int, values: Mapping[str, float]) -> None:
        for key, value in values.items():
            tag, scaled = tensorboard_key(key, float(value))
            self._writer.add_scalar(tag, scaled, global_step=step)

    def write_series(self, key: str, steps: Iterable[int], values: Iterable[float]) -> None:
        """A whole stored series (``episode/return`` and ``episode/length`` included), point by point."""
        for step, value in zip(steps, values, strict=True):
            tag, scaled = tensorboard_key(key, float(value))
            self._writer.add_scalar(tag, scaled, global_step=int(step))

    def write_episodes(self, episodes: Iterable[Episode]) -> None:
        for episode in episodes:
            self._writer.add_scalar("episode/return", episode.episode_return, episode.env_steps)
            self._writer.add_scalar("episode/length", episode.length, episode.env_steps)

    def write_text(self, tag: str, text: str) -> None:
        self._writer.add_text(tag, text)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> TensorBoardWriter:
        return self

    def __exit__(self, *_: Any) -> None:
        self.close()
