"""The dashboard's number formatting (frontend_static/format.js), run by node against known strings."""

from __future__ import annotations

from tests.frontend.node_module import call_module


def test_a_helper_weight_has_two_decimals_and_a_true_minus_sign():
    weights = call_module("format.js", *[("formatWeight", [w]) for w in (-0.824, 0.5, 0, -1)])
    assert weights == ["−0.82", "0.50", "0.00", "−1.00"]


def test_steps_are_shortened_to_three_significant_digits():
    steps = call_module("format.js", *[("formatSteps", [n]) for n in (12, 2048, 1234567, None)])
    assert steps == ["12", "2.05k", "1.23M", "–"]
