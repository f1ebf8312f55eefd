"""A long run's page draws a display-resolution reduction first, then every point (issue 17's first paint);
the compare page draws reductions, tabulates the server's exact numbers, and loads every point on a zoom."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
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


ITERATION_NUMBERS = range(1, ITERATIONS + 1)


def jagged_return(iteration: int) -> float:
    return 400.0 if iteration == 3_000 else float((iteration * 7919) % 200)


def record_returns(database_url: str, run_id: int, returns: list[float]) -> None:
    """``returns[i - 1]`` as iteration i's primary return, at 64 env steps an iteration."""
    engine = make_engine(database_url)
    with Session(engine) as session, session.begin():
        for i, value in enumerate(returns, start=1):
            event = core.Metrics(
                iteration=i, env_steps=64 * i, values={"rollout/episode_return": value}
            )
            record_metrics(session=session, run_id=run_id, event=event)
    engine.dispose()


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
        record_returns(
            settings.database_url, run["id"], [jagged_return(i) for i in ITERATION_NUMBERS]
        )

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


def test_the_compare_page_draws_reductions_tabulates_exact_numbers_and_zoom_loads_every_point(
    make_settings: Callable[..., Settings],
    make_live_server: Any,
    idle_runner: Any,
    make_page: Callable[[], Page],
    console: Any,
) -> None:
    settings = make_settings()
    with make_live_server(settings, idle_runner) as server:
        runs = [post_run(server.url) for _ in range(2)]
        returns = {}
        for k, run in enumerate(runs):
            returns[run["id"]] = [jagged_return(i) + 50 * k for i in ITERATION_NUMBERS]
            record_returns(settings.database_url, run["id"], returns[run["id"]])
        steps = 64 * np.arange(1, ITERATIONS + 1)

        page = make_page()
        requested: list[str] = []
        page.on("request", lambda request: requested.append(request.url))
        ids = ",".join(str(run["id"]) for run in runs)
        page.goto(f"{server.url}/#/compare?runs={ids}&metric=rollout/episode_return")
        chart = page.locator(".chart").first
        drawn = wait_until(lambda: int(chart.get_attribute("data-points") or 0), timeout=30)
        assert 0 < drawn < ITERATIONS  # the reductions' steps, not every iteration's
        # index.html asked for the first paint's data early (each run, its series, the methods), and the page
        # took every one of those answers instead of asking again.
        assert page.evaluate("() => [...window.rewardlabEarlyAnswers.keys()]") == []
        for run in runs:
            first_paint = [u for u in requested if f"/api/runs/{run['id']}/metrics?" in u]
            assert len(first_paint) == 1 and "final_points=10" in first_paint[0], first_paint
        for run in runs:
            cells = page.locator(
                "tr", has=page.get_by_role("link", name=f"Run {run['id']}", exact=True)
            )
            numbers = cells.locator("td.numeric")
            wait_until(lambda numbers=numbers: numbers.count() == 3, timeout=30)
            points, final, auc = (numbers.nth(i).inner_text() for i in range(3))
            values = np.array(returns[run["id"]])
            exact_final = values[-10:].mean()
            exact_auc = np.sum(np.diff(steps) * (values[1:] + values[:-1]) / 2) / (
                steps[-1] - steps[0]
            )
            assert points == str(ITERATIONS)
            assert float(final) == pytest.approx(exact_final, rel=5e-4)
            assert float(auc) == pytest.approx(exact_auc, rel=5e-4)
            # What the reduction alone would have tabulated is visibly off: the server's numbers are used.
            reduced = server.get_json(
                f"/api/runs/{run['id']}/metrics?keys=rollout/episode_return&max_points=512"
            )["series"]["rollout/episode_return"]["values"]
            assert abs(np.mean(reduced[-10:]) - exact_final) > 0.01 * exact_final

        # Zooming into the reduction loads every point.
        box = page.locator(".u-over").first.bounding_box()
        assert box is not None
        y = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + 0.4 * box["width"], y)
        page.mouse.down()
        page.mouse.move(box["x"] + 0.6 * box["width"], y, steps=5)
        page.mouse.up()
        page.wait_for_function(
            f"() => document.querySelector('.chart').dataset.points === '{ITERATIONS}'",
            timeout=30_000,
        )
        assert console.errors == [], console.errors


