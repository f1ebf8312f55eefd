"""The min/max reduction of a metric series for drawing (app/downsample.py), checked against the series."""

import itertools

import numpy as np
import pytest

from app.downsample import min_max_reduce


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
