"""Train a reproduction's runs one after another, resumably: each finished run leaves one CSV of its episodes.

A run's CSV is written atomically when the run finishes (a temporary file, then a rename), so an interrupted
reproduction finds exactly the runs it completed and trains the rest. Its ``shaping/`` metrics per iteration go
to a ``.metrics.csv`` beside it (the learned helper weights z, potentials, meta-gradient norms). The file name carries the budget, so a
rerun with another ``steps`` trains afresh instead of mixing budgets.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from core.events import Episode, Event, Metrics, RunFinished
from core.reproduce.experiments import Experiment, ReproductionRun, reproduction_runs
from core.training import train

EPISODE_COLUMNS = ("env_steps", "episode_return", "episode_length")
METRIC_COLUMNS = ("env_steps", "key", "value")
LOGGED_PREFIXES = ("shaping/",)
"""Metrics kept per iteration beside the episodes (the learned reward's z, f, potentials, meta-gradients)."""


@dataclass(frozen=True, kw_only=True)
class RunProgress:
    """What the runner did last: a run was skipped (already done), advanced, or finished."""

    run: ReproductionRun
    index: int
    """0-based position of the run in the reproduction."""
    total: int
    """Number of runs in the reproduction."""
    status: Literal["skipped", "running", "finished"]
    env_steps: int
    """Env steps of this run so far (its budget when skipped or finished)."""
    final_return: float | None = None
    """Mean return of the run's last 20 episodes, when finished."""
    event: Event | None = None
    """The training event behind a ``running`` progress (so a caller can store the run as it trains)."""


def experiment_dir(out_dir: str | os.PathLike[str], experiment: Experiment) -> Path:
    """Where an experiment's files go: ``<out_dir>/<experiment name>``."""
    return Path(out_dir) / experiment.name


def run_csv_path(
    out_dir: str | os.PathLike[str], experiment: Experiment, run: ReproductionRun
) -> Path:
    """``<out>/<experiment>/runs/<env>__<method>__seed<k>__<steps>steps.csv``."""
    name = f"{run.env_id}__{run.method_label}__seed{run.seed}__{run.config.total_steps}steps.csv"
    return experiment_dir(out_dir, experiment) / "runs" / name


def metrics_csv_path(episodes_path: Path) -> Path:
    """The per-iteration ``shaping/`` metrics of a run, next to its episodes: ``<name>.metrics.csv``."""
    return episodes_path.with_suffix(".metrics.csv")


def write_metrics(path: Path, rows: Sequence[tuple[int, str, float]]) -> None:
    """Write ``(env_steps, key, value)`` rows atomically (long format: methods log different keys)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".tmp")
    with temporary.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(METRIC_COLUMNS)
        writer.writerows((steps, key, repr(value)) for steps, key, value in rows)
    os.replace(temporary, path)


def read_metrics(path: Path) -> list[tuple[int, str, float]]:
    """The rows of ``write_metrics``; empty when the file is absent."""
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return [
            (int(row["env_steps"]), row["key"], float(row["value"]))
            for row in csv.DictReader(handle)
        ]


def write_episodes(path: Path, episodes: Sequence[Episode]) -> None:
    """Write a run's episodes (env_steps, true return, length) atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(".csv.tmp")
    with temporary.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(EPISODE_COLUMNS)
        for episode in episodes:
            writer.writerow([episode.env_steps, repr(episode.episode_return), episode.length])
    os.replace(temporary, path)


def read_episodes(path: Path) -> list[Episode]:
    """The episodes of a finished run's CSV."""
    with path.open(newline="") as handle:
        return [
            Episode(
                env_steps=int(row["env_steps"]),
                episode_return=float(row["episode_return"]),
                length=int(row["episode_length"]),
            )
            for row in csv.DictReader(handle)
        ]


def run_reproduction(
    experiment: Experiment,
    *,
    out_dir: str | os.PathLike[str],
    seeds: int | None = None,
    steps: int | None = None,
    ppo_overrides: Mapping[str, Any] | None = None,
    env_ids: Sequence[str] | None = None,
    only_seeds: Sequence[int] | None = None,
) -> Generator[RunProgress, None, None]:
    """Train every run of ``experiment`` that has no CSV yet, yielding progress after every PPO iteration.

    Closing the generator stops the current run (its envs are released; it leaves no CSV, so it is retrained
    next time). ``env_ids`` restricts the reproduction to some of its tasks and ``only_seeds`` to some of its
    seeds (processes sharing a reproduction each take their own).
    """
    runs = reproduction_runs(
        experiment,
        seeds=seeds,
        steps=steps,
        ppo_overrides=ppo_overrides,
        env_ids=env_ids,
        only_seeds=only_seeds,
    )
    for index, run in enumerate(runs):
        path = run_csv_path(out_dir, experiment, run)
        if path.exists():
            yield RunProgress(
                run=run,
                index=index,
                total=len(runs),
                status="skipped",
                env_steps=run.config.total_steps,
            )
            continue
        episodes: list[Episode] = []
        metric_rows: list[tuple[int, str, float]] = []
        final_return = None
        env_steps = 0
        for event in train(run.config):
            if isinstance(event, Metrics):
                episodes.extend(event.episodes)
                env_steps = event.env_steps
                metric_rows += [
                    (env_steps, key, value)
                    for key, value in event.values.items()
                    if key.startswith(LOGGED_PREFIXES)
                ]
            elif isinstance(event, RunFinished):
                final_return = event.summary.get("rollout/episode_return")
                env_steps = event.env_steps
            yield RunProgress(
                run=run,
                index=index,
                total=len(runs),
                status="running",
                env_steps=env_steps,
                event=event,
            )
        write_metrics(metrics_csv_path(path), metric_rows)
        write_episodes(path, episodes)  # last: its presence marks the run as finished
        yield RunProgress(
            run=run,
            index=index,
            total=len(runs),
            status="finished",
            env_steps=env_steps,
            final_return=final_return,
        )
