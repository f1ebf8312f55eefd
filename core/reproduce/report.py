"""The reproduction's report: every curve in one CSV, a figure per task in the paper's style, a results table.

Curves are the paper's "moving window of average return": each seed's episode returns smoothed over the last
``MOVING_WINDOW_EPISODES`` episodes, read on a common grid of env steps, then aggregated over seeds. The table
gives, per method, the final return (the mean return of the episodes that ended in the last 10 % of the budget)
and the area under the curve (the smoothed return averaged over the budget, i.e. the area divided by the number
of steps, in return units), and the probability that ours (``implicit``) improves on each other method.

Aggregates (``statistic``): ``iqm`` (the default) is the interquartile mean over seeds with a 95% stratified
bootstrap interval (``core.reproduce.statistics``, Agarwal et al. 2021); ``mean`` is mean ± standard error.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from core.events import Episode, helper_metric_key
from core.reproduce.experiments import HELPER_NAME, Experiment, reproduction_runs
from core.reproduce.runner import (
    EPISODE_COLUMNS,
    experiment_dir,
    finished_run_csv,
    metrics_csv_path,
    read_episodes,
    read_metrics,
)
from core.reproduce.statistics import (
    Estimate,
    bootstrap_interval,
    improvement_interval,
    interquartile_mean,
)
from core.shaping.verdict import (
    HelperVerdict,
    evidence_t,
    helper_verdict,
    pooled_evidence_t,
    seed_agreement,
)

MOVING_WINDOW_EPISODES = 20
"""Episodes in the moving-window mean of a curve (the window SB3 and CleanRL log)."""
GRID_POINTS = 200
"""Env-step grid on which seeds are averaged."""
FINAL_FRACTION = 0.1
"""The final return averages the episodes that ended in this last fraction of the budget."""
OURS = "implicit"
"""The curve the probability of improvement is measured for."""


@dataclass(frozen=True, kw_only=True)
class ReportFiles:
    """What ``write_report`` wrote."""

    curves_csv: Path
    """Every episode of every finished run: experiment, env_id, method, seed, env_steps, return, length."""
    figures: tuple[Path, ...]
    """One PNG per task."""
    table: Path
    """Markdown: final return and area under the curve per method, per task."""
    missing_runs: int
    """Runs of the experiment without a CSV yet (left out of the report)."""


def moving_average(returns: np.ndarray, window: int = MOVING_WINDOW_EPISODES) -> np.ndarray:
    """m_i = mean(returns[max(0, i − w + 1) .. i]) for every episode i (shorter windows at the start)."""
    cumulative = np.concatenate([[0.0], np.cumsum(returns, dtype=np.float64)])
    index = np.arange(1, len(returns) + 1)
    start = np.maximum(index - window, 0)
    averages: np.ndarray = (cumulative[index] - cumulative[start]) / (index - start)
    return averages


def curve_on_grid(episodes: list[Episode], grid: np.ndarray) -> np.ndarray:
    """The moving-window return of the last episode finished by each grid step (nan before the first)."""
    if not episodes:
        return np.full(grid.shape, np.nan)
    steps = np.array([e.env_steps for e in episodes])
    smoothed = moving_average(np.array([e.episode_return for e in episodes]))
    index = np.searchsorted(steps, grid, side="right") - 1
    return np.where(index >= 0, smoothed[np.maximum(index, 0)], np.nan)


def curve_mean_and_standard_error(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over seeds at each grid point of ``[S, G]`` curves, ignoring nan entries.

    The mean is nan where no seed has a value yet; the error is 0 where fewer than two seeds do.
    """
    finite = np.isfinite(curves)
    counts = finite.sum(axis=0)
    filled = np.where(finite, curves, 0.0)
    mean = np.where(counts > 0, filled.sum(axis=0) / np.maximum(counts, 1), np.nan)
    squares = np.where(finite, (curves - np.nan_to_num(mean)) ** 2, 0.0).sum(axis=0)
    spread = np.sqrt(squares / np.maximum(counts - 1, 1))
    error = np.where(counts > 1, spread / np.sqrt(np.maximum(counts, 1)), 0.0)
    return mean, error


