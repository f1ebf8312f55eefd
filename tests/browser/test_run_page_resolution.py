"""A long run's page draws a display-resolution reduction first, then every point (issue 17's first paint)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
from playwright.sync_api import Page, Route
from sqlalchemy.orm import Session

import core
from app.config import Settings
from app.db.crud.recording import record_metrics
from app.db.engine import make_engine
from tests.browser.test_runs_table import post_run
from tests.service_fixtures import wait_until

pytestmark = pytest.mark.browser

ITERATIONS = 6_000
"""More than the first paint asks for at a laptop's width (2 points per pixel column of the window)."""


def jagged_return(iteration: int) -> float:
    return 400.0 if iteration == 3_000 else float((iteration * 7919) % 200)


def test_a_long_runs_page_draws_a_reduction_first_then_every_point(
    make_settings: Callable[..., Settings],
    make_live_server: Any,
    idle_runner: Any,
    make_page: Callable[[], Page],
    console: Any,
) -> None:
    settings = make_settings()
    with make_live_server(settings, idle_runner) as server:
        run = post_run(server.url)
        engine = make_engine(settings.database_url)
        with Session(engine) as session, session.begin():
            for i in range(1, ITERATIONS + 1):
                event = core.Metrics(
                    iteration=i,
                    env_steps=64 * i,
                    values={"rollout/episode_return": jagged_return(i)},
                )
                record_metrics(session=session, run_id=run["id"], event=event)
        engine.dispose()

        page = make_page()
        asked: list[str] = []
        held: list[Route] = []

        def hold_the_full_resolution(route: Route) -> None:
            asked.append(route.request.url)
            if "max_points=" in route.request.url:
                route.continue_()
            else:
                held.append(route)  # answered below, once the reduced first paint was checked

        page.route("**/api/runs/*/metrics*", hold_the_full_resolution)
        page.goto(f"{server.url}/#/runs/{run['id']}")
        chart = page.locator('[data-chart="return"] .chart')
        first_paint = wait_until(lambda: int(chart.get_attribute("data-points") or 0), timeout=30)
        width = page.evaluate("() => window.innerWidth * window.devicePixelRatio")
        assert 0 < first_paint <= 2 * width < ITERATIONS
        # Playwright calls the route handler while it waits on the page, so wait through it.
        wait_until(lambda: page.wait_for_timeout(50) or held, timeout=30)
        assert "max_points=" in asked[0] and "max_points=" not in held[0].request.url

        held[0].continue_()
        page.wait_for_function(
            f"() => document.querySelector('[data-chart=\"return\"] .chart').dataset.points === '{ITERATIONS}'",
            timeout=30_000,
        )
        assert console.errors == [], console.errors
