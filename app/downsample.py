"""A metric series reduced to what a chart can show: per bucket of consecutive points, its lowest and highest.

A chart ``W`` pixels wide draws at most ``W`` columns, and a column's ink is the span from its lowest to its
highest point, so keeping each bucket's minimum and maximum (in step order) draws the same picture as the whole
series with ``2 W`` points. The first and the last point are always kept exactly: the dashboard's stat strip
and a chart's right edge read the latest value.

Also the two numbers the compare page tabulates per run, computed here at full resolution so that a page
drawing the reduction still shows them exactly (the same arithmetic as ``frontend_static/stats.js``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt


def min_max_reduce(
    steps: Sequence[int] | npt.NDArray[np.int64],
    values: Sequence[float] | npt.NDArray[np.float64],
    max_points: int,
) -> tuple[list[int], list[float]]:
    """At most ``max_points`` points of the series, in step order: its first and last point, and between them
    the lowest and the highest point of each of ``(max_points - 2) // 2`` buckets of consecutive points (the
    first of equal ones; non-finite values are passed over unless a bucket has nothing else).

    A series that already fits comes back as it is.

    Raises:
        ValueError: ``max_points`` below 4 (two ends and one bucket), or steps and values of unequal length.
    """
    if max_points < 4:
        raise ValueError(f"max_points must be at least 4, not {max_points}")
    if len(steps) != len(values):
        raise ValueError(f"{len(steps)} steps but {len(values)} values")
    step_array = np.asarray(steps, dtype=np.int64)
    value_array = np.asarray(values, dtype=np.float64)
    n = step_array.size
    if n <= max_points:
        return step_array.tolist(), value_array.tolist()
    inner = value_array[1:-1]
    buckets = (max_points - 2) // 2
    # Every bucket holds at least two points: n > max_points makes inner.size / buckets > 2.
    starts = np.linspace(0, inner.size, buckets + 1).round().astype(np.int64)[:-1]
    counts = np.diff(np.append(starts, inner.size))
    position = np.arange(inner.size)
    keep = [np.zeros(1, dtype=np.int64)]
    for extreme in (np.fmin, np.fmax):  # fmin/fmax pass over NaN, as the chart does
        per_bucket = extreme.reduceat(inner, starts)
        hits = np.where(inner == np.repeat(per_bucket, counts), position, inner.size)
        first = np.minimum.reduceat(hits, starts)
        keep.append(
            np.where(first < inner.size, first, starts) + 1
        )  # an all-NaN bucket: its first point
    keep.append(np.array([n - 1], dtype=np.int64))
    kept = np.unique(np.concatenate(keep))  # sorted: a subsequence, in step order
    return step_array[kept].tolist(), value_array[kept].tolist()


def final_value(values: npt.NDArray[np.float64], count: int) -> float | None:
    """Mean of the last ``count`` finite values (None when there is none): stats.js ``finalValue``."""
    finite = values[np.isfinite(values)]
    return float(finite[-count:].mean()) if finite.size else None


def normalized_area_under_curve(
    steps: npt.NDArray[np.int64], values: npt.NDArray[np.float64]
) -> float | None:
    """The trapezoidal area under the finite points divided by the steps they span (one point: its value;
    none: None): the curve's average height over training, stats.js ``normalizedAreaUnderCurve``."""
    finite = np.isfinite(values)
    x, y = steps[finite].astype(np.float64), values[finite]
    if y.size == 0:
        return None
    span = x[-1] - x[0]
    if y.size == 1 or span <= 0:
        return float(y[-1])
    return float(np.sum(np.diff(x) * (y[1:] + y[:-1]) / 2) / span)
