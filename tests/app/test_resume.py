"""A run interrupted by a crash of the service continues from its last checkpoint (POST /api/runs/{id}/resume)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy.orm import Session

from app.db.engine import make_engine
from app.db.schema import upgrade_schema
from app.worker.recovery import pid_alive
from tests.service_fixtures import insert_running_run, submit, wait_until

BATCH = 256
TOTAL_STEPS = 160 * BATCH
"""40,960 CartPole steps in rollouts of 256: a checkpoint every 4,096 steps (a tenth), 16 iterations apart."""
KILL_AFTER_STEPS = 18_000
"""Past four checkpoints, with iterations recorded after the last one (which the resume must drop)."""
STARTS_WITHIN_S = 120.0
"""A service start imports torch and gymnasium; generous for a machine busy with other work."""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextmanager
def service(tmp_path: Path, port: int, *extra_args: str) -> Iterator[subprocess.Popen[bytes]]:
    """``rewardlab serve`` on ``tmp_path``'s store, as a separate process (so it can be SIGKILLed)."""
    env = {
        **os.environ,
        "REWARDLAB_DATABASE_URL": f"sqlite:///{tmp_path / 'app.db'}",
        "REWARDLAB_RUNS_DIR": str(tmp_path / "runs"),
        "REWARDLAB_HEARTBEAT_INTERVAL_S": "0.3",
        "REWARDLAB_WORKER_NICENESS": "0",
        "REWARDLAB_VIEWER": "false",
    }
    env.pop("REWARDLAB_TOKEN", None)
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app",
            "serve",
            "--port",
            str(port),
            "--max-workers",
            "1",
            *extra_args,
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_until(lambda: healthy(port), timeout=STARTS_WITHIN_S, interval=0.2)
        yield process
    finally:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def healthy(port: int) -> bool:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def series(client: httpx.Client, run_id: int, key: str) -> tuple[list[int], list[float]]:
    data = client.get(f"/api/runs/{run_id}/metrics", params={"keys": key}).json()["series"]
    points = data.get(key, {"steps": [], "values": []})
    return points["steps"], points["values"]


def train_until_killed(tmp_path: Path, port: int) -> tuple[int, dict[str, Any]]:
    """Start a run, SIGKILL the service once the run is past ``KILL_AFTER_STEPS``; the run and what it had."""
    with (
        service(tmp_path, port) as process,
        httpx.Client(base_url=f"http://127.0.0.1:{port}") as client,
    ):
        run_id = submit(
            client,
            method="ppo",
            total_steps=TOTAL_STEPS,
            config={"num_steps": BATCH, "num_minibatches": 4, "num_epochs": 4},
        )
        run = wait_until(
            lambda: (
                (r := client.get(f"/api/runs/{run_id}").json())["env_steps"] >= KILL_AFTER_STEPS
                and r
            ),
            timeout=STARTS_WITHIN_S + 120,
            interval=0.1,
        )
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    # The orphaned worker notices within a heartbeat that its service is gone, and exits.
    wait_until(lambda: not pid_alive(run["worker_pid"]), timeout=120)
    return run_id, run


