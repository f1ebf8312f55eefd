"""The dashboard's numeric JavaScript (frontend_static/stats.js) against known values, run by node.

Each test sends calls to ``call_module.mjs`` (which imports the ES module as the browser does) and compares
the results with hand-computed numbers or with a numpy reference of the same formula.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from tests.frontend.node_module import call_module


def call(*calls: tuple[str, list[Any]]) -> list[Any]:
    """Results of ``stats.<name>(*args)`` for each call (NaN and infinities decoded)."""
    return call_module("stats.js", *calls)


def one(name: str, *args: Any) -> Any:
    return call((name, list(args)))[0]


def tensorboard_smoothing(values: list[float], weight: float) -> list[float]:
    """TensorBoard's resmoothDataset, transcribed: EMA of the finite points, divided by 1 - weight**n."""
    last, count, out = 0.0, 0, []
    for v in values:
        if not math.isfinite(v):
            out.append(v)
            continue
        last = last * weight + (1 - weight) * v
        count += 1
        out.append(last / (1 - weight**count))
    return out


# --- smoothing --------------------------------------------------------------------------------------------


def test_debiased_ema_matches_hand_computed_values():
    # w = 0.5: 0.5/0.5 = 1; (0.25 + 1)/0.75 = 5/3; (0.625 + 1.5)/0.875 = 17/7.
    assert one("debiasedEma", [1, 2, 3], 0.5) == pytest.approx([1, 5 / 3, 17 / 7], abs=1e-15)


def test_debiased_ema_first_point_is_not_pulled_towards_zero():
    assert one("debiasedEma", [10.0], 0.99) == pytest.approx([10.0])


def test_debiased_ema_matches_tensorboard_reference_on_a_noisy_curve():
    rng = np.random.default_rng(0)
    values = list(np.cumsum(rng.normal(size=500)) + 50.0)
    for weight in (0.0, 0.3, 0.6, 0.9, 0.99):
        got = one("debiasedEma", values, weight)
        assert got == pytest.approx(tensorboard_smoothing(values, weight), rel=1e-12), weight


def test_debiased_ema_passes_gaps_and_non_finite_points_through():
    gap, nan = call(("debiasedEma", [[1, None, 3], 0.5]), ("debiasedEma", [[1, "NaN", 3], 0.5]))
    # the gap does not advance the average: the third point is the second finite one
    assert gap[0] == 1 and gap[1] is None and gap[2] == pytest.approx((0.25 + 1.5) / 0.75)
    assert nan[0] == 1 and math.isnan(nan[1]) and nan[2] == pytest.approx((0.25 + 1.5) / 0.75)


def test_debiased_ema_leaves_a_constant_curve_exactly_constant():
    assert one("debiasedEma", [0.1] * 50, 0.9) == [0.1] * 50


def test_debiased_ema_with_zero_weight_is_the_identity():
    assert one("debiasedEma", [3, -1, 2], 0) == [3, -1, 2]


# --- mean and standard error ------------------------------------------------------------------------------


def test_mean_and_standard_error_of_four_numbers():
    got = one("meanAndStandardError", [1, 2, 3, 4])
    # sample variance (n - 1) = 5/3, se = sqrt(5/3) / 2
    assert got == {"mean": 2.5, "se": pytest.approx(math.sqrt(5 / 3) / 2, rel=1e-15), "n": 4}


def test_mean_and_standard_error_matches_numpy_and_skips_missing_values():
    rng = np.random.default_rng(1)
    samples = list(rng.normal(3.0, 2.0, size=37))
    got = one("meanAndStandardError", [*samples, None])
    assert got["n"] == 37
    assert got["mean"] == pytest.approx(np.mean(samples), rel=1e-13)
    assert got["se"] == pytest.approx(np.std(samples, ddof=1) / math.sqrt(37), rel=1e-13)


def test_standard_error_is_undefined_for_one_run_and_mean_for_none():
    single, empty = call(("meanAndStandardError", [[7.0]]), ("meanAndStandardError", [[]]))
    assert single["mean"] == 7.0 and math.isnan(single["se"]) and single["n"] == 1
    assert math.isnan(empty["mean"]) and empty["n"] == 0


