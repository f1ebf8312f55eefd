"""A metric series reduced to what a chart can show: per bucket of consecutive points, its lowest and highest.

A chart ``W`` pixels wide draws at most ``W`` columns, and a column's ink is the span from its lowest to its
highest point, so keeping each bucket's minimum and maximum (in step order) draws the same picture as the whole
series with ``2 W`` points. The first and the last point are always kept exactly: the dashboard's stat strip
and a chart's right edge read the latest value.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np


def min_max_reduce(
    steps: Sequence[int], values: Sequence[float], max_points: int
) -> tuple[list[int], list[float]]:
    """At most ``max_points`` points of the series, in step order: its first and last point, and between them
    the lowest and the highest point of each of ``(max_points - 2) // 2`` buckets of consecutive points.

    A series that already fits comes back as it is.

    Raises:
        ValueError: ``max_points`` below 4 (two ends and one bucket), or steps and values of unequal length.
    """
    if max_points < 4:
        raise ValueError(f"max_points must be at least 4, not {max_points}")
    if len(steps) != len(values):
        raise ValueError(f"{len(steps)} steps but {len(values)} values")
    n = len(steps)
    if n <= max_points:
        return list(steps), list(values)
    inner = np.asarray(values[1:-1], dtype=np.float64)
    buckets = (max_points - 2) // 2
    edges = np.linspace(0, inner.size, buckets + 1).round().astype(np.int64)
    keep = [0]
    for start, stop in itertools.pairwise(edges):
        chunk = inner[start:stop]
        low, high = int(np.argmin(chunk)), int(np.argmax(chunk))
        first, second = sorted((low, high))
        keep.append(1 + int(start) + first)
        if second != first:
            keep.append(1 + int(start) + second)
    keep.append(n - 1)
    return [int(steps[i]) for i in keep], [float(values[i]) for i in keep]