def test_a_run_interrupted_by_a_killed_service_resumes_and_finishes_exactly_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    port = free_port()
    timeline: list[str] = []
    started = time.monotonic()

    def note(event: str) -> None:
        timeline.append(f"{time.monotonic() - started:6.1f} s  {event}")

    run_id, before = train_until_killed(tmp_path, port)
    note(f"service SIGKILLed with run {run_id} at {before['env_steps']} env steps")

    with service(tmp_path, port) as _, httpx.Client(base_url=f"http://127.0.0.1:{port}") as client:
        run = client.get(f"/api/runs/{run_id}").json()
        assert run["status"] == "interrupted", run
        recorded_steps, _ = series(client, run_id, "train/entropy")
        note(f"restarted: run {run['status']}, {len(recorded_steps)} iterations recorded")
        # Whole checkpoints only: the kill may land while one is written (its step_*.pt.tmp stays behind, and
        # the service, which lists step_*.pt, never reads it).
        checkpoints = sorted(
            p.name for p in (tmp_path / "runs" / str(run_id) / "checkpoints").glob("step_*.pt")
        )
        checkpoint_step = int(checkpoints[-1].removeprefix("step_").removesuffix(".pt"))
        # Usually iterations came after it (they must go); the kill may also land just after a checkpoint.
        assert checkpoint_step <= recorded_steps[-1]

        response = client.post(f"/api/runs/{run_id}/resume")
        assert response.status_code == 202, response.text
        assert response.json()["status"] == "queued" and response.json()["resumes"] == 1
        assert response.json()["env_steps"] == checkpoint_step
        note(f"resumed from the checkpoint at {checkpoint_step} env steps")
        # A second resume of a run that is no longer interrupted is refused, and changes nothing.
        again = client.post(f"/api/runs/{run_id}/resume")
        assert (
            again.status_code == 409
            and "only an interrupted or failed run" in again.json()["detail"]
        )

        finished = wait_until(
            lambda: (
                (r := client.get(f"/api/runs/{run_id}").json())["status"] in ("finished", "failed")
                and r
            ),
            timeout=STARTS_WITHIN_S + 180,
            interval=0.2,
        )
        note(f"run {finished['status']} at {finished['env_steps']} env steps")
        assert finished["status"] == "finished", finished["error"]
        assert finished["env_steps"] == TOTAL_STEPS

        # Every iteration's step exactly once: none repeated, none missing.
        steps, entropy = series(client, run_id, "train/entropy")
        assert steps == list(range(BATCH, TOTAL_STEPS + 1, BATCH))
        episodes = client.get(f"/api/runs/{run_id}/metrics", params={"keys": "episode/return"})
        episode_steps = episodes.json()["series"]["episode/return"]["steps"]
        assert episode_steps == sorted(episode_steps)
        assert finished["summary"]["episodes"] == len(episode_steps)

        # The curve continues where it stopped: the policy's entropy right after the resume is the
        # checkpoint's (a fresh policy starts near ln 2 = 0.69), and so is the return level.
        at = steps.index(checkpoint_step)
        assert abs(entropy[at + 1] - entropy[at]) < 0.05
        assert entropy[0] - entropy[at] > 0.05
        _, returns = series(client, run_id, "rollout/episode_return")
        return_steps, _ = series(client, run_id, "rollout/episode_return")
        before_resume = [
            r for s, r in zip(return_steps, returns, strict=True) if s <= checkpoint_step
        ]
        after_resume = [
            r for s, r in zip(return_steps, returns, strict=True) if s > checkpoint_step
        ]
        first_returns = sum(before_resume[:3]) / 3
        last_before, first_after = sum(before_resume[-3:]) / 3, sum(after_resume[:3]) / 3
        note(
            f"mean return: first 3 iterations {first_returns:.1f}, last 3 before the checkpoint "
            f"{last_before:.1f}, first 3 after the resume {first_after:.1f}"
        )
        assert first_after > 0.6 * last_before
        assert first_after > 1.5 * first_returns

    with capsys.disabled():
        print("\nresume timeline:\n  " + "\n  ".join(timeline))


def test_only_an_interrupted_or_failed_service_run_can_be_resumed(client: Any) -> None:
    run_id = submit(client)
    response = client.post(f"/api/runs/{run_id}/resume")
    assert response.status_code == 409
    assert response.json()["detail"] == (
        f"run {run_id} is queued; only an interrupted or failed run can be resumed"
    )
    assert client.post("/api/runs/999999/resume").status_code == 404


def test_serve_with_resume_interrupted_queues_the_runs_a_crashed_service_left(
    make_settings: Any, make_client: Any, fake_runner: Any
) -> None:
    settings = make_settings(resume_interrupted=True)
    engine = make_engine(settings.database_url)
    upgrade_schema(engine)
    with Session(engine) as session, session.begin():
        # A run of a service that is gone (its pid is no longer alive) and left it running.
        orphan = insert_running_run(session, source="api", worker_pid=None, runner_pid=dead_pid())
    engine.dispose()

    client = make_client(settings, runner=fake_runner)
    run = client.get(f"/api/runs/{orphan}").json()
    assert run["status"] == "queued" and run["resumes"] == 1
    assert run["env_steps"] == 0  # it saved no checkpoint: it trains from the start


def dead_pid() -> int:
    finished = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    return int(finished.stdout)
