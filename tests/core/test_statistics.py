"""The reproduction's statistics against the ``rliable`` package (Agarwal et al. 2021) on the same scores."""

from __future__ import annotations

import numpy as np
import pytest
import rliable.library as rliable_library  # a test-only dependency (the "test" extra)
import rliable.metrics as rliable_metrics

from core.reproduce.statistics import (
    bootstrap_interval,
    improvement_interval,
    interquartile_mean,
    mean_score,
    probability_of_improvement,
)

# rliable hands arch a seeded RandomState, which arch deprecates in favour of a Generator.
pytestmark = pytest.mark.filterwarnings("ignore:random_state is deprecated:FutureWarning")


def _scores(seed: int, runs: int = 10, tasks: int = 3, shift: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.gamma(2.0, 1.0, size=(runs, tasks)) + shift + np.array([0.0, 5.0, 20.0])[:tasks]


@pytest.mark.parametrize(("runs", "tasks"), [(5, 1), (10, 3), (7, 2), (4, 3)])
def test_interquartile_mean_is_rliables(runs: int, tasks: int) -> None:
    scores = _scores(runs, runs=runs, tasks=tasks)
    assert interquartile_mean(scores) == pytest.approx(
        rliable_metrics.aggregate_iqm(scores), rel=1e-12
    )
    assert mean_score(scores) == pytest.approx(rliable_metrics.aggregate_mean(scores), rel=1e-12)


def test_interquartile_mean_by_hand() -> None:
    # 8 scores, sorted -50, 1, 2, 3, 4, 5, 6, 100: cut 2 from each end, mean of (2, 3, 4, 5).
    assert interquartile_mean([100.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -50.0]) == pytest.approx(3.5)


@pytest.mark.parametrize(("runs", "tasks"), [(5, 1), (10, 3)])
def test_probability_of_improvement_is_rliables(runs: int, tasks: int) -> None:
    x, y = _scores(1, runs=runs, tasks=tasks, shift=0.5), _scores(2, runs=runs + 2, tasks=tasks)
    expected = rliable_metrics.probability_of_improvement(x, y)
    assert probability_of_improvement(x, y) == pytest.approx(expected, rel=1e-12)
    assert probability_of_improvement(x, x) == pytest.approx(0.5)
    assert probability_of_improvement(x + 100.0, y) == 1.0


def test_bootstrap_intervals_match_rliables_within_resampling_noise() -> None:
    scores = _scores(3, runs=10, tasks=3)
    ours = bootstrap_interval(scores, replicates=4000, seed=1)
    point, interval = rliable_library.get_interval_estimates(
        {"x": scores},
        lambda s: np.array([rliable_metrics.aggregate_iqm(s)]),
        reps=4000,
        random_state=np.random.RandomState(0),
    )
    assert ours.value == pytest.approx(float(point["x"][0]), rel=1e-12)
    low, high = (float(v[0]) for v in interval["x"])
    width = high - low
    assert ours.low == pytest.approx(low, abs=0.1 * width)
    assert ours.high == pytest.approx(high, abs=0.1 * width)
    assert ours.low < ours.value < ours.high


def test_improvement_intervals_match_rliables_within_resampling_noise() -> None:
    x, y = _scores(4, runs=8, tasks=3, shift=0.8), _scores(5, runs=8, tasks=3)
    ours = improvement_interval(x, y, replicates=4000, seed=2)
    point, interval = rliable_library.get_interval_estimates(
        {"x,y": (x, y)},
        lambda a, b: np.array([rliable_metrics.probability_of_improvement(a, b)]),
        reps=4000,
        random_state=np.random.RandomState(0),
    )
    assert ours.value == pytest.approx(float(point["x,y"][0]), rel=1e-12)
    low, high = (float(v[0]) for v in interval["x,y"])
    width = high - low
    assert ours.low == pytest.approx(low, abs=0.1 * width)
    assert ours.high == pytest.approx(high, abs=0.1 * width)


def test_the_bootstrap_is_stratified_by_task() -> None:
    # Two tasks on very different scales: a resample that mixed tasks would put task-2 scores into task 1.
    scores = np.column_stack([np.zeros(6), np.full(6, 100.0)])
    estimate = bootstrap_interval(scores, statistic=lambda s: float(s[:, 0].max()), replicates=200)
    assert estimate.high == 0.0