def test_aggregate_of_aligned_runs_is_pointwise_mean_plus_minus_standard_error():
    runs = [
        {"steps": [0, 10, 20], "values": [0, 1, 2]},
        {"steps": [0, 10, 20], "values": [2, 3, 4]},
    ]
    got = one("aggregateSeries", runs)
    assert got["steps"] == [0, 10, 20]
    assert got["center"] == [1, 2, 3]
    # two values a +- 1: sample std sqrt(2), se = sqrt(2)/sqrt(2) = 1
    assert got["se"] == pytest.approx([1, 1, 1])
    assert got["lower"] == pytest.approx([0, 1, 2])
    assert got["upper"] == pytest.approx([2, 3, 4])
    assert got["n"] == [2, 2, 2]


def test_aggregate_interpolates_on_the_union_of_steps_and_counts_only_runs_that_reach_a_step():
    runs = [
        {"steps": [0, 10], "values": [0, 10]},
        {"steps": [0, 5, 20], "values": [4, 6, 12]},
    ]
    got = one("aggregateSeries", runs)
    assert got["steps"] == [0, 5, 10, 20]
    # at 5: run A interpolated 5, run B 6; at 10: A 10, B 6 + (12 - 6) * 5/15 = 8; at 20: B alone
    assert got["center"] == pytest.approx([2, 5.5, 9, 12])
    assert got["n"] == [2, 2, 2, 1]
    assert math.isnan(got["se"][3])
    assert got["lower"][3] == got["upper"][3] == 12


def test_aggregate_by_iqm_is_each_points_iqm_interval_and_matches_the_reports_band():
    from core.reproduce.report import curve_iqm_and_interval

    curves = np.random.default_rng(5).normal(100.0, 30.0, size=(7, 4))
    curves[2] = [
        400.0,
        -300.0,
        900.0,
        50.0,
    ]  # an outlier seed, which the IQM trims and the mean does not
    steps = [0, 10, 20, 30]
    runs = [{"steps": steps, "values": list(row)} for row in curves]
    got, by_mean = call(
        ("aggregateSeries", [runs, {"statistic": "iqm", "replicates": 4000}]),
        ("aggregateSeries", [runs]),
    )
    center, low, high = curve_iqm_and_interval(curves, replicates=4000)
    assert got["center"] == pytest.approx(list(center))
    width = high - low
    assert np.all(np.abs(np.array(got["lower"]) - low) <= 0.1 * width)
    assert np.all(np.abs(np.array(got["upper"]) - high) <= 0.1 * width)
    # Each point's band is that point's iqmInterval, so the table's and the curve's numbers agree.
    first = one("iqmInterval", list(curves[:, 1]), {"replicates": 4000})
    assert (got["lower"][1], got["upper"][1]) == (first["low"], first["high"])
    assert by_mean["center"] == pytest.approx(list(curves.mean(axis=0)))
    assert got["center"] != pytest.approx(by_mean["center"])


def test_aggregate_by_iqm_of_one_run_is_that_run_with_no_band():
    got = one("aggregateSeries", [{"steps": [0, 10], "values": [3.0, 5.0]}], {"statistic": "iqm"})
    assert got["center"] == got["lower"] == got["upper"] == [3.0, 5.0]


def test_interpolate_is_linear_inside_and_missing_outside():
    assert one("interpolate", [0, 10], [0, 1], [-1, 0, 2.5, 10, 11]) == [None, 0, 0.25, 1, None]


def test_thin_keeps_at_most_max_points_and_the_last():
    got = one("thin", list(range(101)), 11)
    assert got == list(range(0, 101, 10))


# --- area under the curve, final value --------------------------------------------------------------------


def test_area_under_curve_by_trapezoids():
    assert one("areaUnderCurve", [0, 1, 3], [0, 2, 2]) == 5  # 1 + 4


def test_area_under_curve_matches_numpy_trapezoid():
    x = list(np.sort(np.random.default_rng(2).uniform(0, 1e5, size=200)))
    y = list(np.sin(np.asarray(x) / 1e4) * 100)
    assert one("areaUnderCurve", x, y) == pytest.approx(np.trapezoid(y, x), rel=1e-12)


