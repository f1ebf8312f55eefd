"""The run page's map of z over two state variables, against the real service with real worker processes: a short
implicit CartPole run trains, its page draws the heat map of the harmful helper's z with the legend and the
visited states, and the checkpoint slider redraws it for another checkpoint; a naive run gets no map."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from playwright.sync_api import Page, expect

from tests.service_fixtures import TINY_CONFIG, LiveServer, wait_until

pytestmark = pytest.mark.browser

TRAIN_TIMEOUT_MS = (
    180_000  # a bound on waiting for training under a loaded machine (xdist), not a speed check
)
HARMFUL = {"name": "harmful", "expression": "-0.1 * (abs(theta) < 0.05)"}

CANVAS_COLOURS = """(canvas) => {
  const data = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
  const colours = new Set();
  let painted = 0;
  for (let k = 0; k < data.length; k += 4) {
    if (data[k + 3] === 0) continue;
    painted += 1;
    colours.add((data[k] << 16) | (data[k + 1] << 8) | data[k + 2]);
  }
  return { painted, colours: colours.size, total: data.length / 4 };
}"""


def test_the_run_page_draws_the_map_of_z_and_the_slider_changes_it(
    live_server: LiveServer, page: Page, console, screenshot: Callable[[str], Path]
) -> None:
    server = live_server
    run = server.post_json(
        "/api/runs",
        {
            "env": "CartPole-v1",
            "method": "implicit",
            "helpers": [HARMFUL],
            "total_steps": 768,
            "seed": 1,
            "config": {**TINY_CONFIG, "state_dependent_weights": True},
        },
    )
    # Open the page once the run has finished, so the map it first draws is the last checkpoint's (following
    # new checkpoints mid-run is the journey's part: tests/browser/test_viewer_browser.py).
    wait_until(
        lambda: server.get_json(f"/api/runs/{run['id']}")["status"] in ("finished", "failed"),
        timeout=TRAIN_TIMEOUT_MS / 1000,
        interval=0.5,
    )
    page.goto(server.url + f"/#/runs/{run['id']}")
    expect(page.locator(".badge-host")).to_contain_text("finished", timeout=TRAIN_TIMEOUT_MS)
    steps = [c["env_steps"] for c in server.get_json(f"/api/runs/{run['id']}/checkpoints")["data"]]
    assert len(steps) >= 2

    card = page.get_by_role("region", name="z over the state space")
    canvas = card.get_by_test_id("z-map-canvas")
    expect(canvas).to_have_attribute("data-checkpoint", str(steps[-1]), timeout=30_000)
    expect(card.get_by_label("x", exact=True)).to_have_value("theta")
    expect(card.get_by_label("y", exact=True)).to_have_value("theta_dot")
    expect(card.get_by_label("Helper")).to_have_value("harmful")
    drawn = canvas.evaluate(CANVAS_COLOURS)
    # The heat map fills the plot, 73% of the canvas (the margins hold the axes' labels).
    assert drawn["painted"] > 0.7 * drawn["total"], drawn
    assert drawn["colours"] > 20, drawn  # a scale of colours, the axes and the states, not a blank

    latest = server.get_json(f"/api/runs/{run['id']}/helper-weights/map?helper=harmful")
    legend = card.get_by_test_id("z-map-legend")
    expect(legend).to_contain_text("z of harmful")
    expect(legend).to_contain_text("flipped (z < 0)")
    expect(legend).to_contain_text("trusted (z > 0)")
    bound = latest["colour_bound"]
    top = str(float(f"{bound:.3g}")).removesuffix(".0")
    expect(legend.locator(".z-map-legend-tick").last).to_have_text(top)
    expect(legend.locator(".z-map-legend-tick").first).to_have_text("−" + top)
    expect(card.get_by_test_id("z-map-caption")).to_contain_text("Held: x = ")
    expect(card.get_by_test_id("z-map-caption")).to_contain_text("deterministic action")
    screenshot("run-z-map")

    before = canvas.evaluate("(c) => c.toDataURL()")
    slider = card.get_by_label("Checkpoint")
    slider.focus()
    slider.press("Home")
    expect(canvas).to_have_attribute("data-checkpoint", str(steps[0]), timeout=30_000)
    expect(card.get_by_test_id("z-map-checkpoint-label")).to_contain_text(f"1 of {len(steps)}")
    assert canvas.evaluate("(c) => c.toDataURL()") != before

    card.get_by_label("y", exact=True).select_option("x_dot")
    expect(card.get_by_test_id("z-map-caption")).to_contain_text("theta_dot = ")
    assert console.errors == []


def test_a_run_of_a_method_without_helper_weights_gets_no_map(
    live_server: LiveServer, page: Page, console
) -> None:
    run = live_server.post_json(
        "/api/runs",
        {
            "env": "CartPole-v1",
            "method": "naive",
            "helpers": [HARMFUL],
            "total_steps": 128,
            "config": TINY_CONFIG,
        },
    )
    page.goto(live_server.url + f"/#/runs/{run['id']}")
    expect(page.locator(".badge-host")).to_contain_text("finished", timeout=TRAIN_TIMEOUT_MS)
    expect(page.get_by_role("region", name="z over the state space")).to_have_count(0)
    assert console.errors == []
