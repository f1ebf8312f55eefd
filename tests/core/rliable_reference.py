"""rliable's numbers for tests/core/test_statistics.py, computed in a child process.

Importing rliable pulls in absl, whose logging set-up outlives the test that imported it and crashes the
interpreter when a later test's uvicorn logs under pytest's capture ("lost sys.stderr"). A child process keeps
the test session clean. Reads ``{"name": {"kind": ..., "x": [[...]], "y": [[...]]}}`` on stdin and prints
``{"name": value}`` (a value, or ``[point, low, high]`` for an interval).
"""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np
import rliable.library as rliable_library
import rliable.metrics as rliable_metrics

# rliable hands arch a seeded RandomState, which arch deprecates in favour of a Generator.
warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)


def _interval(scores: dict, statistic, reps: int) -> list[float]:
    point, interval = rliable_library.get_interval_estimates(
        scores, statistic, reps=reps, random_state=np.random.RandomState(0)
    )
    (name,) = scores
    return [float(point[name][0]), float(interval[name][0][0]), float(interval[name][1][0])]


def reference(case: dict) -> float | list[float]:
    x = np.asarray(case["x"])
    y = np.asarray(case["y"]) if "y" in case else None
    kind = case["kind"]
    if kind == "iqm":
        return float(rliable_metrics.aggregate_iqm(x))
    if kind == "mean":
        return float(rliable_metrics.aggregate_mean(x))
    if kind == "probability_of_improvement":
        return float(rliable_metrics.probability_of_improvement(x, y))
    if kind == "iqm_interval":
        return _interval(
            {"x": x}, lambda s: np.array([rliable_metrics.aggregate_iqm(s)]), case["reps"]
        )
    if kind == "improvement_interval":
        return _interval(
            {"x,y": (x, y)},
            lambda a, b: np.array([rliable_metrics.probability_of_improvement(a, b)]),
            case["reps"],
        )
    raise ValueError(f"unknown kind {kind!r}")


if __name__ == "__main__":
    cases = json.load(sys.stdin)
    json.dump({name: reference(case) for name, case in cases.items()}, sys.stdout)
