"""The dashboard's whole journey in headless Chromium against the real service with real worker processes.

Open the dashboard, pick a preset, see a bad expression refused with its characters marked, fix it and see the
preview, start a tiny CartPole run and watch it train live on its page with the charts drawing, start a second
(long) one, compare the two, cancel the long one; no console errors anywhere. Screenshots land in
test-artifacts/.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest
from playwright.sync_api import Locator, Page, expect
from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

pytestmark = pytest.mark.browser

PRESET = "CartPole with a harmful helper: CartPole-v1, implicit"
TINY = {"num_steps": "256", "num_minibatches": "4", "num_epochs": "2"}
"""8 iterations of 256 steps for a 2048-step run: a few seconds on one core, after the worker imports torch."""
TRAIN_TIMEOUT_MS = (
    180_000  # a bound on waiting for training under a loaded machine (xdist), not a speed check
)


HAS_CURVE_JS = """selector => {
    const canvas = document.querySelector(selector);
    if (!canvas) return false;
    const { data } = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height);
    let coloured = 0;
    for (let i = 0; i < data.length; i += 4) {
        const [r, g, b, a] = [data[i], data[i + 1], data[i + 2], data[i + 3]];
        if (a > 128 && Math.max(r, g, b) - Math.min(r, g, b) > 80) coloured++;
    }
    return coloured > 20;
}"""
"""True once the canvas shows pixels of a saturated colour: curves and bands (axes, grid, labels are grey)."""


def wait_for_curve(page: Page, chart_id: str, timeout: float = 10_000) -> None:
    """Wait (polling in the page, no sleep) until the chart's canvas shows a curve. The canvas is looked up at
    each poll: a chart whose set of curves changes (its episodes come before its first iteration) is rebuilt."""
    selector = f'[data-chart="{chart_id}"] canvas'
    try:
        page.wait_for_function(HAS_CURVE_JS, arg=selector, timeout=timeout)
    except PlaywrightTimeoutError:
        points = page.locator(f'[data-chart="{chart_id}"] .chart').get_attribute("data-points")
        raise AssertionError(
            f"chart {chart_id!r} drew no curve within {timeout / 1000:.0f} s; it holds {points} points"
        ) from None


def fill_run_form(page: Page, *, steps: int, seed: int) -> None:
    page.get_by_label("Preset", exact=True).select_option(label=PRESET)
    expect(page.get_by_label("Environment", exact=True)).to_have_value("CartPole-v1")
    expect(page.get_by_label("Method", exact=True)).to_have_value("implicit")
    page.get_by_label("Steps", exact=True).fill(str(steps))
    page.get_by_label("Seed", exact=True).fill(str(seed))
    advanced = page.locator("details.advanced")
    if advanced.get_attribute("open") is None:
        page.get_by_text("Advanced: every hyperparameter").click()
    for name, value in TINY.items():
        page.get_by_label(name, exact=True).fill(value)


def expect_chart_drawn(page: Page, chart_id: str, *, timeout: float | None = None) -> Locator:
    card = page.locator(f'[data-chart="{chart_id}"]')
    expect(card).to_be_visible(timeout=timeout)
    expect(card.locator(".chart")).to_have_attribute(
        "data-points", re.compile(r"^[1-9]\d*$"), timeout=timeout
    )
    canvas = card.locator("canvas")
    expect(canvas).to_have_count(1)
    wait_for_curve(page, chart_id)
    return card


def test_dashboard_journey(
    page: Page,
    live_server,
    console,
    screenshot: Callable[[str], Path],
    stand_ins,
) -> None:
    stand_ins(page, live_server)
    # Open: the runs page is the home page; go to New run through the sidebar.
    page.goto(live_server.url + "/")
    expect(page.get_by_role("heading", name="Runs", exact=True)).to_be_visible()
    expect(page.get_by_role("status").filter(has_text="Live")).to_be_visible()
    nav = page.get_by_role("navigation", name="Main")
    nav.get_by_role("link", name="New run").click()
    expect(page.get_by_role("heading", name="New run", exact=True)).to_be_visible()
    expect(page).to_have_url(re.compile(r"#/new$"))

    # Pick a preset: the form fills in, the variables of CartPole are listed beside the editor.
    fill_run_form(page, steps=2048, seed=1)
    expression = page.get_by_label("Expression", exact=True)
    expect(expression).to_have_value("-0.1 * (abs(theta) < 0.05)")
    expect(page.get_by_label("Helper name", exact=True)).to_have_value("cartpole_harmful")
    reference = page.get_by_role("complementary", name="Expression reference")
    expect(reference.get_by_role("button", name="theta_dot")).to_be_visible()
    expect(reference.get_by_text("clip(x, lo, hi)")).to_be_visible()

    # A bad expression: the error under the field, the offending characters marked.
    expression.fill("-0.1 * (abs(thta) < 0.05)")
    expect(expression).to_have_attribute("aria-invalid", "true")
    expect(page.get_by_text("unknown name 'thta'")).to_be_visible()
    expect(page.locator("mark.expr-error-span")).to_have_text("thta")
    expect(page.get_by_text("Characters 13–16: “thta”.")).to_be_visible()
    screenshot("new-run-error")

    # Fixed: valid, and the preview histogram of its values on a random rollout.
    expression.fill("-0.1 * (abs(theta) < 0.05)")
    expect(page.get_by_role("status").filter(has_text="Valid")).to_be_visible()
    expect(expression).not_to_have_attribute("aria-invalid", "true")
    expect(page.locator("mark.expr-error-span")).to_have_count(0)
    histogram = page.get_by_role(
        "img", name=re.compile(r"^Histogram of 256 helper values from -0\.1 to 0$")
    )
    expect(histogram).to_be_visible()
    expect(
        page.get_by_text(re.compile(r"256 transitions under random actions: mean -0\.0\d+"))
    ).to_be_visible()
    screenshot("new-run")

    # Start: the run page opens and shows the run training live, charts drawing, without a reload.
    page.get_by_role("button", name="Start run").click()
    expect(page).to_have_url(re.compile(r"#/runs/1$"))
    expect(page.get_by_role("heading", name="Run 1", exact=True)).to_be_visible()
    progress = page.get_by_role("progressbar", name="Run 1 progress")
    expect(progress).to_be_visible()
    navigations: list[str] = []
    page.on("framenavigated", lambda frame: navigations.append(frame.url))
    expect(progress).to_have_attribute("aria-valuenow", "100", timeout=TRAIN_TIMEOUT_MS)
    expect(page.locator(".badge-host")).to_have_text("finished", timeout=TRAIN_TIMEOUT_MS)
    for chart in ("return", "helper-cartpole_harmful", "policy-loss", "value-loss", "sps"):
        expect_chart_drawn(page, chart)
    assert not [url for url in navigations if "#/runs/1" not in url], navigations
    expect(page.get_by_role("link", name="Download CSV")).to_have_attribute(
        "href", "/api/runs/1/metrics.csv"
    )
    expect(page.get_by_role("button", name="Open 3D view")).to_be_enabled()
    expect(page.get_by_role("rowheader", name="num_steps")).to_be_visible()
    # The smoothing control redraws in place.
    page.get_by_label("Smoothing", exact=True).fill("0")
    expect(page.locator("output.smoothing-value")).to_have_text("0.00")
    page.get_by_label("Smoothing", exact=True).fill("0.6")
    screenshot("run-finished")

    # A second, long run (seed 2) to compare with and to cancel.
    nav.get_by_role("link", name="New run").click()
    fill_run_form(page, steps=200_000, seed=2)
    expect(page.get_by_role("status").filter(has_text="Valid")).to_be_visible()
    page.get_by_role("button", name="Start run").click()
    expect(page).to_have_url(re.compile(r"#/runs/2$"))
    expect(page.locator(".badge-host")).to_have_text("running", timeout=TRAIN_TIMEOUT_MS)
    expect_chart_drawn(page, "return", timeout=TRAIN_TIMEOUT_MS)
    screenshot("run-live")

    # Runs: both rows, live; select both and compare.
    nav.get_by_role("link", name="Runs").click()
    table = page.get_by_role("table", name="Runs")
    expect(table.get_by_role("link", name="Run 1", exact=True)).to_be_visible()
    expect(table.get_by_role("link", name="Run 2", exact=True)).to_be_visible()
    page.get_by_label("Select run 1", exact=True).check()
    page.get_by_label("Select run 2", exact=True).check()
    screenshot("runs")
    page.get_by_role("button", name="Compare (2)").click()
    expect(page).to_have_url(re.compile(r"#/compare\?runs=1,2$"))
    expect(page.get_by_role("heading", name="Compare", exact=True)).to_be_visible()
    # Seeds collapse: the two runs differ only in total_steps and seed; grouping by env and method only
    # gives one group of two runs with its IQM and 95% bootstrap band (or mean +- standard error).
    page.get_by_label("total_steps", exact=True).uncheck()
    summary = page.locator(".summary-table tbody tr")
    expect(summary).to_have_count(1)
    expect(summary.first.get_by_role("cell").nth(1)).to_have_text("2")
    expect(summary.first.get_by_role("cell").nth(2)).to_have_text("1, 2")
    expect_chart_drawn(page, "compare")
    subtitle = page.locator('[data-chart="compare"] .chart-subtitle')
    expect(subtitle).to_contain_text("interquartile mean of its runs")
    screenshot("compare-grouped")
    # The Statistic selector drives the curve's band as well as the table, and the URL keeps it.
    page.get_by_label("Statistic").select_option("mean")
    expect(subtitle).to_contain_text(
        "mean of its runs (smoothed first), shaded ± one standard error"
    )
    expect(page).to_have_url(re.compile(r"statistic=mean"))
    expect(page.locator(".summary-table thead")).to_contain_text("mean ± s.e.")
    expect_chart_drawn(page, "compare")
    page.get_by_label("Statistic").select_option("iqm")
    expect(subtitle).to_contain_text("95% bootstrap interval")
    page.get_by_label("total_steps", exact=True).check()
    expect(summary).to_have_count(2)
    screenshot("compare")

    # Cancel the long run from its page.
    page.get_by_role("link", name="Run 2", exact=True).click()
    expect(page.get_by_role("heading", name="Run 2", exact=True)).to_be_visible()
    page.get_by_role("button", name="Cancel run").click()
    expect(page.locator(".badge-host")).to_have_text("cancelled", timeout=TRAIN_TIMEOUT_MS)
    expect(page.get_by_role("button", name="Cancel run")).to_be_disabled()
    expect(page.locator(".details-list")).not_to_contain_text("Worker")  # refetched once it ended
    screenshot("run-cancelled")

    assert console.errors == [], console.errors
