"""index.html asks for a run page's or a compare page's first data before the dashboard's script runs, and
api.js takes those answers for exactly the same URLs: the run page's metric keys are its base charts' keys,
and the compare page's default metric and final points are the page's own, as chartSpecs.js defines them."""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import quote

from tests.frontend.node_module import call_module, run_node

RUNNER = Path(__file__).with_name("early_requests.mjs")
WIDTH = 1366
MAX_POINTS = 2 * WIDTH
"""charts.js displayPoints() at this width and a device pixel ratio of 1."""


def early_requests(*cases: dict[str, Any]) -> list[dict[str, Any]]:
    """What index.html's inline script fetches for each ``{"hash": ...}`` (innerWidth WIDTH, no token)."""
    cases = [{"innerWidth": WIDTH, "token": None, **case} for case in cases]
    return run_node(RUNNER, payload=cases)


def query(**params: object) -> str:
    """A query string as the browser's URLSearchParams writes it (and api.js's withQuery)."""
    return "&".join(f"{key}={quote(str(value), safe='')}" for key, value in params.items())


def urls(result: dict[str, Any]) -> list[str]:
    return [request["url"] for request in result["fetched"]]


def test_the_run_page_asks_early_for_the_run_its_methods_and_every_runs_charts() -> None:
    (specs,) = call_module("chartSpecs.js", ("runChartSpecs", [[]]))
    keys = [
        key
        for spec_keys in call_module("chartSpecs.js", *[("specKeys", [s]) for s in specs])
        for key in spec_keys
    ]
    (run,) = early_requests({"hash": "#/runs/12"})
    assert urls(run) == [
        "/api/runs/12",
        "/api/methods",
        f"/api/runs/12/metrics?{query(keys=','.join(keys), max_points=MAX_POINTS)}",
    ]
    assert run["answers"] == urls(run)
    # Each kept answer is already read whole, in the shape api.js reads (status, ok, text()).
    assert run["read"] == [
        {"url": url, "status": 200, "ok": True, "text": f"body of {url}"} for url in urls(run)
    ]


def test_the_compare_page_asks_early_for_each_named_runs_metric_the_runs_and_methods() -> None:
    metrics, final_points = call_module(
        "chartSpecs.js", ("COMPARE_METRICS", None), ("FINAL_POINTS", None)
    )
    default, chosen = early_requests(
        {"hash": "#/compare?runs=3,1"}, {"hash": "#/compare?runs=3,%201,3,x,0&metric=train/entropy"}
    )
    assert urls(default) == [
        f"/api/runs/3/metrics?{query(keys=metrics[0][0], max_points=MAX_POINTS, final_points=final_points)}",
        f"/api/runs/1/metrics?{query(keys=metrics[0][0], max_points=MAX_POINTS, final_points=final_points)}",
        "/api/runs/3",
        "/api/runs/1",
        "/api/methods",
    ]
    # The page's own parse: spaces trimmed, what is no positive integer dropped, a repeated run asked for once.
    entropy = query(keys="train/entropy", max_points=MAX_POINTS, final_points=final_points)
    assert urls(chosen) == [
        f"/api/runs/3/metrics?{entropy}",
        f"/api/runs/1/metrics?{entropy}",
        "/api/runs/3",
        "/api/runs/1",
        "/api/methods",
    ]


def test_other_addresses_ask_for_nothing_early_and_a_saved_token_is_sent() -> None:
    sweep, picker, runs, new, bad_sweep = early_requests(
        {"hash": "#/compare?sweep=4&runs=1"},
        {"hash": "#/compare?metric=train/entropy"},
        {"hash": "#/runs"},
        {"hash": "#/new"},
        {"hash": "#/compare?sweep=abc&runs=2"},
    )
    for nothing in (sweep, picker, runs, new):
        assert nothing == {"fetched": [], "answers": None, "read": None}
    assert urls(bad_sweep)[-2:] == [
        "/api/runs/2",
        "/api/methods",
    ]  # as the page: no sweep, so runs=2
    (with_token,) = early_requests({"hash": "#/runs/5", "token": "s3cret"})
    assert {r["authorization"] for r in with_token["fetched"]} == {"Bearer s3cret"}
