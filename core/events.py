"""The events ``core.train`` yields: small, frozen and JSON-ready (plain numbers and strings only)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

METRIC_KEYS: tuple[str, ...] = (
    # rollout/: episodes that ended during the iteration. episode_return is always the PRIMARY return, true and
    # undelayed, whatever the agent trains on.
    "rollout/episode_return",
    "rollout/episode_length",
    "rollout/shaped_return",
    "rollout/episodes",
    "rollout/primary_reward_mean",
    "rollout/training_reward_mean",
    # train/: the PPO update.
    "train/policy_loss",
    "train/value_loss",
    "train/entropy",
    "train/approx_kl",
    "train/clip_fraction",
    "train/explained_variance",
    "train/primary_value_loss",
    "train/learning_rate",
    "train/reward_scale",
    # shaping/: the reward model (Eq. 4) and the outer step (Eq. 7).
    "shaping/bonus_reward_mean",
    "shaping/bonus_reward_std",
    "shaping/bonus_bound",
    "shaping/learned_gamma",
    "shaping/implicit_grad_norm",
    "shaping/implicit_grad_clipped",
    "shaping/u_norm",
    "shaping/outer_gradient_norm",
    "shaping/solver_residual",
    "shaping/solver_iterations",
    "shaping/negative_curvature",
    "shaping/meta_gradient_cosine",
    "shaping/regulariser",
    "shaping/primary_explained_variance",
    "shaping/potential_mean",
    "shaping/potential_td_error",
    "shaping/shaping_reward_mean",
    # shaping/: the LIRPG baseline (core/baselines/lirpg.py).
    "shaping/intrinsic_reward_mean",
    "shaping/intrinsic_reward_std",
    "shaping/lookahead_extrinsic_loss",
    "shaping/lookahead_approx_kl",
    "shaping/meta_gradient_norm",
    # time/
    "time/steps_per_second",
    "time/elapsed_seconds",
)
"""Every key a Metrics event may carry, apart from the per-helper keys below."""

HELPER_NONFINITE_KEY = "shaping/helper_nonfinite"
"""Per helper: steps whose value was NaN or infinite (and became 0) in an iteration."""

PER_HELPER_METRIC_KEYS: tuple[str, ...] = (
    "shaping/helper_weight_mean",
    "shaping/helper_weight_std",
    "shaping/helper_weight_p10",
    "shaping/helper_weight_p90",
    "shaping/helper_weight_flipped_fraction",
    "shaping/helper_weight_gradient",
    "shaping/helper_reward_mean",
    HELPER_NONFINITE_KEY,
    "shaping/helper_clipped",
)
"""Per-helper keys, written ``f"{key}/{helper_name}"`` (``shaping/helper_weight_mean/upright``)."""


def helper_metric_key(key: str, helper_name: str) -> str:
    """The metric key of a per-helper quantity."""
    if key not in PER_HELPER_METRIC_KEYS:
        raise ValueError(f"{key!r} is not a per-helper metric key")
    return f"{key}/{helper_name}"


def is_metric_key(key: str) -> bool:
    """True for keys in METRIC_KEYS and for per-helper keys ``<per-helper key>/<helper name>``."""
    if key in METRIC_KEYS:
        return True
    prefix, _, name = key.rpartition("/")
    return prefix in PER_HELPER_METRIC_KEYS and bool(name)


@dataclass(frozen=True, kw_only=True)
class Episode:
    """One finished episode: its true (primary, undelayed) return."""

    env_steps: int
    """Total env steps of the run when the episode ended."""
    episode_return: float
    length: int


@dataclass(frozen=True, kw_only=True)
class Metrics:
    """Scalars measured after one training iteration."""

    iteration: int
    env_steps: int
    values: Mapping[str, float]
    """Keys from METRIC_KEYS (and per-helper keys); plain floats."""
    episodes: tuple[Episode, ...] = ()
    """The episodes that ended during the iteration, at full resolution: all of them, less those an
    :class:`EpisodesEnded` event already carried (so each episode is in exactly one event). The
    ``rollout/`` values are over all of the iteration's episodes either way."""
    kind: str = field(default="metrics", init=False)


@dataclass(frozen=True, kw_only=True)
class EpisodesEnded:
    """Episodes that ended while an iteration was still collecting its batch, reported before the iteration's
    Metrics event (only when ``train`` is asked to, with ``episode_report_interval_s``): a dashboard then
    shows a run's first returns within milliseconds of its start instead of after a whole PPO iteration."""

    iteration: int
    """The iteration collecting when the episodes ended (its Metrics event comes later)."""
    env_steps: int
    """Total env steps of the run when the event was yielded (that of its last episode)."""
    episodes: tuple[Episode, ...]
    kind: str = field(default="episodes", init=False)


@dataclass(frozen=True, kw_only=True)
class CheckpointSaved:
    """A checkpoint (policy + normalisation statistics + reward model) was written."""

    env_steps: int
    path: str
    kind: str = field(default="checkpoint", init=False)


@dataclass(frozen=True, kw_only=True)
class RunFinished:
    """Training reached total_steps; the generator ends after this event."""

    env_steps: int
    summary: Mapping[str, float]
    kind: str = field(default="finished", init=False)


Event = Metrics | EpisodesEnded | CheckpointSaved | RunFinished
