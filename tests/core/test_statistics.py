"""The reproduction's statistics against the ``rliable`` package (Agarwal et al. 2021) on the same scores.

rliable (a test-only dependency, the "test" extra) runs in a child process: see rliable_reference.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from core.reproduce.statistics import (
    bootstrap_interval,
    improvement_interval,
    interquartile_mean,
    mean_score,
    probability_of_improvement,
)

REFERENCE_SCRIPT = Path(__file__).with_name("rliable_reference.py")
RESAMPLES = 2000
SHAPES = [(5, 1), (10, 3), (7, 2), (4, 3)]
IMPROVEMENT_SHAPES = [(5, 1), (10, 3)]


def _scores(seed: int, runs: int = 10, tasks: int = 3, shift: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.gamma(2.0, 1.0, size=(runs, tasks)) + shift + np.array([0.0, 5.0, 20.0])[:tasks]


def _improvement_pair(runs: int, tasks: int) -> tuple[np.ndarray, np.ndarray]:
    return _scores(1, runs=runs, tasks=tasks, shift=0.5), _scores(2, runs=runs + 2, tasks=tasks)


def _cases() -> dict[str, dict[str, Any]]:
    cases: dict[str, dict[str, Any]] = {}
    for runs, tasks in SHAPES:
        scores = _scores(runs, runs=runs, tasks=tasks).tolist()
        cases[f"iqm {runs}x{tasks}"] = {"kind": "iqm", "x": scores}
        cases[f"mean {runs}x{tasks}"] = {"kind": "mean", "x": scores}
    for runs, tasks in IMPROVEMENT_SHAPES:
        x, y = _improvement_pair(runs, tasks)
        cases[f"poi {runs}x{tasks}"] = {
            "kind": "probability_of_improvement",
            "x": x.tolist(),
            "y": y.tolist(),
        }
    cases["iqm interval"] = {
        "kind": "iqm_interval",
        "x": _scores(3, runs=10, tasks=3).tolist(),
        "reps": RESAMPLES,
    }
    x, y = _scores(4, runs=8, tasks=3, shift=0.8), _scores(5, runs=8, tasks=3)
    cases["improvement interval"] = {
        "kind": "improvement_interval",
        "x": x.tolist(),
        "y": y.tolist(),
        "reps": RESAMPLES,
    }
    return cases


@pytest.fixture(scope="module")
def rliable() -> dict[str, Any]:
    """rliable's value for every case of :func:`_cases`, from one child process."""
    done = subprocess.run(
        [sys.executable, str(REFERENCE_SCRIPT)],
        input=json.dumps(_cases()),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.parametrize(("runs", "tasks"), SHAPES)
def test_interquartile_mean_is_rliables(runs: int, tasks: int, rliable: dict[str, Any]) -> None:
    scores = _scores(runs, runs=runs, tasks=tasks)
    assert interquartile_mean(scores) == pytest.approx(rliable[f"iqm {runs}x{tasks}"], rel=1e-12)
    assert mean_score(scores) == pytest.approx(rliable[f"mean {runs}x{tasks}"], rel=1e-12)


def test_interquartile_mean_by_hand() -> None:
    # 8 scores, sorted -50, 1, 2, 3, 4, 5, 6, 100: cut 2 from each end, mean of (2, 3, 4, 5).
    assert interquartile_mean([100.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -50.0]) == pytest.approx(3.5)


@pytest.mark.parametrize(("runs", "tasks"), IMPROVEMENT_SHAPES)
def test_probability_of_improvement_is_rliables(
    runs: int, tasks: int, rliable: dict[str, Any]
) -> None:
    x, y = _improvement_pair(runs, tasks)
    expected = rliable[f"poi {runs}x{tasks}"]
    assert probability_of_improvement(x, y) == pytest.approx(expected, rel=1e-12)
    assert probability_of_improvement(x, x) == pytest.approx(0.5)
    assert probability_of_improvement(x + 100.0, y) == 1.0


def test_bootstrap_intervals_match_rliables_within_resampling_noise(
    rliable: dict[str, Any],
) -> None:
    scores = _scores(3, runs=10, tasks=3)
    ours = bootstrap_interval(scores, replicates=RESAMPLES, seed=1)
    point, low, high = rliable["iqm interval"]
    assert ours.value == pytest.approx(point, rel=1e-12)
    width = high - low
    assert ours.low == pytest.approx(low, abs=0.1 * width)
    assert ours.high == pytest.approx(high, abs=0.1 * width)
    assert ours.low < ours.value < ours.high


def test_improvement_intervals_match_rliables_within_resampling_noise(
    rliable: dict[str, Any],
) -> None:
    x, y = _scores(4, runs=8, tasks=3, shift=0.8), _scores(5, runs=8, tasks=3)
    ours = improvement_interval(x, y, replicates=RESAMPLES, seed=2)
    point, low, high = rliable["improvement interval"]
    assert ours.value == pytest.approx(point, rel=1e-12)
    width = high - low
    assert ours.low == pytest.approx(low, abs=0.1 * width)
    assert ours.high == pytest.approx(high, abs=0.1 * width)


def test_the_bootstrap_is_stratified_by_task() -> None:
    # Two tasks on very different scales: a resample that mixed tasks would put task-2 scores into task 1.
    scores = np.column_stack([np.zeros(6), np.full(6, 100.0)])
    estimate = bootstrap_interval(scores, statistic=lambda s: float(s[:, 0].max()), replicates=200)
    assert estimate.high == 0.0
