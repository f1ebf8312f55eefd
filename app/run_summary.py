"""A run's summary in numbers: what the store keeps in ``runs.summary`` as core's events arrive, and what
the API derives from it. Pure functions of plain values: no session, no request.

The summary is a small JSON object a run listing shows without reading any metric point:

``latest_return``
    ``rollout/episode_return`` of the latest Metrics event that had a finite one.
``final_return``
    The RunFinished summary's ``rollout/episode_return`` (when finite).
``episodes``
    Episodes ended so far (it numbers the ``episode_points`` rows).
``steps_per_second``, ``elapsed_seconds``
    The latest ``time/steps_per_second`` and ``time/elapsed_seconds``.
``helper_nonfinite``
    Per helper: steps whose value was NaN or infinite (and became 0), summed over the run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import core

HELPER_NONFINITE_PREFIX = core.HELPER_NONFINITE_KEY + "/"
"""Metric keys ``shaping/helper_nonfinite/<helper>``: that helper's non-finite steps in one iteration."""

LATEST_VALUE_KEYS = {
    "rollout/episode_return": "latest_return",
    "time/steps_per_second": "steps_per_second",
    "time/elapsed_seconds": "elapsed_seconds",
}
"""Metric key -> the summary field that keeps its latest finite value."""


def finite_values(values: Mapping[str, float]) -> dict[str, float]:
    """``values`` without NaN and infinities (as floats): JSON has no such numbers, and PostgreSQL refuses
    them, so they are neither stored as points nor summarised."""
    return {key: float(value) for key, value in values.items() if math.isfinite(value)}


def summary_after_metrics(
    summary: Mapping[str, Any], events: Sequence[core.Metrics | core.EpisodesEnded]
) -> dict[str, Any]:
    """The summary after ``events`` (in order); ``summary`` itself is left as it is.

    Non-finite values are ignored. An empty batch changes nothing; any other sets ``episodes``, even to 0.
    An EpisodesEnded event adds its episodes only.
    A helper's non-finite count is truncated to an integer as each event's count is added.
    """
    updated = dict(summary)
    nonfinite = dict(updated.get("helper_nonfinite", {}))
    for event in events:
        values = finite_values(event.values) if isinstance(event, core.Metrics) else {}
        updated["episodes"] = int(updated.get("episodes", 0)) + len(event.episodes)
        for key, field in LATEST_VALUE_KEYS.items():
            if key in values:
                updated[field] = values[key]
        for key, value in values.items():
            if key.startswith(HELPER_NONFINITE_PREFIX):
                helper = key[len(HELPER_NONFINITE_PREFIX) :]
                nonfinite[helper] = int(nonfinite.get(helper, 0) + value)
    if nonfinite:
        updated["helper_nonfinite"] = nonfinite
    return updated


def summary_after_finish(
    summary: Mapping[str, Any], final_values: Mapping[str, float]
) -> dict[str, Any]:
    """The summary of a run that ended with core's RunFinished summary ``final_values``.

    ``final_return`` is set only when the final return is finite; the speed and the elapsed time are
    always set (0 when core reported none).
    """
    updated = dict(summary)
    final = final_values.get("rollout/episode_return")
    if final is not None and math.isfinite(final):
        updated["final_return"] = float(final)
    updated["steps_per_second"] = float(final_values.get("time/steps_per_second", 0.0))
    updated["elapsed_seconds"] = float(final_values.get("time/elapsed_seconds", 0.0))
    return updated


def summary_after_resume(
    summary: Mapping[str, Any], *, episodes: int, latest_return: float | None
) -> dict[str, Any]:
    """The summary of a run resumed from a checkpoint: ``episodes`` and ``latest_return`` as recorded up
    to that checkpoint (None: no return recorded), and no ``final_return`` until it finishes again."""
    updated = {
        key: value
        for key, value in summary.items()
        if key not in ("final_return", "latest_return", "episodes")
    }
    updated["episodes"] = episodes
    if latest_return is not None:
        updated["latest_return"] = latest_return
    return updated


def helper_nonfinite_fractions(
    helper_nonfinite: Mapping[str, int], env_steps: int
) -> dict[str, float]:
    """Per helper, the fraction of the run's ``env_steps`` where it was NaN or infinite (at most 1)."""
    if not env_steps:
        return {}
    return {name: min(1.0, count / env_steps) for name, count in helper_nonfinite.items()}


def broken_helpers(fractions: Mapping[str, float]) -> list[str]:
    """The helpers NaN or infinite on more than ``core.HELPER_WARNING_FRACTION`` of the steps."""
    return [name for name, fraction in fractions.items() if fraction > core.HELPER_WARNING_FRACTION]


def planned_steps(total_steps: int, *, num_envs: int, num_steps: int) -> int:
    """``total_steps`` rounded up to whole rollouts of ``num_envs * num_steps``, as the trainer runs them."""
    batch = num_envs * num_steps
    return core.ppo_iterations(total_steps, batch) * batch


def eta_seconds(
    *, running: bool, env_steps: int, target_steps: int, steps_per_second: float | None
) -> float | None:
    """Seconds a running run needs to reach ``target_steps`` at its current speed (None before it has one)."""
    if not running or not steps_per_second or not env_steps:
        return None
    return max(0.0, (target_steps - env_steps) / float(steps_per_second))
