"""The helper verdict in the dashboard, against the real service with real worker processes: three seeds of the
implicit method train, the run page shows each helper's verdict beside its z chart (the API's, with its
interval and confidence), and the compare page says how many seeds agree."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest
from playwright.sync_api import Page, expect

from tests.browser.conftest import LiveServer
from tests.service_fixtures import TINY_CONFIG

pytestmark = pytest.mark.browser

TRAIN_TIMEOUT_MS = (
    180_000  # a bound on waiting for training under a loaded machine (xdist), not a speed check
)
HELPERS = [
    {"name": "harmful", "expression": "-0.1*(abs(theta)<0.05)"},
    {"name": "constant", "expression": "0.5"},
]


def post_run(server: LiveServer, seed: int) -> dict:
    body = {
        "env": "CartPole-v1",
        "method": "implicit",
        "helpers": HELPERS,
        "total_steps": 1024,
        "seed": seed,
        "config": TINY_CONFIG,
        "tags": ["verdicts"],
    }
    return server.post_json("/api/runs", body)


def test_the_run_and_compare_pages_show_each_helpers_verdict(
    live_server: LiveServer, page: Page, console, screenshot: Callable[[str], Path]
) -> None:
    server = live_server
    runs = [post_run(server, seed) for seed in (1, 2, 3)]
    first = runs[0]["id"]
    page.goto(server.url + f"/#/runs/{first}")
    expect(page.locator(".badge-host")).to_contain_text("finished", timeout=TRAIN_TIMEOUT_MS)
    weights = server.get_json(f"/api/runs/{first}/helper-weights")
    assert weights["final"] is True
    for helper in weights["helpers"]:
        verdict = helper["verdict"]
        assert verdict is not None, helper["name"]
        line = page.locator(f'[data-verdict="{helper["name"]}"] .verdict')
        expect(line.locator(".verdict-badge")).to_have_text(verdict["verdict"])
        expect(line).to_contain_text(f"{round(verdict['confidence'] * 100)}% confident")
        expect(line).to_contain_text(f"z̄ {verdict['weight']:.2f}".replace("-", "−"))
        expect(line).not_to_contain_text("provisional")
    screenshot("run-verdicts")

    for run in runs[1:]:
        page.goto(server.url + f"/#/runs/{run['id']}")
        expect(page.locator(".badge-host")).to_contain_text("finished", timeout=TRAIN_TIMEOUT_MS)
    page.goto(server.url + "/#/compare?runs=" + ",".join(str(r["id"]) for r in runs))
    table = page.get_by_role("region", name="Helper verdicts")
    expect(table.get_by_role("columnheader", name="harmful")).to_be_visible()
    cells = table.locator("td.verdict-cell")
    expect(cells).to_have_count(2)  # one group (the seeds collapse), two helpers
    expect(cells.first).to_contain_text(re.compile(r"[0-3]/3 seeds"))
    verdicts = [server.get_json(f"/api/runs/{r['id']}/helper-weights") for r in runs]
    weights_of_harmful = [v["helpers"][0]["verdict"]["weight"] for v in verdicts]
    mean = sum(weights_of_harmful) / 3
    expect(cells.first).to_contain_text(f"z̄ {mean:.2f}".replace("-", "−"))
    screenshot("compare-verdicts")
    assert console.errors == []
