"""A sweep in the dashboard, against the real service with real worker processes: the compare page opens it
grouped by its axes with seeds collapsed, lists it under Compare, and cancels a running one."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import LiveServer
from tests.service_fixtures import TINY_CONFIG, wait_until

pytestmark = pytest.mark.browser

TRAIN_TIMEOUT_MS = (
    180_000  # a bound on waiting for training under a loaded machine (xdist), not a speed check
)
HARMFUL = [{"name": "harmful", "expression": "-0.1*(abs(theta)<0.05)"}]


def post_sweep(server: LiveServer, **body: Any) -> dict[str, Any]:
    return server.post_json("/api/sweeps", {"env": "CartPole-v1", "config": TINY_CONFIG, **body})


def test_compare_opens_a_sweep_grouped_by_its_axes_and_cancels_one(
    live_server: LiveServer, page: Page, console, screenshot: Callable[[str], Path]
) -> None:
    server = live_server  # the real service, two worker slots
    done = post_sweep(
        server,
        name="methods",
        total_steps=256,
        grid={"method": ["ppo", "naive"], "helpers": {"harmful": HARMFUL}, "seed": [1, 2]},
    )
    page.goto(server.url + f"/#/compare?sweep={done['id']}")
    expect(page.get_by_role("heading", name="Sweep 1: methods")).to_be_visible()
    # Grouped by the axes that vary (method), seeds collapsed: two groups of two runs.
    summary = page.locator(".summary-table tbody tr")
    expect(summary).to_have_count(2)
    expect(summary.nth(0).get_by_role("cell").nth(0)).to_have_text(re.compile("method=ppo"))
    expect(summary.nth(1).get_by_role("cell").nth(0)).to_have_text(re.compile("method=naive"))
    for row in (summary.nth(0), summary.nth(1)):
        expect(row.get_by_role("cell").nth(1)).to_have_text("2")
        expect(row.get_by_role("cell").nth(2)).to_have_text("1, 2")
    expect(page.get_by_label("method", exact=True)).to_be_checked()
    expect(page.get_by_label("helpers", exact=True)).not_to_be_checked()  # one value only
    # Live: every run finishes on the page without a reload.
    expect(page.locator(".sweep-status")).to_contain_text("finished 4", timeout=TRAIN_TIMEOUT_MS)
    expect(page.get_by_role("button", name="Cancel sweep")).to_be_disabled()
    expect(page.locator('[data-chart="compare"] .chart')).to_have_attribute(
        "data-points", re.compile(r"^[1-9]\d*$"), timeout=TRAIN_TIMEOUT_MS
    )
    screenshot("sweep-compare")

    long = post_sweep(
        server, name="long", method="ppo", total_steps=1_000_000, grid={"seed": [1, 2, 3]}
    )
    page.goto(server.url + "/#/compare")
    sweeps = page.get_by_role("region", name="Sweeps")
    expect(sweeps.get_by_role("link", name=re.compile("Sweep 2 · long · 3 runs"))).to_be_visible()
    sweeps.get_by_role("link", name=re.compile("Sweep 2 · long")).click()
    expect(page).to_have_url(re.compile(rf"#/compare\?sweep={long['id']}"))
    expect(page.locator(".sweep-status")).to_contain_text("running", timeout=TRAIN_TIMEOUT_MS)
    page.get_by_role("button", name="Cancel sweep").click()
    expect(page.locator(".sweep-status")).to_contain_text("cancelled 3", timeout=TRAIN_TIMEOUT_MS)
    expect(page.get_by_role("button", name="Cancel sweep")).to_be_disabled()
    screenshot("sweep-cancelled")
    statuses = [run["status"] for run in server.get_json(f"/api/runs?sweep={long['id']}")["data"]]
    assert statuses == ["cancelled"] * 3

    assert console.errors == [], console.errors


def test_runs_that_end_while_the_page_loads_are_not_left_showing_their_older_state(
    make_settings: Callable[..., Any], make_live_server: Callable[..., Any], make_page, console
) -> None:
    """Short runs can start and finish while the compare page loads: the page is given their rows from before,
    and the status events that come meanwhile must still reach it (they did not: a sweep of fast runs stayed at
    "running 2" for good).

    One worker slot, taken by a long run, keeps the sweep queued until the page has asked for its rows; the
    answer is held until the sweep has trained, then given as it was when asked.
    """
    with make_live_server(make_settings(max_workers=1)) as server:
        blocker = server.post_json(
            "/api/runs",
            {
                "env": "CartPole-v1",
                "method": "ppo",
                "total_steps": 1_000_000,
                "config": TINY_CONFIG,
            },
        )
        sweep = post_sweep(
            server, name="quick", method="ppo", total_steps=256, grid={"seed": [1, 2]}
        )
        served: list[str] = []

        def answer_once_the_sweep_trained(route: Any) -> None:
            if served:  # the page's later refetches of the same list go through
                route.continue_()
                return
            response = route.fetch()
            served.extend(run["status"] for run in response.json()["data"])
            server.post_json(f"/api/runs/{blocker['id']}/cancel", {})
            wait_until(
                lambda: all(
                    run["status"] == "finished"
                    for run in server.get_json(f"/api/runs?sweep={sweep['id']}")["data"]
                ),
                timeout=TRAIN_TIMEOUT_MS / 1000,
                interval=0.2,
            )
            route.fulfill(response=response)

        page = make_page()
        page.route(re.compile(r"/api/runs\?sweep="), answer_once_the_sweep_trained)
        page.goto(server.url + f"/#/compare?sweep={sweep['id']}", timeout=TRAIN_TIMEOUT_MS)
        expect(page.locator(".sweep-status")).to_have_text(
            re.compile(r"^\s*finished 2\s*$"), timeout=TRAIN_TIMEOUT_MS
        )
        assert served == ["queued", "queued"], served  # the page was given the rows from before
        page.close()
    assert console.errors == [], console.errors
