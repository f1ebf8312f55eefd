"""The pure parts of the run page's map of z (frontend_static/zMap.js), run by node against hand-worked answers:
the diverging colour of a value, the legend's and the axes' ticks, and where cells and states fall in pixels."""

from __future__ import annotations

from typing import Any

from tests.frontend.node_module import call_module

RED, WHITE, BLUE = [178, 24, 43], [247, 247, 247], [33, 102, 172]


def call(*calls: tuple[str, list[Any]]) -> list[Any]:
    return call_module("zMap.js", *calls)


def one(name: str, *args: Any) -> Any:
    return call((name, list(args)))[0]


def test_the_colour_is_white_at_zero_red_when_flipped_blue_when_trusted_and_clamped_beyond():
    assert call(
        ("zColor", [0, 2]),
        ("zColor", [-2, 2]),
        ("zColor", [2, 2]),
        ("zColor", [-5, 2]),
        ("zColor", [9, 2]),
    ) == [WHITE, RED, BLUE, RED, BLUE]


def test_the_colour_interpolates_linearly_between_stops():
    # z = 0.25 of bound 1 is halfway from white (247, 247, 247) to the 0.5 stop (103, 169, 207).
    assert one("zColor", 0.25, 1) == [175, 208, 227]
    # z = -0.75 is halfway from (239, 138, 98) to red (178, 24, 43): 208.5 -> 209, 81, 70.5 -> 71.
    assert one("zColor", -0.75, 1) == [209, 81, 71]
    assert one("zColor", 0.5, 1) == [103, 169, 207]


def test_the_scale_is_symmetric_in_value_but_not_in_hue():
    assert one("zColor", 0.3, 1) != one("zColor", -0.3, 1)
    assert one("zColor", 1.5, 3) == one("zColor", 0.5, 1)


def test_a_value_that_is_no_number_or_a_bound_that_is_none_is_grey():
    grey = [160, 160, 160]
    assert call(("zColor", ["NaN", 1]), ("zColor", [None, 1]), ("zColor", [0.5, 0])) == [grey] * 3


def test_css_colour_and_the_legend_gradient():
    assert one("cssColor", [1, 2, 3]) == "rgb(1, 2, 3)"
    gradient = one("legendGradient")
    assert gradient.startswith("linear-gradient(to right, rgb(178, 24, 43) 0%")
    assert "rgb(247, 247, 247) 50%" in gradient and gradient.endswith("rgb(33, 102, 172) 100%)")


def test_legend_ticks_are_the_bound_its_half_and_zero_left_to_right():
    ticks = one("legendTicks", 1.5)
    assert [t["value"] for t in ticks] == [-1.5, -0.75, 0, 0.75, 1.5]
    assert [t["label"] for t in ticks] == ["−1.5", "−0.75", "0", "0.75", "1.5"]
    assert [t["position"] for t in ticks] == [0, 0.25, 0.5, 0.75, 1]


def test_tick_labels_keep_three_significant_digits():
    labels = call(
        ("tickLabel", [1.23456]),
        ("tickLabel", [-0.000123]),
        ("tickLabel", [1e-15]),
        ("tickLabel", [25000]),
    )
    assert labels == ["1.23", "−1.2e-4", "0", "2.5e+4"]


def test_nice_ticks_are_round_steps_inside_the_range():
    assert one("niceTicks", -0.23, 0.23, 5) == [-0.2, -0.1, 0, 0.1, 0.2]
    assert one("niceTicks", 0.0, 1.0, 5) == [0, 0.2, 0.4, 0.6, 0.8, 1]
    assert one("niceTicks", -3.7, 12.2, 4) == [0, 5, 10]
    assert one("niceTicks", 1.0, 1.0, 5) == []


def test_the_grid_extent_is_half_a_cell_beyond_the_first_and_last_centres():
    assert one("gridExtent", [0, 1, 2, 3]) == [-0.5, 3.5]
    assert one("gridExtent", [-1, 1]) == [-2, 2]
    assert one("gridExtent", [4]) == [3.5, 4.5]


def test_values_map_to_pixels_with_y_growing_upward():
    assert one("valueToPixel", 0.5, [0, 2], 400) == 100
    assert one("valueToPixel", 0.5, [0, 2], 400, {"flip": True}) == 300
    assert one("valueToPixel", 2, [0, 2], 400, {"flip": True}) == 0


def test_cells_tile_the_plot_with_row_zero_at_the_bottom():
    # 3 x 2 grid in 100 x 50 pixels: columns at 0, 33, 67; row 0 (lowest y) is the bottom half.
    assert one("cellRect", 0, 0, 3, 2, 100, 50) == {"x": 0, "y": 25, "w": 33, "h": 25}
    assert one("cellRect", 1, 1, 3, 2, 100, 50) == {"x": 33, "y": 0, "w": 34, "h": 25}
    assert one("cellRect", 2, 1, 3, 2, 100, 50) == {"x": 67, "y": 0, "w": 33, "h": 25}
    # A cell's centre is where valueToPixel puts its grid value.
    cell = one("cellRect", 1, 0, 4, 4, 400, 400)
    assert cell["x"] + cell["w"] / 2 == one("valueToPixel", 1, [-0.5, 3.5], 400)


def test_default_variables_are_cartpoles_angle_pair_else_the_first_two():
    assert one("defaultVariables", ["x", "x_dot", "theta", "theta_dot"]) == ["theta", "theta_dot"]
    assert one("defaultVariables", ["torso_z", "torso_angle", "thigh_angle"]) == [
        "torso_z",
        "torso_angle",
    ]
