"""What the service tests and the browser tests share: test settings, a runner that trains nothing, and the app
served on a real loopback socket."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import socket
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
import uvicorn
from sqlalchemy import update
from sqlalchemy.orm import Session

import core
from app.config import Settings
from app.db.crud.runs import NewRun, create_run
from app.db.models import Run
from app.worker.recovery import this_host
from app.worker.runner import WorkerStatus

TINY_CONFIG = {"num_steps": 64, "num_minibatches": 2, "num_epochs": 2}
"""Rollouts of 64 steps: a 256-step CartPole run trains in well under a second once torch is imported."""


def run_body(**overrides: Any) -> dict[str, Any]:
    """A ``POST /api/runs`` body: a 256-step naive CartPole run in tiny rollouts, with ``overrides``."""
    body: dict[str, Any] = {
        "env": "CartPole-v1",
        "method": "naive",
        "total_steps": 256,
        "seed": 1,
        "config": dict(TINY_CONFIG),
    }
    body.update(overrides)
    return body


def loopback_listener(port: int = 0) -> socket.socket:
    """A TCP socket bound to 127.0.0.1:``port`` (0: a free one) for uvicorn's ``sockets=``.

    Made with ``IPPROTO_TCP`` named, not the default protocol 0: asyncio turns Nagle's algorithm off
    (TCP_NODELAY) only on sockets that say they are TCP, and without it every small answer (a run, the health
    check) waits about 40 ms for the client's delayed ACK. ``rewardlab serve`` binds its own sockets that way.
    """
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind(("127.0.0.1", port))
    return listener


class LiveServer:
    """The app served by uvicorn on a loopback port (``port=0``: a free one), in a thread."""

    def __init__(self, app: Any, port: int = 0) -> None:
        self.socket = loopback_listener(port)
        self.port = self.socket.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self.server = uvicorn.Server(
            uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=1, lifespan="on")
        )
        self.thread = threading.Thread(
            target=self.server.run, kwargs={"sockets": [self.socket]}, daemon=True
        )

    def __enter__(self) -> LiveServer:
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the live server did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *_exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)
        self.socket.close()

    def get_json(self, path: str) -> Any:
        with urllib.request.urlopen(self.url + path, timeout=10) as response:
            return json.loads(response.read())

    def post_json(self, path: str, body: Any) -> Any:
        request = urllib.request.Request(
            self.url + path,
            data=json.dumps(body).encode(),
            headers={"Content-Type": "application/json"},
            method="POST",
        )
        with urllib.request.urlopen(request, timeout=10) as response:
            return json.loads(response.read())

    def has_endpoint(self, path: str) -> bool:
        try:
            with urllib.request.urlopen(self.url + path, timeout=10):
                return True
        except urllib.error.HTTPError as error:
            return error.code != 404


def submit(client: Any, **overrides: Any) -> int:
    """POST :func:`run_body` with ``overrides``; the new run's id."""
    response = client.post("/api/runs", json=run_body(**overrides))
    assert response.status_code == 201, response.json()
    return response.json()["id"]


def service_settings(tmp_path: Path, **overrides: Any) -> Settings:
    """Settings on a fresh ``tmp_path/app.db``, fast timings, never read from REWARDLAB_* variables."""
    values: dict[str, Any] = {
        "host": "127.0.0.1",
        "database_url": f"sqlite:///{tmp_path / 'app.db'}",
        "artifact_root": tmp_path / "runs",
        "token": None,
        "max_workers": 2,
        "heartbeat_interval_s": 0.5,
        "stale_heartbeat_s": 30.0,
        "cancel_grace_s": 3.0,
        "scheduler_tick_s": 0.1,
        "worker_niceness": 0,
        "sse_poll_interval_s": 0.05,
    }
    values.update(overrides)
    return Settings(**values)


def insert_running_run(
    session: Session,
    *,
    source: str,
    worker_pid: int | None,
    runner_pid: int | None = None,
    host: str | None = None,
    heartbeat_age_s: float = 0.0,
) -> int:
    """A ``running`` run as a worker of ``host`` (this one by default) would have left it; its id."""
    run = create_run(
        session=session,
        run=NewRun(
            env="CartPole-v1",
            method="ppo",
            total_steps=1000,
            seed=1,
            status="running",
            source=source,
            worker_pid=worker_pid,
            worker_host=host or this_host(),
        ),
    )
    heartbeat = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=heartbeat_age_s)
    session.execute(
        update(Run).where(Run.id == run.id).values(runner_pid=runner_pid, heartbeat_at=heartbeat)
    )
    return run.id