def curve_iqm_and_interval(
    curves: np.ndarray, *, replicates: int = 1000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM over seeds at each grid point of ``[S, G]`` curves and its 95% bootstrap interval (nan ignored)."""
    generator = np.random.default_rng(seed)
    grid_points = curves.shape[1]
    value, low, high = (np.full(grid_points, np.nan) for _ in range(3))
    for column in range(grid_points):
        finite = curves[np.isfinite(curves[:, column]), column]
        if finite.size == 0:
            continue
        samples = np.sort(
            finite[generator.integers(0, finite.size, (replicates, finite.size))], axis=1
        )
        cut = int(0.25 * finite.size)
        trimmed = samples[:, cut : finite.size - cut].mean(axis=1)
        value[column] = interquartile_mean(finite)
        low[column], high[column] = np.percentile(trimmed, [2.5, 97.5])
    return value, low, high


def final_return(episodes: list[Episode], budget: int) -> float:
    """Mean return of the episodes that ended in the last ``FINAL_FRACTION`` of the budget (else the last one)."""
    if not episodes:
        return math.nan
    late = [e.episode_return for e in episodes if e.env_steps > (1.0 - FINAL_FRACTION) * budget]
    return float(np.mean(late)) if late else episodes[-1].episode_return


HELPER_WEIGHT_KEY = helper_metric_key("shaping/helper_weight_mean", HELPER_NAME)
HELPER_WEIGHT_STD_KEY = helper_metric_key("shaping/helper_weight_std", HELPER_NAME)
FLIPPED_KEY = helper_metric_key("shaping/helper_weight_flipped_fraction", HELPER_NAME)
EVIDENCE_KEY = helper_metric_key("shaping/helper_weight_gradient", HELPER_NAME)


def run_verdict(rows: list[tuple[int, str, float]]) -> HelperVerdict | None:
    """The helper's verdict of one run from its logged z statistics (``core.shaping.verdict``)."""
    means = {steps: v for steps, k, v in rows if k == HELPER_WEIGHT_KEY}
    stds = {steps: v for steps, k, v in rows if k == HELPER_WEIGHT_STD_KEY}
    steps = sorted(means)
    return helper_verdict(
        [float(s) for s in steps],
        [means[s] for s in steps],
        [stds[s] for s in steps] if all(s in stds for s in steps) else None,
    )


def final_metric(rows: list[tuple[int, str, float]], key: str, budget: int) -> float:
    """Mean of a logged metric over the iterations in the last ``FINAL_FRACTION`` of the budget (nan if absent)."""
    values = [v for steps, k, v in rows if k == key and steps > (1.0 - FINAL_FRACTION) * budget]
    if not values:
        values = [v for _, k, v in rows if k == key][-1:]
    return float(np.mean(values)) if values else math.nan


def mean_and_standard_error(values: list[float]) -> tuple[float, float]:
    """Mean and standard error (sample std / √n) over seeds; the error is nan for one seed."""
    array = np.asarray([v for v in values if math.isfinite(v)], dtype=np.float64)
    if array.size == 0:
        return math.nan, math.nan
    if array.size == 1:
        return float(array[0]), math.nan
    return float(array.mean()), float(array.std(ddof=1) / math.sqrt(array.size))


def _format(mean: float, error: float, digits: int = 1) -> str:
    if math.isnan(mean):
        return "n/a"
    return f"{mean:.{digits}f}" if math.isnan(error) else f"{mean:.{digits}f} ± {error:.{digits}f}"


def _aggregate(values: list[float], statistic: str, digits: int = 1) -> str:
    """``12.3 [10.1, 14.0]`` (IQM and its interval) or ``12.3 ± 1.0`` (mean ± s.e.)."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return "n/a"
    if statistic == "mean":
        return _format(*mean_and_standard_error(finite), digits=digits)
    return bootstrap_interval(finite).format(digits)


def _improvement(ours: list[float], theirs: list[float]) -> Estimate | None:
    ours_f, theirs_f = (
        [v for v in ours if math.isfinite(v)],
        [v for v in theirs if math.isfinite(v)],
    )
    if not ours_f or not theirs_f:
        return None
    return improvement_interval(ours_f, theirs_f)


def write_report(
    experiment: Experiment,
    *,
    out_dir: str | os.PathLike[str],
    seeds: int | None = None,
    steps: int | None = None,
    env_ids: Sequence[str] | None = None,
    statistic: Literal["iqm", "mean"] = "iqm",
) -> ReportFiles:
    """Write ``curves.csv``, ``<env_id>.png`` per task and ``results.md`` under ``<out_dir>/<experiment>``.

    Only runs with a CSV are reported (a task without any is left out); ``missing_runs`` counts the others.
    ``env_ids`` restricts the report to some of the experiment's tasks. ``statistic`` aggregates seeds by IQM with a 95% bootstrap interval or by
    mean ± standard error.
    """
    if statistic not in ("iqm", "mean"):
        raise ValueError(f"statistic must be 'iqm' or 'mean', got {statistic!r}")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    root = experiment_dir(out_dir, experiment)
    root.mkdir(parents=True, exist_ok=True)
    runs = reproduction_runs(experiment, seeds=seeds, steps=steps, env_ids=env_ids)
    loaded: dict[tuple[str, str], list[tuple[int, list[Episode]]]] = {}
    metrics: dict[tuple[str, str], list[list[tuple[int, str, float]]]] = {}
    missing = 0
    for run in runs:
        path = finished_run_csv(out_dir, experiment, run)
        if path is None:
            missing += 1
            continue
        loaded.setdefault((run.env_id, run.method_label), []).append(
            (run.seed, read_episodes(path))
        )
        metrics.setdefault((run.env_id, run.method_label), []).append(
            read_metrics(metrics_csv_path(path))
        )
    budget = runs[0].config.total_steps

    curves_csv = root / "curves.csv"
    with curves_csv.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(("experiment", "env_id", "method", "seed", *EPISODE_COLUMNS))
        for (env_id, label), seeds_episodes in loaded.items():
            for seed, episodes in seeds_episodes:
                for e in episodes:
                    writer.writerow(
                        (
                            experiment.name,
                            env_id,
                            label,
                            seed,
                            e.env_steps,
                            repr(e.episode_return),
                            e.length,
                        )
                    )

    grid = np.linspace(budget / GRID_POINTS, budget, GRID_POINTS)
    figures = []
    lines = [
        f"# {experiment.name}: {experiment.title}",
        "",
        f"Budget: {budget:,} env steps per run; seeds 1..{max((s for v in loaded.values() for s, _ in v), default=0)}; "
        f"delay {experiment.delay or 'off'}. Final return: mean return of the episodes that ended in the last "
        f"{FINAL_FRACTION:.0%} of the budget. AUC: the moving-window ({MOVING_WINDOW_EPISODES} episodes) return "
        "averaged over the budget. "
        + (
            "Both as mean ± standard error over seeds."
            if statistic == "mean"
            else "Both as the interquartile mean over seeds [95% stratified bootstrap interval]; "
            "P(ours > m): the probability that a run of ours has the higher AUC than a run of m, with its "
            "interval (Agarwal et al. 2021)."
        ),
        "",
    ]
    if missing:
        lines += [f"{missing} of {len(runs)} runs have not finished yet and are left out.", ""]
    reported = [
        e
        for e in experiment.env_ids
        if (not env_ids or e in env_ids) and any(key[0] == e for key in loaded)
    ]
    for env_id in reported:  # a task with no finished run yet has nothing to show
        figure = Figure(figsize=(6.0, 4.0), dpi=120)
        FigureCanvasAgg(figure)
        axes = figure.add_subplot()
        lines += [
            f"## {env_id}",
            "",
            "| method | final return | AUC | P(ours > m), AUC | seeds |",
            "| --- | ---: | ---: | ---: | ---: |",
        ]
        results: dict[str, tuple[list[float], list[float], int]] = {}
        finals_by_seed: dict[str, dict[int, float]] = {}
        for variant in experiment.methods:
            seeds_episodes = loaded.get((env_id, variant.label), [])
            if not seeds_episodes:
                continue
            curves = np.stack([curve_on_grid(eps, grid) for _, eps in seeds_episodes])
            if statistic == "mean":
                center, error = curve_mean_and_standard_error(curves)
                low, high = center - error, center + error
            else:
                center, low, high = curve_iqm_and_interval(curves)
            style = "--" if variant.reference else "-"
            (line,) = axes.plot(grid, center, style, label=variant.label, linewidth=1.5)
            axes.fill_between(grid, low, high, color=line.get_color(), alpha=0.2)
            finals = [final_return(eps, budget) for _, eps in seeds_episodes]
            areas = [float(np.nanmean(c)) if np.isfinite(c).any() else math.nan for c in curves]
            results[variant.label] = (finals, areas, len(seeds_episodes))
            finals_by_seed[variant.label] = {
                seed: final for (seed, _), final in zip(seeds_episodes, finals, strict=True)
            }
        ours = results.get(OURS)
        for label, (finals, areas, count) in results.items():
            improvement = (
                _improvement(ours[1], areas) if ours is not None and label != OURS else None
            )
            lines.append(
                f"| {label} | {_aggregate(finals, statistic)} | {_aggregate(areas, statistic)} | "
                f"{improvement.format(2) if improvement else '–'} | {count} |"
            )
        lines.append("")
        lines += _per_seed_table(finals_by_seed)
        lines += _helper_weight_table(experiment, env_id, metrics, budget)
        axes.set_title(f"{env_id} ({experiment.name})")
        axes.set_xlabel("env steps")
        axes.set_ylabel(
            f"return (moving mean of {MOVING_WINDOW_EPISODES} episodes), "
            + ("mean ± s.e." if statistic == "mean" else "IQM, 95% CI")
        )
        axes.grid(alpha=0.3)
        if axes.lines:
            axes.legend(loc="best", fontsize="small")
        figure.tight_layout()
        path = root / f"{env_id}.png"
        figure.savefig(path)
        figures.append(path)
    table = root / "results.md"
    table.write_text("\n".join(lines))
    return ReportFiles(
        curves_csv=curves_csv, figures=tuple(figures), table=table, missing_runs=missing
    )


def _per_seed_table(finals_by_seed: dict[str, dict[int, float]]) -> list[str]:
    """Markdown rows of every run's own final return, method by seed, so a reader sees the spread behind an IQM."""
    seeds = sorted({seed for finals in finals_by_seed.values() for seed in finals})
    rows = [
        f"| {label} | "
        + " | ".join(f"{finals[s]:.1f}" if s in finals else "" for s in seeds)
        + " |"
        for label, finals in finals_by_seed.items()
    ]
    return [
        "Final return of each run:",
        "",
        "| method | " + " | ".join(f"seed {s}" for s in seeds) + " |",
        "| --- |" + " ---: |" * len(seeds),
        *rows,
        "",
    ]


def _helper_weight_table(
    experiment: Experiment,
    env_id: str,
    metrics: dict[tuple[str, str], list[list[tuple[int, str, float]]]],
    budget: int,
) -> list[str]:
    """Markdown rows of the learned helper weight z at the end of training, for methods that learn one."""
    rows = []
    for variant in experiment.methods:
        runs = metrics.get((env_id, variant.label), [])
        weights = [final_metric(r, HELPER_WEIGHT_KEY, budget) for r in runs]
        if not any(math.isfinite(w) for w in weights):
            continue
        flipped = [final_metric(r, FLIPPED_KEY, budget) for r in runs]
        negative = sum(1 for w in weights if math.isfinite(w) and w < 0)
        over_training = [
            float(np.mean(values))
            if (values := [v for _, k, v in r if k == HELPER_WEIGHT_KEY])
            else math.nan
            for r in runs
        ]
        agreement = seed_agreement([v for v in (run_verdict(r) for r in runs) if v is not None])
        verdict = (
            f"{agreement.verdict}, {agreement.agreeing} of {agreement.seeds}" if agreement else "–"
        )
        rows.append(
            f"| {variant.label} | {_format(*mean_and_standard_error(over_training), digits=2)} | "
            f"{_format(*mean_and_standard_error(weights), digits=2)} | "
            f"{_format(*mean_and_standard_error(flipped), digits=2)} | {negative} of {len(runs)} | "
            f"{verdict} | {_evidence_cell(runs)} |"
        )
    if not rows:
        return []
    return [
        "Learned helper weight z (batch mean per iteration; mean ± standard error over seeds), averaged over "
        "the whole run and over the last 10% of the budget; the verdict (keep, fade or flip, on the last "
        "quarter of the outer steps, docs/method.md §8) and how many seeds agree; and the evidence per seed, "
        "t = Σ dJ_p/dz̄ over its outer steps / (one step's noise · √steps), about N(0, 1) if the evidence is "
        "noise (core.shaping.verdict.evidence_t; Stouffer's pooled t in brackets):",
        "",
        "| method | z, whole run | z, last 10% | samples with z < 0, last 10% | seeds with z < 0, last 10% | "
        "verdict | evidence t per seed (pooled) |",
        "| --- | ---: | ---: | ---: | ---: | --- | --- |",
        *rows,
        "",
    ]


def _evidence_cell(runs: list[list[tuple[int, str, float]]]) -> str:
    """Each seed's :func:`evidence_t` and their pooled t (– for a seed too short to measure, or alone for a method
    that logs no dJ_p/dz̄)."""
    statistics = [evidence_t([v for _, k, v in r if k == EVIDENCE_KEY]) for r in runs]
    if not any(math.isfinite(t) for t in statistics):
        return "–"
    seeds = " ".join(_format_t(t) if math.isfinite(t) else "–" for t in statistics)
    return f"{seeds} ({_format_t(pooled_evidence_t(statistics))})"


def _format_t(t: float) -> str:
    """``-2.5``; past ±100 (a burst of evidence against steps of exactly no evidence) ``-1.5e+06``."""
    return f"{t:+.1f}" if abs(t) < 100 else f"{t:+.1e}"
