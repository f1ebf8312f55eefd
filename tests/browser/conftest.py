"""Fixtures of the browser tests: Debian's chromium driven by Playwright, and the service on a live port.

The service runs in a thread (uvicorn on a free 127.0.0.1 port) with a fresh SQLite file and real worker
processes, so a tiny CartPole run trains for real and its metrics reach the page through the event stream.
Screenshots go to ``test-artifacts/`` (git-ignored), kept as the CI run's artifacts.
"""

from __future__ import annotations

import json
import re
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("playwright")

from playwright.sync_api import (
    Browser,
    ConsoleMessage,
    Page,
    Playwright,
    Route,
    expect,
    sync_playwright,
)

from app.config import Settings
from app.main import create_app
from tests.service_fixtures import FakeRunner, LiveServer, service_settings

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
LAPTOP_VIEWPORT = {"width": 1366, "height": 768}
EXPECT_TIMEOUT_MS = 10_000
"""Default wait of ``expect(...)`` (it retries until then); waits for training pass their own."""

expect.set_options(timeout=EXPECT_TIMEOUT_MS)

EXPECTED_HTTP_ERRORS: tuple[tuple[int, str], ...] = (
    # A refused helper expression is a documented 422 of the validation endpoint; Chromium logs every
    # non-2xx response as a console error, so these and only these are expected.
    (422, "/api/helper-rewards/validate"),
    # The form asks for a duration estimate as it changes; while the form is invalid that is a 422 too.
    (422, "/api/runs/estimate"),
)
_HTTP_STATUS = re.compile(r"status of (\d{3})")


def launch_chromium(playwright: Playwright) -> Browser:
    """Debian's chromium (never a browser downloaded by Playwright)."""
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: apt-get install chromium (.ci/run does)")
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)


@pytest.fixture(scope="session")
def browser() -> Iterator[Browser]:
    with sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        yield browser
        browser.close()


@pytest.fixture
def make_settings(tmp_path: Path) -> Callable[..., Settings]:
    """``make_settings(**overrides)``: a fresh SQLite file in ``tmp_path``, never the REWARDLAB_* environment."""

    def make(**overrides: Any) -> Settings:
        return service_settings(tmp_path, **{"sse_poll_interval_s": 0.1, **overrides})

    return make


@pytest.fixture
def make_live_server() -> Callable[..., LiveServer]:
    """``with make_live_server(settings, runner=None, port=0) as server:`` (``runner=None``: real workers)."""
    return lambda settings, runner=None, port=0: LiveServer(
        create_app(settings, runner=runner), port=port
    )


@pytest.fixture
def idle_runner() -> FakeRunner:
    """A runner that starts nothing (runs stay queued): for tests that need no training."""
    return FakeRunner()


@pytest.fixture
def live_server(make_settings: Callable[..., Settings]) -> Iterator[LiveServer]:
    """The real service (real worker processes) on a free port."""
    with LiveServer(create_app(make_settings())) as server:
        yield server


@dataclass
class ConsoleWatch:
    """Console errors and uncaught exceptions of a page, less the expected HTTP statuses."""

    errors: list[str] = field(default_factory=list)
    allowed: list[tuple[int, str]] = field(default_factory=lambda: list(EXPECTED_HTTP_ERRORS))
    allowed_network_failures: list[str] = field(default_factory=list)
    """URL fragments whose failed connections are expected (a test that stops the server on purpose)."""

    def on_console(self, message: ConsoleMessage) -> None:
        if message.type != "error":
            return
        url = message.location.get("url", "")
        status = _HTTP_STATUS.search(message.text)
        if status and any(
            int(status.group(1)) == code and path in url for code, path in self.allowed
        ):
            return
        if "net::ERR_" in message.text and any(
            fragment in url or fragment in message.text
            for fragment in self.allowed_network_failures
        ):
            return
        self.errors.append(f"console.error: {message.text} ({url})")

    def on_page_error(self, error: Exception) -> None:
        self.errors.append(f"pageerror: {error}")


@pytest.fixture
def console() -> ConsoleWatch:
    return ConsoleWatch()


