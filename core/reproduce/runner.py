"""Train a reproduction's runs one after another, resumably: each finished run leaves one CSV of its episodes.

A run's CSV is written atomically when the run finishes (a temporary file, then a rename), so an interrupted
reproduction finds exactly the runs it completed and trains the rest. Its ``shaping/`` metrics per iteration go
to a ``.metrics.csv.gz`` beside it (the learned helper weights z, potentials, meta-gradient norms). The file
name carries the budget, so a rerun with another ``steps`` trains afresh instead of mixing budgets.

Both files are gzipped CSV, written byte-for-byte reproducibly (no time stamp, no file name in the header), so
committed runs stay small and a rerun that reproduces a run leaves git nothing to show. Plain ``.csv`` files, as
reproductions wrote them before, are still read and still count as finished.
"""

from __future__ import annotations

import csv
import gzip
import io
import os
from collections.abc import Generator, Iterable, Mapping, Sequence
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
    """``<out>/<experiment>/runs/<env>__<method>__seed<k>__<steps>steps.csv.gz``, where a run's episodes go."""
    name = f"{run.env_id}__{run.method_label}__seed{run.seed}__{run.config.total_steps}steps.csv.gz"
    return experiment_dir(out_dir, experiment) / "runs" / name


def finished_run_csv(
    out_dir: str | os.PathLike[str], experiment: Experiment, run: ReproductionRun
) -> Path | None:
    """The episodes file of a finished run (gzipped, or plain ``.csv`` as written before); None if unfinished."""
    path = run_csv_path(out_dir, experiment, run)
    for candidate in (path, path.with_suffix("")):
        if candidate.exists():
            return candidate
    return None


def metrics_csv_path(episodes_path: Path) -> Path:
    """The per-iteration ``shaping/`` metrics of a run, next to its episodes: ``<name>.metrics.csv[.gz]``."""
    compressed = episodes_path.suffix == ".gz"
    stem = episodes_path.name.removesuffix(".gz").removesuffix(".csv")
    return episodes_path.with_name(stem + (".metrics.csv.gz" if compressed else ".metrics.csv"))


def _write_csv_atomically(
    path: Path, header: Sequence[str], rows: Iterable[Sequence[object]]
) -> None:
    """Write a CSV whole, gzipped when the name ends in ``.gz``, through a temporary file and a rename.

    The text is compressed in one call with mtime 0 and no file name, so the same rows give the same bytes with
    the same zlib (its output depends on how its input is split, so it is not streamed).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    text = io.StringIO(newline="")
    writer = csv.writer(text)
    writer.writerow(header)
    writer.writerows(rows)
    data = text.getvalue().encode("utf-8")
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_bytes(gzip.compress(data, mtime=0) if path.suffix == ".gz" else data)
    os.replace(temporary, path)


def _read_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV written by ``_write_csv_atomically`` (or a plain one), keyed by its header."""
    if path.suffix == ".gz":
        with gzip.open(path, "rt", encoding="utf-8", newline="") as handle:
            return list(csv.DictReader(handle))
    with path.open(encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


def write_metrics(path: Path, rows: Sequence[tuple[int, str, float]]) -> None:
    """Write ``(env_steps, key, value)`` rows atomically (long format: methods log different keys)."""
    _write_csv_atomically(
        path, METRIC_COLUMNS, ((steps, key, repr(value)) for steps, key, value in rows)
    )


def read_metrics(path: Path) -> list[tuple[int, str, float]]:
    """The rows of ``write_metrics``; empty when the file is absent."""
    if not path.exists():
        return []
    return [(int(row["env_steps"]), row["key"], float(row["value"])) for row in _read_csv(path)]


def write_episodes(path: Path, episodes: Sequence[Episode]) -> None:
    """Write a run's episodes (env_steps, true return, length) atomically."""
    _write_csv_atomically(
        path,
        EPISODE_COLUMNS,
        ((e.env_steps, repr(e.episode_return), e.length) for e in episodes),
    )


def read_episodes(path: Path) -> list[Episode]:
    """The episodes of a finished run's CSV."""
    return [
        Episode(
            env_steps=int(row["env_steps"]),
            episode_return=float(row["episode_return"]),
            length=int(row["episode_length"]),
        )
        for row in _read_csv(path)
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
        if finished_run_csv(out_dir, experiment, run) is not None:
            yield RunProgress(
                run=run,
                index=index,
                total=len(runs),
                status="skipped",
                env_steps=run.config.total_steps,
            )
            continue
        path = run_csv_path(out_dir, experiment, run)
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
