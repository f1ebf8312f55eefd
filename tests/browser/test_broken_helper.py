"""A helper that is NaN on most steps is announced: in the form's preview, on the run page and in the runs list."""

from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import Page, expect

from tests.service_fixtures import TINY_CONFIG, wait_until

pytestmark = pytest.mark.browser

BROKEN = "0.1 * sqrt(x)"
"""NaN whenever the cart is left of centre: about half of CartPole's steps."""


def test_a_broken_helper_is_announced_in_the_preview_the_run_page_and_the_runs_list(
    page: Page, live_server, console, screenshot
) -> None:
    page.goto(live_server.url + "/#/new")
    page.get_by_label("Expression", exact=True).fill(BROKEN)
    expect(page.locator(".preview-warning")).to_contain_text("NaN or infinite on")

    run = httpx.post(
        f"{live_server.url}/api/runs",
        json={
            "env": "CartPole-v1",
            "method": "naive",
            "helpers": [{"name": "left_root", "expression": BROKEN}],
            "total_steps": 256,
            "config": TINY_CONFIG,
        },
    ).json()
    wait_until(
        lambda: httpx.get(f"{live_server.url}/api/runs/{run['id']}").json()["status"] == "finished",
        timeout=120,
    )
    page.goto(f"{live_server.url}/#/runs/{run['id']}")
    warning = page.get_by_test_id("run-warnings")
    expect(warning).to_be_visible()
    expect(warning).to_contain_text("helper 'left_root' was NaN or infinite on")
    # Naive shaping's helper weight is reported as what it is: fixed at 1.
    expect(page.locator(".fixed-weight")).to_have_text(" · fixed weight 1 (not learned)")
    screenshot("run-broken-helper")
    page.goto(f"{live_server.url}/#/runs")
    expect(page.locator(".helper-chip.helper-broken")).to_have_text("⚠ left_root")
    # The finished run is now the basis of the form's duration estimate (for any method of CartPole).
    page.goto(f"{live_server.url}/#/new")
    expect(page.get_by_test_id("run-estimate")).to_contain_text(
        "steps/s (median of the 1 latest finished run of CartPole-v1 (any method))"
    )
    expect(page.get_by_test_id("run-estimate")).to_contain_text(
        "It trains 100,352 steps: whole rollouts."
    )
    assert console.errors == []