@pytest.fixture
def make_page(browser: Browser, console: ConsoleWatch) -> Iterator[Callable[[], Page]]:
    """``make_page()``: a laptop-sized page whose console errors and exceptions are collected in ``console``."""
    contexts = []

    def make() -> Page:
        context = browser.new_context(viewport=LAPTOP_VIEWPORT)
        context.set_default_timeout(15_000)
        contexts.append(context)
        page = context.new_page()
        page.on("console", console.on_console)
        page.on("pageerror", console.on_page_error)
        return page

    yield make
    for context in contexts:
        context.close()


@pytest.fixture
def page(live_server: LiveServer, make_page: Callable[[], Page]) -> Page:
    """A page for the live server; it is closed before the server stops (no stream left open at shutdown)."""
    return make_page()


@pytest.fixture
def screenshot(page: Page) -> Callable[[str], Path]:
    """``screenshot("runs")`` saves ``test-artifacts/runs.png`` (the whole page) and returns its path."""
    ARTIFACTS.mkdir(exist_ok=True)

    def take(name: str) -> Path:
        path = ARTIFACTS / f"{name}.png"
        # From the top: the sticky sidebar and aside where a person first sees them.
        page.evaluate("window.scrollTo(0, 0)")
        page.screenshot(path=str(path), full_page=True, timeout=60_000)  # slow under load
        return path

    return take


def sample_transitions(env_id: str, count: int) -> list[dict[str, Any]]:
    """Real transitions of ``env_id`` under random actions, in the evaluate endpoint's sample shape."""
    from core.rewards import sample_helper_inputs

    batch = sample_helper_inputs(env_id, num_steps=count, seed=0)
    return [
        {
            "obs": batch.obs[i].tolist(),
            "action": batch.action[i].tolist(),
            "next_obs": batch.next_obs[i].tolist(),
            "t": float(batch.t[i]),
            "done": bool(batch.done[i]),
        }
        for i in range(count)
    ]


def stand_in_for_missing_endpoints(page: Page, server: LiveServer) -> list[str]:
    """Serve the two endpoints the dashboard asked the service for, where the service lacks them.

    ``GET /api/envs/{id}/samples`` (random-action transitions for the helper preview) and
    ``GET /api/helper-rewards/functions`` (the expression language's functions) are requested from the
    service; until they land, the page gets core's own data through Playwright routes, in the agreed shape.
    Returns the paths that are stood in for (none once the service has both).
    """
    stood_in = []
    if not server.has_endpoint("/api/envs/CartPole-v1/samples?count=4"):
        stood_in.append("/api/envs/{id}/samples")

        def samples(route: Route) -> None:
            match = re.search(r"/api/envs/([^/]+)/samples\?(.*)$", route.request.url)
            assert match is not None
            env_id = urllib.request.unquote(match.group(1))
            query = dict(p.split("=", 1) for p in match.group(2).split("&") if "=" in p)
            count = int(query.get("count", "256"))
            body = {"env": env_id, "seed": 0, "samples": sample_transitions(env_id, count)}
            route.fulfill(status=200, content_type="application/json", body=json.dumps(body))

        page.route(re.compile(r".*/api/envs/[^/]+/samples\?.*"), samples)
    if not server.has_endpoint("/api/helper-rewards/functions"):
        stood_in.append("/api/helper-rewards/functions")
        from core.rewards import HELPER_FUNCTIONS

        functions = [
            {"name": f.name, "signature": f.signature, "description": f.description}
            for f in HELPER_FUNCTIONS.values()
        ]
        body = json.dumps({"data": functions, "count": len(functions)})
        page.route(
            re.compile(r".*/api/helper-rewards/functions$"),
            lambda route: route.fulfill(status=200, content_type="application/json", body=body),
        )
    return stood_in


@pytest.fixture
def stand_ins() -> Callable[[Page, LiveServer], list[str]]:
    """``stand_ins(page, server)``: :func:`stand_in_for_missing_endpoints`."""
    return stand_in_for_missing_endpoints