def test_normalized_area_is_the_average_height():
    flat, ramp, single = call(
        ("normalizedAreaUnderCurve", [[100, 200, 400], [3, 3, 3]]),
        ("normalizedAreaUnderCurve", [[0, 10], [0, 10]]),
        ("normalizedAreaUnderCurve", [[5], [7]]),
    )
    assert flat == pytest.approx(3)
    assert ramp == pytest.approx(5)
    assert single == 7


def test_final_value_is_the_mean_of_the_last_points():
    assert one("finalValue", [0, 0, 1, 2, 3, None], 3) == 2
    assert math.isnan(one("finalValue", [], 10))


# --- grouping ---------------------------------------------------------------------------------------------


def _run(run_id: int, seed: int, method: str = "implicit", **config: Any) -> dict[str, Any]:
    return {
        "id": run_id,
        "seed": seed,
        "env": "CartPole-v1",
        "method": method,
        "helpers": [{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}],
        "delay": 0,
        "total_steps": 1000,
        "config": config,
    }


DEFAULTS = {
    "implicit": {"learning_rate": 0.0003, "outer_learning_rate": 0.003},
    "ppo": {"learning_rate": 0.0003},
}


def test_group_runs_collapses_seeds():
    runs = [_run(1, 1), _run(2, 2), _run(3, 3, method="ppo"), _run(4, 4, method="ppo")]
    groups = one("groupRuns", runs, ["method", "seed"], DEFAULTS)
    assert [g["label"] for g in groups] == ["method=implicit", "method=ppo"]
    assert [[r["id"] for r in g["runs"]] for g in groups] == [[1, 2], [3, 4]]


def test_group_runs_reads_hyperparameters_with_their_defaults():
    # learning_rate given equal to the default and left out must land in the same group.
    runs = [_run(1, 1, learning_rate=0.0003), _run(2, 2), _run(3, 3, learning_rate=0.001)]
    groups = one("groupRuns", runs, ["learning_rate"], DEFAULTS)
    assert [[r["id"] for r in g["runs"]] for g in groups] == [[1, 2], [3]]
    assert groups[1]["label"] == "learning_rate=0.001"


def test_group_runs_without_keys_is_one_group_and_unknown_keys_are_na():
    all_runs, by_outer = call(
        ("groupRuns", [[_run(1, 1), _run(2, 2, method="ppo")], [], DEFAULTS]),
        ("groupRuns", [[_run(1, 1), _run(2, 2, method="ppo")], ["outer_learning_rate"], DEFAULTS]),
    )
    assert len(all_runs) == 1 and all_runs[0]["label"] == "all runs"
    assert [g["label"] for g in by_outer] == [
        "outer_learning_rate=0.003",
        "outer_learning_rate=n/a",
    ]


def test_sweep_runs_group_by_their_grid_labels_and_na_where_an_axis_did_not_apply():
    point = {"helpers": "harmful", "solver": "cg"}
    runs = [
        {**_run(1, 1), "sweep_point": {**point, "seed": 1}},
        {**_run(2, 2), "sweep_point": {**point, "seed": 2}},
        {
            **_run(3, 1, method="ppo"),
            "sweep_point": {"helpers": "harmful", "solver": None, "seed": 1},
        },
    ]
    groups = one("groupRuns", runs, ["helpers", "solver"], DEFAULTS)
    # The helper set's name, not its expressions; PPO has no solver: n/a, not the implicit default.
    assert [g["label"] for g in groups] == [
        "helpers=harmful, solver=cg",
        "helpers=harmful, solver=n/a",
    ]
    assert [[r["id"] for r in g["runs"]] for g in groups] == [[1, 2], [3]]


def test_differing_keys_never_include_the_seed():
    runs = [_run(1, 1), _run(2, 2, learning_rate=0.001)]
    keys = ["env", "method", "helpers", "seed", "learning_rate"]
    assert one("differingKeys", runs, keys, DEFAULTS) == ["learning_rate"]


