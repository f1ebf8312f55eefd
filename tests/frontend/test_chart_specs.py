"""What the dashboard's charts draw (frontend_static/chartSpecs.js), run by node against hand-worked answers: the
run page's charts and their series, the curves handed to a chart (smoothing, raw curves, bands), the compare
chart's curves on one grid, and the uPlot series, bands, scales and axes a chart is built from."""

from __future__ import annotations

from typing import Any

import pytest

from tests.frontend.node_module import as_map, call_module

BLUE, ORANGE, GREEN, RED, PURPLE = "#2563eb", "#ea580c", "#16a34a", "#dc2626", "#9333ea"


def call(*calls: tuple[str, list[Any]]) -> list[Any]:
    return call_module("chartSpecs.js", *calls)


def one(name: str, *args: Any) -> Any:
    return call((name, list(args)))[0]


def by_id(specs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {spec["id"]: spec for spec in specs}


# --- colours ----------------------------------------------------------------------------------------------


def test_with_alpha_spells_the_hex_colour_as_rgba():
    assert one("withAlpha", RED, 0.16) == "rgba(220, 38, 38, 0.16)"
    assert one("withAlpha", BLUE, 0.45) == "rgba(37, 99, 235, 0.45)"


def test_helpers_take_the_colours_after_the_two_returns_and_wrap_around():
    colours = call(*[("helperColor", [i]) for i in (0, 1, 5, 6)])
    assert colours == [GREEN, RED, "#db2777", BLUE]


def test_groups_take_the_palette_in_order_and_wrap_around():
    assert call(*[("groupColor", [g]) for g in (0, 1, 8)]) == [BLUE, ORANGE, BLUE]


# --- the run page's charts -----------------------------------------------------------------------------


def test_charts_of_a_run_with_two_helpers_in_page_order():
    specs = one("runChartSpecs", ["upright", "harmful"])
    assert [s["id"] for s in specs] == [
        "return",
        "helper-upright",
        "helper-harmful",
        "helper-rewards",
        "gamma",
        "bonus",
        "policy-loss",
        "value-loss",
        "entropy",
        "sps",
    ]
    charts = by_id(specs)
    assert charts["return"]["always"] is True and charts["return"]["wide"] is True
    assert [(s["key"], s["label"], s["color"]) for s in charts["return"]["series"]] == [
        ("rollout/episode_return", "primary return", BLUE),
        ("rollout/shaped_return", "shaped return", ORANGE),
        ("episode/return", "episode returns", "rgba(37, 99, 235, 0.45)"),
    ]
    assert [(s["label"], s["color"]) for s in charts["helper-rewards"]["series"]] == [
        ("upright", GREEN),
        ("harmful", RED),
    ]
    assert charts["entropy"]["rightScale"] == {}
    assert [s.get("scale") for s in charts["entropy"]["series"]] == [None, "y2"]


def test_a_helper_chart_draws_z_with_its_band_and_the_flipped_fraction_dashed_on_the_right_axis():
    helper = by_id(one("runChartSpecs", ["upright", "harmful"]))["helper-harmful"]
    assert helper["helper"] == "harmful"
    assert helper["title"] == "Helper weight z: harmful"
    assert helper["rightScale"] == {"min": 0, "max": 1}
    z, flipped = helper["series"]
    assert z == {
        "key": "shaping/helper_weight_mean/harmful",
        "lower": "shaping/helper_weight_p10/harmful",
        "upper": "shaping/helper_weight_p90/harmful",
        "label": "z mean",
        "color": RED,  # the second helper's colour, the same as the rewards chart gives it
    }
    assert flipped == {
        "key": "shaping/helper_weight_flipped_fraction/harmful",
        "label": "flipped fraction",
        "color": RED,
        "scale": "y2",
        "dash": [5, 4],
        "faintless": True,
    }
    assert one("runChartSpecs", ["upright"])[1]["series"][0]["color"] == GREEN


def test_a_run_without_helpers_has_no_helper_charts():
    ids = [s["id"] for s in one("runChartSpecs", [])]
    assert ids == ["return", "gamma", "bonus", "policy-loss", "value-loss", "entropy", "sps"]


def test_spec_keys_are_the_curves_and_their_bands():
    charts = by_id(one("runChartSpecs", ["upright"]))
    helper_keys, bonus_keys, return_keys = call(
        ("specKeys", [charts["helper-upright"]]),
        ("specKeys", [charts["bonus"]]),
        ("specKeys", [charts["return"]]),
    )
    assert helper_keys == [
        "shaping/helper_weight_mean/upright",
        "shaping/helper_weight_p10/upright",
        "shaping/helper_weight_p90/upright",
        "shaping/helper_weight_flipped_fraction/upright",
    ]
    assert bonus_keys == ["shaping/bonus_reward_mean", "shaping/bonus_reward_std"]
    assert return_keys == ["rollout/episode_return", "rollout/shaped_return", "episode/return"]


# --- what a run-page chart is given ---------------------------------------------------------------------


def chart_data(
    chart_id: str, points: dict[str, tuple[list[float], list[float]]], smoothing: float
) -> Any:
    spec = by_id(one("runChartSpecs", ["upright"]))[chart_id]
    series = {key: {"steps": steps, "values": values} for key, (steps, values) in points.items()}
    return one("runChartData", spec, as_map(series), smoothing)


def test_a_chart_none_of_whose_curves_has_a_point_draws_nothing():
    assert chart_data("gamma", {"rollout/episode_return": ([0], [1.0])}, 0.6) is None
    assert chart_data("gamma", {"shaping/learned_gamma": ([], [])}, 0.6) is None


def test_smoothed_curves_carry_their_raw_points_faint_and_only_curves_with_points_are_drawn():
    # w = 0.5 on 1, 2, 3: 1, 5/3, 17/7 (the de-biased EMA); the shaped return has no points yet.
    data = chart_data("return", {"rollout/episode_return": ([0, 10, 20], [1.0, 2.0, 3.0])}, 0.5)
    assert data["x"] == [0, 10, 20]
    (curve,) = data["series"]
    assert curve["label"] == "primary return" and curve["color"] == BLUE
    assert curve["values"] == pytest.approx([1, 5 / 3, 17 / 7])
    assert curve["faint"] == [1, 2, 3]


def test_before_the_first_iteration_the_return_chart_draws_the_episodes_that_ended():
    data = chart_data("return", {"episode/return": ([12, 30], [12.0, 18.0])}, 0.6)
    assert data["x"] == [12, 30]
    (curve,) = data["series"]
    assert curve["label"] == "episode returns" and curve["width"] == 1
    assert curve["values"] == pytest.approx([12, (0.6 * 0.4 * 12 + 0.4 * 18) / (1 - 0.6**2)])
    assert "faint" not in curve  # thin already: no raw curve under it


def test_without_smoothing_there_is_no_faint_curve():
    data = chart_data("return", {"rollout/episode_return": ([0, 10], [1.0, 2.0])}, 0)
    assert data["series"][0]["values"] == [1, 2]
    assert "faint" not in data["series"][0]


def test_curves_with_different_steps_share_the_union_of_their_steps():
    points = {
        "rollout/episode_return": ([0, 10, 20], [1.0, 2.0, 3.0]),
        "rollout/shaped_return": ([10, 30], [5.0, 6.0]),
    }
    data = chart_data("return", points, 0)
    assert data["x"] == [0, 10, 20, 30]
    assert [s["values"] for s in data["series"]] == [[1, 2, 3, None], [None, 5, None, 6]]


def test_the_bonus_band_is_the_mean_plus_minus_its_standard_deviation():
    points = {
        "shaping/bonus_reward_mean": ([0, 10, 20], [1.0, 2.0, 3.0]),
        "shaping/bonus_reward_std": ([0, 10, 20], [0.5, 0.25, 1.0]),
    }
    (curve,) = chart_data("bonus", points, 0)["series"]
    assert curve["values"] == [1, 2, 3]
    assert curve["lower"] == [0.5, 1.75, 2]
    assert curve["upper"] == [1.5, 2.25, 4]


def test_a_helper_band_is_its_smoothed_p10_and_p90_and_the_flipped_fraction_has_no_faint_curve():
    steps = [0, 10, 20]
    points = {
        "shaping/helper_weight_mean/upright": (steps, [1.0, 2.0, 3.0]),
        "shaping/helper_weight_p10/upright": (steps, [0.0, 1.0, 2.0]),
        "shaping/helper_weight_p90/upright": (steps, [2.0, 3.0, 4.0]),
        "shaping/helper_weight_flipped_fraction/upright": (steps, [0.0, 0.5, 1.0]),
    }
    z, flipped = chart_data("helper-upright", points, 0.5)["series"]
    assert z["lower"] == pytest.approx([0, 2 / 3, 10 / 7])  # the EMA of 0, 1, 2 at w = 0.5
    assert z["upper"] == pytest.approx([2, 8 / 3, 24 / 7])
    assert z["faint"] == [1, 2, 3]
    assert "faint" not in flipped
    assert (flipped["scale"], flipped["dash"], flipped["color"]) == ("y2", [5, 4], RED)
    assert flipped["values"] == pytest.approx([0, 1 / 3, 5 / 7])


# --- the compare chart ------------------------------------------------------------------------------------


def compare_line(
    label: str, color: str, runs: list[tuple[int, list[int], list[float]]], agg_steps: list[int]
) -> dict[str, Any]:
    n = len(agg_steps)
    return {
        "group": {"label": label},
        "color": color,
        "agg": {
            "steps": agg_steps,
            "center": [float(i) for i in range(n)],
            "lower": [i - 0.5 for i in range(n)],
            "upper": [i + 0.5 for i in range(n)],
        },
        "curves": [
            {"run": {"id": run_id}, "steps": steps, "smooth": smooth}
            for run_id, steps, smooth in runs
        ],
    }


LINES = [
    compare_line(
        "method=implicit", BLUE, [(1, [0, 10], [1.0, 2.0]), (2, [0, 20], [3.0, 4.0])], [0, 10, 20]
    ),
    compare_line("method=ppo", ORANGE, [(3, [5, 10], [7.0, 8.0])], [5, 10]),
]


def test_compare_chart_draws_each_group_with_its_band_then_its_runs_faint_on_one_grid():
    data = one("compareChartData", LINES, {"showRuns": True})
    assert data["x"] == [0, 5, 10, 20]
    assert [s["label"] for s in data["series"]] == [
        "method=implicit (n=2)",
        "run 1",
        "run 2",
        "method=ppo (n=1)",
    ]
    implicit, run1, run2, ppo = data["series"]
    assert implicit["color"] == BLUE and implicit["width"] == 2
    assert implicit["values"] == [0, None, 1, 2]
    assert implicit["lower"] == [-0.5, None, 0.5, 1.5]
    assert implicit["upper"] == [0.5, None, 1.5, 2.5]
    assert run1 == {
        "label": "run 1",
        "color": "rgba(37, 99, 235, 0.45)",
        "values": [1, None, 2, None],
        "width": 1,
        "hideInLegend": True,
    }
    assert run2["values"] == [3, None, None, 4]
    assert ppo["values"] == [None, 0, 1, None]  # a group of one run draws no separate run curve


def test_compare_chart_without_individual_runs_draws_the_groups_only():
    data = one("compareChartData", LINES, {"showRuns": False})
    assert [s["label"] for s in data["series"]] == ["method=implicit (n=2)", "method=ppo (n=1)"]
    assert data["x"] == [0, 5, 10, 20]


def test_compare_chart_with_no_groups_is_empty():
    assert one("compareChartData", [], {"showRuns": True}) == {"x": [], "series": []}


# --- uPlot options --------------------------------------------------------------------------------------

HELPER_CURVES = [
    {
        "label": "z mean",
        "color": GREEN,
        "values": [1, 2],
        "faint": [1.5, 2.5],
        "lower": [0, 1],
        "upper": [2, 3],
    },
    {"label": "flipped fraction", "color": RED, "values": [0, 0.5], "scale": "y2", "dash": [5, 4]},
]


def test_plot_series_put_the_raw_curve_under_each_curve_and_its_band_edges_after_it():
    got = one("plotSeries", HELPER_CURVES, "env steps")
    series = got["series"]
    assert [s["label"] for s in series] == [
        "env steps",
        "z mean (raw)",
        "z mean",
        "z mean lower",
        "z mean upper",
        "flipped fraction",
    ]
    assert [s.get("scale") for s in series[1:]] == ["y", "y", "y", "y", "y2"]
    assert [s["stroke"] for s in series[1:]] == [
        "rgba(22, 163, 74, 0.22)",
        GREEN,
        "rgba(0,0,0,0)",
        "rgba(0,0,0,0)",
        RED,
    ]
    assert [s["width"] for s in series[1:]] == [1, 1.75, 0, 0, 1.75]
    assert series[5]["dash"] == [5, 4]
    assert got["mainIndex"] == [2, 5]
    assert got["bands"] == [{"series": [4, 3], "fill": "rgba(22, 163, 74, 0.16)"}]


def test_plot_columns_follow_the_order_of_the_plot_series():
    columns = one("plotColumns", {"x": [0, 10], "series": HELPER_CURVES})
    assert columns == [[0, 10], [1.5, 2.5], [1, 2], [0, 1], [2, 3], [0, 0.5]]


def test_points_are_marked_only_while_a_curve_is_too_short_to_draw_as_a_line():
    marked = call(("showsPoints", [1]), ("showsPoints", [2]), ("showsPoints", [3]))
    assert marked == [True, True, False]


def test_a_chart_without_a_right_scale_has_two_axes_and_automatic_ranges():
    got = one("plotScales", {})
    assert got["scales"] == {"x": {"time": False}, "y": {"auto": True}}
    assert [a["size"] for a in got["axes"]] == [34, 56]


def test_a_fixed_right_scale_gets_its_own_axis_on_the_right_without_grid_lines():
    fixed, automatic = call(
        ("plotScales", [{"rightScale": {"min": 0, "max": 1}}]), ("plotScales", [{"rightScale": {}}])
    )
    assert fixed["scales"]["y2"] == {"range": "<function>"}
    assert automatic["scales"]["y2"] == {"auto": True}
    right = fixed["axes"][2]
    assert right["scale"] == "y2" and right["side"] == 1
    assert right["grid"] == {"show": False}


def test_a_fixed_range_keeps_the_data_range_at_the_ends_it_does_not_fix():
    both, low, high = call(
        ("rangeWithin", [{"min": 0, "max": 1}, -3, 5]),
        ("rangeWithin", [{"min": 0}, -3, 5]),
        ("rangeWithin", [{"max": 1}, -3, 5]),
    )
    assert (both, low, high) == ([0, 1], [0, 5], [-3, 1])


def test_the_plot_is_rebuilt_when_a_curve_gains_a_band_but_not_when_only_its_values_change():
    plain = [{"label": "a", "color": BLUE, "values": [1]}]
    new_values = [{"label": "a", "color": BLUE, "values": [2, 3]}]
    banded = [{"label": "a", "color": BLUE, "values": [1], "lower": [0], "upper": [2]}]
    first, same, rebuilt = call(
        ("seriesSignature", [plain]),
        ("seriesSignature", [new_values]),
        ("seriesSignature", [banded]),
    )
    assert first == same
    assert first != rebuilt
