"""The min/max reduction of a metric series for drawing (app/downsample.py), checked against the series."""

import itertools

import numpy as np
import pytest

from app.downsample import final_value, min_max_reduce, normalized_area_under_curve


def bucket_extremes(values, max_points):
    """Each bucket's (min, max) of the interior points, with the buckets min_max_reduce uses."""
    inner = np.asarray(values[1:-1])
    edges = np.linspace(0, inner.size, (max_points - 2) // 2 + 1).round().astype(int)
    return [(inner[a:b].min(), inner[a:b].max()) for a, b in itertools.pairwise(edges)]


@pytest.mark.parametrize(("n", "max_points"), [(10_000, 2732), (1_001, 4), (5, 4), (100, 99)])
def test_the_reduction_keeps_the_ends_and_every_buckets_lowest_and_highest_point_in_order(
    n, max_points
):
    rng = np.random.default_rng(n)
    steps = list(range(2048, 2048 * (n + 1), 2048))
    values = list(np.cumsum(rng.normal(size=n)))
    drawn_steps, drawn_values = min_max_reduce(steps, values, max_points)

    assert len(drawn_steps) <= max_points
    assert (drawn_steps[0], drawn_values[0]) == (steps[0], values[0])
    assert (drawn_steps[-1], drawn_values[-1]) == (steps[-1], values[-1])
    assert all(a < b for a, b in itertools.pairwise(drawn_steps))  # a subsequence, in order
    kept = dict(zip(steps, values, strict=True))
    assert all(kept[s] == v for s, v in zip(drawn_steps, drawn_values, strict=True))
    drawn = set(drawn_values)
    for low, high in bucket_extremes(values, max_points):
        assert low in drawn and high in drawn
    assert max(drawn_values) == max(values) and min(drawn_values) == min(values)


def test_a_series_that_fits_comes_back_whole():
    assert min_max_reduce([1, 2, 3], [0.5, 0.25, 1.0], 4) == ([1, 2, 3], [0.5, 0.25, 1.0])


def test_a_flat_series_keeps_one_point_per_bucket():
    steps, values = min_max_reduce(list(range(1000)), [1.0] * 1000, 100)
    assert len(steps) == 2 + 49 and set(values) == {1.0}


def test_nonsense_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="at least 4"):
        min_max_reduce([1, 2, 3, 4, 5], [0.0] * 5, 3)
    with pytest.raises(ValueError, match="5 steps but 4 values"):
        min_max_reduce([1, 2, 3, 4, 5], [0.0] * 4, 4)


def reference_reduce(values, max_points):
    """The kept indices, bucket by bucket in Python: the first lowest and the first highest finite point."""
    inner = np.asarray(values[1:-1], dtype=float)
    edges = np.linspace(0, inner.size, (max_points - 2) // 2 + 1).round().astype(int)
    keep = {0, len(values) - 1}
    for a, b in itertools.pairwise(edges):
        chunk = inner[a:b]
        finite = np.flatnonzero(np.isfinite(chunk))
        if not finite.size:
            keep.add(1 + a)
            continue
        keep.add(1 + a + int(finite[np.argmin(chunk[finite])]))
        keep.add(1 + a + int(finite[np.argmax(chunk[finite])]))
    return sorted(keep)


@pytest.mark.parametrize("seed", range(5))
def test_the_reduction_is_the_bucket_by_bucket_one_with_ties_and_missing_values(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(50, 5000))
    values = rng.integers(0, 6, size=n).astype(float)  # few distinct values: many ties
    values[rng.random(n) < 0.2] = np.nan
    values[10:40] = np.nan  # whole buckets with no finite value
    steps = np.arange(n) * 64
    max_points = int(rng.integers(4, n))
    drawn_steps, _ = min_max_reduce(steps, values, max_points)
    assert drawn_steps == [int(steps[i]) for i in reference_reduce(values, max_points)]


def test_the_summaries_are_the_mean_of_the_last_values_and_the_average_height():
    steps = np.array([0, 10, 20, 40])
    values = np.array([1.0, 3.0, np.nan, 5.0])
    assert final_value(values, 2) == 4.0 and final_value(values, 10) == 3.0
    # Trapezoids over the finite points: (0,1)-(10,3) and (10,3)-(40,5), over 40 steps.
    assert normalized_area_under_curve(steps, values) == (10 * 2 + 30 * 4) / 40
    assert normalized_area_under_curve(steps[:1], values[:1]) == 1.0
    assert final_value(values[2:3], 5) is None
    assert normalized_area_under_curve(steps[2:3], values[2:3]) is None
