"""Aggregate statistics that hold up with few runs (Agarwal et al. 2021, "Deep RL at the edge of the statistical
precipice", the estimators of their ``rliable`` package): interquartile mean, stratified bootstrap confidence
intervals and the probability of improvement.

Scores are ``[runs, tasks]`` arrays (one column per task; a 1-d array is one task). The interquartile mean (IQM)
is the mean of the middle 50% of all scores pooled over runs and tasks, as ``scipy.stats.trim_mean(x, 0.25)``
cuts it: robust to the outlier seed that dominates a mean of five, yet far less noisy than a median. A stratified
bootstrap resamples the runs of each task with replacement, independently per task, and the 95% interval is
the 2.5th to 97.5th percentile of the statistic over the replicates. The probability of improvement
P(X > Y) is, per task, the probability that a run of X scores higher than a run of Y (ties count half: the
Mann-Whitney U statistic over n·m), averaged over tasks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

BOOTSTRAP_REPLICATES = 2000
CONFIDENCE = 0.95


def _as_runs_by_tasks(scores: np.ndarray | list[float]) -> np.ndarray:
    array = np.asarray(scores, dtype=np.float64)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] == 0:
        raise ValueError(f"scores must be [runs, tasks] with at least one run, got {array.shape}")
    return array


def interquartile_mean(scores: np.ndarray | list[float]) -> float:
    """IQM: the mean of the scores left after cutting ⌊n/4⌋ from each end of all n pooled scores."""
    pooled = np.sort(_as_runs_by_tasks(scores), axis=None)
    cut = int(0.25 * pooled.size)
    return float(pooled[cut : pooled.size - cut].mean())


def mean_score(scores: np.ndarray | list[float]) -> float:
    """The plain mean of all scores (for the mean ± standard-error view)."""
    return float(_as_runs_by_tasks(scores).mean())


def probability_of_improvement(
    scores_x: np.ndarray | list[float], scores_y: np.ndarray | list[float]
) -> float:
    """P(X > Y): per task, the fraction of (x run, y run) pairs where x scores higher (ties ½), averaged."""
    x, y = _as_runs_by_tasks(scores_x), _as_runs_by_tasks(scores_y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"both need the same tasks, got {x.shape[1]} and {y.shape[1]}")
    per_task = []
    for task in range(x.shape[1]):
        difference = x[:, task, None] - y[None, :, task]
        per_task.append(float(((difference > 0) + 0.5 * (difference == 0)).mean()))
    return float(np.mean(per_task))


@dataclass(frozen=True, kw_only=True)
class Estimate:
    """A point estimate with its stratified-bootstrap interval."""

    value: float
    low: float
    high: float

    def format(self, digits: int = 1) -> str:
        """``12.3 [10.1, 14.0]``."""
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def _resample(scores: np.ndarray, generator: np.random.Generator, replicates: int) -> np.ndarray:
    """``[replicates, runs, tasks]``: the runs of each task drawn with replacement, task by task."""
    runs, tasks = scores.shape
    index = generator.integers(0, runs, size=(replicates, runs, tasks))
    return np.take_along_axis(scores[None].repeat(replicates, 0), index, axis=1)


def bootstrap_interval(
    scores: np.ndarray | list[float],
    statistic: Callable[[np.ndarray], float] = interquartile_mean,
    *,
    replicates: int = BOOTSTRAP_REPLICATES,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> Estimate:
    """``statistic`` of the scores with its percentile interval over a stratified bootstrap."""
    array = _as_runs_by_tasks(scores)
    generator = np.random.default_rng(seed)
    values = [statistic(sample) for sample in _resample(array, generator, replicates)]
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return Estimate(value=statistic(array), low=float(low), high=float(high))


def improvement_interval(
    scores_x: np.ndarray | list[float],
    scores_y: np.ndarray | list[float],
    *,
    replicates: int = BOOTSTRAP_REPLICATES,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> Estimate:
    """P(X > Y) with its interval over a stratified bootstrap of both X's and Y's runs."""
    x, y = _as_runs_by_tasks(scores_x), _as_runs_by_tasks(scores_y)
    generator = np.random.default_rng(seed)
    samples_x = _resample(x, generator, replicates)
    samples_y = _resample(y, generator, replicates)
    values = [probability_of_improvement(a, b) for a, b in zip(samples_x, samples_y, strict=True)]
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return Estimate(value=probability_of_improvement(x, y), low=float(low), high=float(high))