def record_iterations(database_url: str, run_id: int, iterations: range) -> None:
    """Iterations of a run with one helper ``upright``: a loss, the return and the helper's weight at each."""
    engine = make_engine(database_url)
    with Session(engine) as session, session.begin():
        for i in iterations:
            values = {
                "rollout/episode_return": 10.0 * i,
                "train/policy_loss": (-1.0) ** i,
                "shaping/helper_weight_mean/upright": 1.0 - 0.01 * i,
            }
            event = core.Metrics(iteration=i, env_steps=64 * i, values=values)
            record_metrics(session=session, run_id=run_id, event=event)
    engine.dispose()


def expect_every_chart_to_draw_8_points(page: Page) -> None:
    """The charts of :func:`record_iterations`' series come to hold iterations 1-8 (Playwright answers the
    page's requests while this waits)."""

    def points_drawn() -> dict[str, str | None]:
        page.wait_for_timeout(50)
        return {
            name: page.locator(f'[data-chart="{name}"] .chart').get_attribute("data-points")
            for name in ("return", "policy-loss", "helper-upright")
        }

    try:
        wait_until(lambda: set(points_drawn().values()) == {"8"}, timeout=30)
    except AssertionError:
        raise AssertionError(f"points drawn per chart, of 8 recorded: {points_drawn()}") from None


def test_points_recorded_while_the_helper_series_load_reach_every_chart(
    make_settings: Callable[..., Settings],
    make_live_server: Any,
    idle_runner: Any,
    make_page: Callable[[], Page],
    console: Any,
) -> None:
    """The first paint asks for the base charts' series, then for the helpers' series in a second answer of a
    later moment. Iterations recorded between the two answers stream to the page: each chart keeps them,
    although the helper answer already holds them (the base series' answer does not)."""
    settings = make_settings()
    with make_live_server(settings, idle_runner) as server:
        helpers = [{"name": "upright", "expression": "1 - abs(theta)"}]
        run = post_run(server.url, method="implicit", helpers=helpers)
        record_iterations(settings.database_url, run["id"], range(1, 2))

        page = make_page()
        held: list[Route] = []

        def hold_the_helper_series(route: Route) -> None:
            url = route.request.url
            if "max_points=" in url and "upright" in url:
                held.append(route)  # answered once more iterations are recorded
            else:
                route.continue_()

        page.route("**/api/runs/*/metrics*", hold_the_helper_series)
        page.goto(f"{server.url}/#/runs/{run['id']}")
        wait_until(lambda: page.wait_for_timeout(50) or held, timeout=30)
        record_iterations(settings.database_url, run["id"], range(2, 9))
        held[0].continue_()

        expect_every_chart_to_draw_8_points(page)
        assert console.errors == [], console.errors