def test_align_series_puts_gaps_where_a_series_has_no_point():
    got = one(
        "alignSeries",
        [{"steps": [1, 2, 4], "values": [10, 20, 40]}, {"steps": [2, 3], "values": [5, 6]}],
    )
    assert got == {"x": [1, 2, 3, 4], "ys": [[10, 20, None, 40], [None, 5, 6, None]]}


# --- histogram --------------------------------------------------------------------------------------------


def test_histogram_counts_with_the_last_bin_closed():
    got = one("histogram", [0, 0, 0.5, 1, 1, 1], 2)
    assert got["edges"] == [0, 0.5, 1]
    assert got["counts"] == [2, 4]
    assert got["count"] == 6


def test_histogram_of_equal_values_is_one_bin():
    got = one("histogram", [-0.1, -0.1], 10)
    assert got["counts"] == [2]
    assert got["edges"] == pytest.approx([-0.6, 0.4])


# --- helper verdicts ----------------------------------------------------------------------------------------

BANDS = {"keep_at_least": 0.5, "flip_at_most": -0.25, "window_fraction": 0.25}


def test_verdict_bands_match_core():
    from core.shaping.verdict import verdict_of

    weights = [1.2, 0.5, 0.4999, 0.0, -0.2, -0.25, -3.0]
    assert call(*(("verdictOf", [w, BANDS]) for w in weights)) == [verdict_of(w) for w in weights]


def test_seed_agreement_matches_core():
    from core import HelperVerdict, seed_agreement

    weights = [-1.0, -0.8, -1.2, 0.1, 1.0]
    verdicts = [
        HelperVerdict(
            verdict=v, weight=w, interval=(w, w), confidence=1.0, window_start_step=0, iterations=1
        )
        for w, v in zip(weights, ["flip", "flip", "flip", "fade", "keep"], strict=True)
    ]
    expected = seed_agreement(verdicts)
    assert expected is not None
    got = one(
        "seedAgreement", [{"verdict": v.verdict, "weight": v.weight} for v in verdicts], BANDS
    )
    assert got == {
        "verdict": expected.verdict,
        "weight": pytest.approx(expected.weight),
        "standardError": pytest.approx(expected.standard_error),
        "agreeing": expected.agreeing,
        "seeds": expected.seeds,
    }
    assert one("seedAgreement", [], BANDS) is None
    single = one("seedAgreement", [{"verdict": "keep", "weight": 0.9}], BANDS)
    assert single["standardError"] == 0 and single["agreeing"] == 1


# --- interquartile mean and its interval ----------------------------------------------------------------------


def test_interquartile_mean_matches_core():
    from core.reproduce.statistics import interquartile_mean

    samples = [[1.0, 2.0], [5.0, 1.0, 9.0, -3.0, 4.0], [100.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -50.0]]
    got = call(*(("interquartileMean", [s]) for s in samples))
    assert got == pytest.approx([interquartile_mean(s) for s in samples])
    assert math.isnan(one("interquartileMean", [[None, "NaN"]]))


def test_iqm_interval_matches_core_within_resampling_noise():
    from core.reproduce.statistics import bootstrap_interval

    values = list(np.random.default_rng(3).gamma(2.0, 10.0, size=10))
    ours = one("iqmInterval", values, {"replicates": 4000})
    reference = bootstrap_interval(values, replicates=4000)
    width = reference.high - reference.low
    assert ours["value"] == pytest.approx(reference.value)
    assert ours["low"] == pytest.approx(reference.low, abs=0.1 * width)
    assert ours["high"] == pytest.approx(reference.high, abs=0.1 * width)
    assert ours["n"] == 10
    assert one("iqmInterval", values, {"replicates": 500}) == one(
        "iqmInterval", values, {"replicates": 500}
    )


# --- alignment --------------------------------------------------------------------------------------------


def test_place_on_grid_puts_each_value_at_its_step_and_null_elsewhere():
    assert one("placeOnGrid", [0, 5, 10, 20], [5, 20], [7.0, 8.0]) == [None, 7, None, 8]
    assert one("placeOnGrid", [0, 5], [], []) == [None, None]