def fresh_store_url(request: pytest.FixtureRequest, store: str, folder: Path) -> str:
    """The URL of a new, empty run store of kind ``store`` for the fixture that ``request`` belongs to.

    ``sqlite``: ``folder/app.db`` (what :func:`service_settings` uses by default). ``postgresql``: a database
    of its own on the session's ``postgres_server``, dropped when that fixture is torn down, so that tests
    never see each other's runs and the cluster does not grow with the suite.
    """
    if store == "sqlite":
        return f"sqlite:///{folder / 'app.db'}"
    if store != "postgresql":
        raise ValueError(f"unknown run store {store!r}")
    server = request.getfixturevalue("postgres_server")
    name = server.unique_name(request.node.name)
    url = server.create_database(name)
    request.addfinalizer(lambda: server.drop_database(name))
    return str(url)


class FakeRunner:
    """Records what the routes ask of the launcher; trains nothing (runs stay queued)."""

    def __init__(self) -> None:
        self.started: list[int] = []
        self.cancelled: list[tuple[int, bool]] = []
        self.shut_down = False

    def start(self, run_id: int) -> None:
        self.started.append(run_id)

    def cancel(self, run_id: int, *, force: bool = False) -> None:
        self.cancelled.append((run_id, force))

    def status(self, run_id: int) -> WorkerStatus:
        return WorkerStatus(run_id, "not_started")

    def shutdown(self) -> None:
        self.shut_down = True


def wait_until(condition: Callable[[], Any], *, timeout: float, interval: float = 0.05) -> Any:
    """Poll ``condition`` until it returns something truthy; fail after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        result = condition()
        if result:
            return result
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(interval)


def trained_run(client: Any, body: dict[str, Any], *, timeout: float) -> dict[str, Any]:
    """POST ``body`` to /api/runs through ``client`` (a TestClient) and wait for it to end; it must finish."""
    created = client.post("/api/runs", json=body)
    assert created.status_code == 201, created.text
    run_id = created.json()["id"]
    run: dict[str, Any] = wait_until(
        lambda: (
            (r := client.get(f"/api/runs/{run_id}").json())["status"] in ("finished", "failed")
            and r
        ),
        timeout=timeout,
    )
    assert run["status"] == "finished", run
    return run


class NoSceneEnv(gym.Env):
    """Trains (Box observations, two actions) but has no MuJoCo model and no renderer: no 3D view."""

    metadata: ClassVar[dict[str, list[str]]] = {"render_modes": []}
    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        super().reset(seed=seed)
        return np.zeros(2), {}

    def step(self, action: Any) -> Any:
        return np.zeros(2), 0.0, False, False, {}


@contextlib.contextmanager
def registered_env(env_id: str, entry_point: Any = NoSceneEnv) -> Iterator[str]:
    """``env_id`` registered with Gymnasium in this process for the block; core's per-id caches forget it."""
    gym.register(id=env_id, entry_point=entry_point, max_episode_steps=10)
    try:
        yield env_id
    finally:
        del gym.registry[env_id]
        core.viewer_support.cache_clear()
        core.describe_env.cache_clear()


def train_and_roll_out(
    run_dir: Path,
    env_id: str,
    helpers: tuple[core.HelperSpec, ...] = (),
    *,
    max_steps: int = 200,
) -> core.PolicyRollout:
    """A 128-step naive run of ``env_id`` in ``run_dir``, then a seed-0 rollout of its checkpoint."""
    config = core.make_train_config(
        env_id=env_id,
        method="naive",
        total_steps=128,
        seed=1,
        helpers=helpers,
        hyperparameters=TINY_CONFIG,
        run_dir=str(run_dir),
    )
    checkpoint = None
    for event in core.train(config):
        if isinstance(event, core.CheckpointSaved):
            checkpoint = event.path
    assert checkpoint is not None
    return core.rollout_policy(checkpoint, seed=0, max_steps=max_steps)