def test_a_run_page_asks_for_its_first_data_once_and_catches_up_once_the_stream_is_live(
    make_settings: Callable[..., Settings],
    make_live_server: Any,
    idle_runner: Any,
    make_page: Callable[[], Page],
    console: Any,
) -> None:
    """index.html asks for the run and its first metrics before the page's script runs, and the page uses those
    answers (one request each). They predate the event stream: iterations stored before the stream is live
    reach the charts by one more request once it is."""
    settings = make_settings()
    with make_live_server(settings, idle_runner) as server:
        helpers = [{"name": "upright", "expression": "1 - abs(theta)"}]
        run = post_run(server.url, method="implicit", helpers=helpers)
        record_iterations(settings.database_url, run["id"], range(1, 2))

        page = make_page()
        requested: list[str] = []
        page.on("request", lambda request: requested.append(request.url))
        held: list[Route] = []
        page.route("**/api/events*", held.append)  # the stream connects once released below
        page.goto(f"{server.url}/#/runs/{run['id']}")
        chart = page.locator('[data-chart="policy-loss"] .chart')
        wait_until(
            lambda: page.wait_for_timeout(50) or chart.get_attribute("data-points") == "1",
            timeout=30,
        )
        record_iterations(settings.database_url, run["id"], range(2, 9))
        wait_until(lambda: page.wait_for_timeout(50) or held, timeout=30)
        for route in held:
            route.continue_()

        expect_every_chart_to_draw_8_points(page)
        first_paint = [
            url
            for url in requested
            if "/metrics?keys=rollout%2Fepisode_return" in url and "max_points=" in url
        ]
        assert len(first_paint) == 1, first_paint
        assert requested.count(f"{server.url}/api/methods") == 1
        assert console.errors == [], console.errors


LOCALE_WATCH_JS = """(() => {
  // When the page first formats anything in the user's locale (an Intl object, a toLocale*String), and what
  // the page held when its return chart first drew.
  window.firstLocaleUse = null;
  const seen = (what) => { if (window.firstLocaleUse === null) window.firstLocaleUse = { what, at: performance.now() }; };
  for (const name of ["NumberFormat", "DateTimeFormat", "PluralRules", "RelativeTimeFormat", "Collator"]) {
    const original = Intl[name];
    Intl[name] = new Proxy(original, {
      construct(target, args) { seen(`Intl.${name}`); return Reflect.construct(target, args); },
      apply(target, self, args) { seen(`Intl.${name}`); return Reflect.apply(target, self, args); },
    });
  }
  for (const [owner, names] of [[Date.prototype, ["toLocaleString", "toLocaleDateString", "toLocaleTimeString"]], [Number.prototype, ["toLocaleString"]]]) {
    for (const name of names) {
      const original = owner[name];
      owner[name] = function (...args) { seen(name); return original.apply(this, args); };
    }
  }
  const mark = performance.mark.bind(performance);
  performance.mark = (name, ...rest) => {
    if (name === "run-page:first-chart-draw") {
      window.atFirstDraw = { at: performance.now(), infoGrid: document.querySelector(".run-info-grid") !== null };
    }
    return mark(name, ...rest);
  };
})();"""


def test_a_run_pages_first_paint_holds_only_the_header_and_charts(
    make_settings: Callable[..., Settings],
    make_live_server: Any,
    idle_runner: Any,
    make_page: Callable[[], Page],
    console: Any,
) -> None:
    """Issue 17's first paint: the return chart draws before the parts below the charts are attached, and
    before anything is formatted in the user's locale (the first Intl object of a tab starts ICU, tens of ms);
    both follow once it is painted."""
    settings = make_settings()
    with make_live_server(settings, idle_runner) as server:
        run = post_run(server.url)
        record_returns(settings.database_url, run["id"], [jagged_return(i) for i in range(1, 50)])

        page = make_page()
        page.context.add_init_script(LOCALE_WATCH_JS)
        page.goto(f"{server.url}/#/runs/{run['id']}")
        details = page.locator(".details-list")
        details.get_by_text("Created").wait_for()
        first_draw = page.evaluate("() => window.atFirstDraw")
        first_locale_use = page.evaluate("() => window.firstLocaleUse")
        assert first_draw is not None and first_draw["infoGrid"] is False, first_draw
        # The run's dates are in the details below the charts, in the user's locale.
        assert first_locale_use is not None and first_locale_use["at"] > first_draw["at"], (
            first_locale_use,
            first_draw,
        )
        assert page.locator("#run-tags").is_visible()
        assert page.locator('[data-chart="return"] .chart').get_attribute("data-points") == "49"
        assert console.errors == [], console.errors
