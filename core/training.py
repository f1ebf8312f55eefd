"""The single entry point: ``train(config)`` yields events until the run finishes or the generator is closed."""

from __future__ import annotations

from collections.abc import Generator
from pathlib import Path

from core.config import TrainConfig
from core.events import Event
from core.methods import get_method
from core.rl.trainer import train_with_transform


def train(
    config: TrainConfig,
    resume_from: str | Path | None = None,
    *,
    episode_report_interval_s: float | None = None,
) -> Generator[Event, None, None]:
    """Train ``config.method`` on ``config.env_id``; yields Metrics per iteration, CheckpointSaved, RunFinished.

    Closing the generator (``events.close()``) stops training at the next event and releases the envs.
    ``resume_from``, a checkpoint this run saved, continues the run from there (the next event is the
    checkpoint's next iteration; see ``train_with_transform``). ``episode_report_interval_s`` (seconds)
    also yields episodes as they end, in EpisodesEnded events, rather than only with their iteration.

    Raises:
        ValueError: unknown method, or a method_config of the wrong type.
    """
    method = get_method(config.method)
    method_config = config.method_config
    if method_config is None:
        method_config = method.default_config()
    elif method.config_cls is None or not isinstance(method_config, method.config_cls):
        expected = method.config_cls.__name__ if method.config_cls else "None"
        raise ValueError(
            f"method {config.method!r} takes method_config of type {expected}, "
            f"got {type(method_config).__name__}"
        )
    return train_with_transform(
        config,
        lambda context: method.make_transform(context, method_config),
        resume_from,
        episode_report_interval_s=episode_report_interval_s,
    )
