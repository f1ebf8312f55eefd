"""Fixtures of the service tests: a fresh store per test, a fake runner, clients and a live server.

A module marked ``pytestmark = pytest.mark.all_stores`` runs each of its tests that use the ``store`` fixture
(through ``settings``, ``make_settings``, ``client``...) twice, ids ``[sqlite]`` and ``[postgresql]``: on a
fresh SQLite file, and on a fresh database of the session's PostgreSQL server. Unmarked modules stay on SQLite.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy.orm import Session

from app.config import Settings
from app.db.engine import make_engine
from app.main import create_app
from tests.postgres_server import PostgresServer, PostgresUnavailableError
from tests.service_fixtures import (
    FakeRunner,
    LiveServer,
    fresh_store_url,
    service_settings,
    wait_until,
)

with warnings.catch_warnings():
    # starlette 1.10 deprecates its httpx-based TestClient; it still works, and is what FastAPI documents.
    warnings.filterwarnings("ignore", message=".*starlette.testclient.*")
    from fastapi.testclient import TestClient


STORES = ("sqlite", "postgresql")
"""The run stores the service supports; ``all_stores`` modules run on each."""


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "store" in metafunc.fixturenames and metafunc.definition.get_closest_marker("all_stores"):
        # Module scope: a module's module-scoped fixtures (one shared service) are built once per store.
        metafunc.parametrize("store", STORES, indirect=True, scope="module")


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """One PostgreSQL server for the whole session (loopback, trust auth); tests create databases on it."""
    problem = None
    try:
        server = PostgresServer().start()
    except PostgresUnavailableError as error:
        problem = str(error)
    if problem is not None:  # failed, never skipped: CI installs the server (.ci/run)
        pytest.fail(problem, pytrace=False)
    yield server
    server.stop()


@pytest.fixture(scope="module")
def store(request: pytest.FixtureRequest) -> str:
    """``"sqlite"`` or ``"postgresql"``: the kind of run store the test's settings use."""
    return str(getattr(request, "param", "sqlite"))


@pytest.fixture
def make_settings(
    tmp_path: Path, store: str, request: pytest.FixtureRequest
) -> Callable[..., Settings]:
    """``make_settings(**overrides)``: settings on the test's store (``tmp_path/app.db``, or a database of
    its own on the PostgreSQL server, made at the first call), never read from REWARDLAB_* variables."""
    database_url: str | None = None

    def make(**overrides: Any) -> Settings:
        nonlocal database_url
        if "database_url" not in overrides:
            if database_url is None:  # every call of one test shares the store, as on SQLite
                database_url = fresh_store_url(request, store, tmp_path)
            overrides["database_url"] = database_url
        return service_settings(tmp_path, **overrides)

    return make


@pytest.fixture
def settings(make_settings: Callable[..., Settings]) -> Settings:
    return make_settings()


@pytest.fixture
def fake_runner() -> FakeRunner:
    return FakeRunner()


@pytest.fixture
def client(settings: Settings, fake_runner: FakeRunner) -> Iterator[TestClient]:
    with TestClient(create_app(settings, runner=fake_runner)) as test_client:
        yield test_client


@pytest.fixture
def make_client(make_settings: Callable[..., Settings]) -> Iterator[Callable[..., TestClient]]:
    """``make_client(settings, runner=None)``: a started client (real runner unless one is given).

    Set up after ``make_settings``, so its clients stop before the test's PostgreSQL database is dropped.
    """
    opened: list[TestClient] = []

    def make(settings: Settings, runner: Any = None) -> TestClient:
        test_client = TestClient(create_app(settings, runner=runner))
        test_client.__enter__()
        opened.append(test_client)
        return test_client

    yield make
    for test_client in reversed(opened):
        test_client.__exit__(None, None, None)


@pytest.fixture
def session_factory(settings: Settings) -> Iterator[Callable[[], Session]]:
    """Sessions on the test database (after a client created the schema)."""
    engine = make_engine(settings.database_url, pool_size=2)
    yield lambda: Session(engine)
    engine.dispose()


@pytest.fixture
def wait_for_status() -> Callable[..., dict[str, Any]]:
    """``wait_for_status(client, run_id, {"finished"}, timeout=30)``: the run's JSON once it is in one of them."""

    def wait(
        client: TestClient, run_id: int, statuses: set[str], *, timeout: float = 30.0
    ) -> dict[str, Any]:
        def reached() -> dict[str, Any] | None:
            run = client.get(f"/api/runs/{run_id}").json()
            return run if run["status"] in statuses else None

        try:
            return wait_until(reached, timeout=timeout)
        except AssertionError:
            raise AssertionError(
                f"run {run_id} did not reach {statuses}: {client.get(f'/api/runs/{run_id}').json()}"
            ) from None

    return wait


@pytest.fixture
def make_live_server() -> Callable[[Settings, Any], LiveServer]:
    """``with make_live_server(settings, runner) as server:`` the app on a real socket (``server.url``)."""
    return lambda settings, runner: LiveServer(create_app(settings, runner=runner))


@pytest.fixture
def live_server(settings: Settings, fake_runner: FakeRunner) -> Iterator[LiveServer]:
    with LiveServer(create_app(settings, runner=fake_runner)) as server:
        yield server


@pytest.fixture
def poll() -> Callable[..., Any]:
    """``poll(condition, timeout=...)``: :func:`wait_until` for tests."""
    return wait_until
