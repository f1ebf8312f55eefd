"""After the API process dies and restarts, no run stays running without a live worker."""

import os
import signal
import socket
import subprocess
import sys

import httpx
import pytest
from sqlalchemy.orm import Session

from app.db.engine import make_engine
from app.db.schema import upgrade_schema
from app.worker.recovery import pid_alive
from tests.service_fixtures import insert_running_run

pytestmark = pytest.mark.all_stores


def dead_pid():
    """The pid of a process that has exited (and was reaped)."""
    result = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    pid = int(result.stdout)
    assert not pid_alive(pid)
    return pid


def test_start_up_ends_runs_left_running_without_a_live_worker(settings, make_client, fake_runner):
    engine = make_engine(settings.database_url)
    upgrade_schema(engine)
    gone = dead_pid()
    with Session(engine) as session, session.begin():
        ids = {
            "service_died": insert_running_run(
                session, source="api", worker_pid=gone, runner_pid=gone
            ),
            "cli_died": insert_running_run(session, source="cli", worker_pid=gone),
            "cli_alive": insert_running_run(session, source="cli", worker_pid=os.getpid()),
            "cli_silent": insert_running_run(
                session, source="cli", worker_pid=os.getpid(), heartbeat_age_s=3600
            ),
            "remote_silent": insert_running_run(
                session,
                source="api",
                worker_pid=1,
                runner_pid=1,
                host="elsewhere",
                heartbeat_age_s=3600,
            ),
            "remote_alive": insert_running_run(
                session, source="api", worker_pid=1, runner_pid=1, host="elsewhere"
            ),
        }
    engine.dispose()

    client = make_client(settings, runner=fake_runner)
    runs = {name: client.get(f"/api/runs/{run_id}").json() for name, run_id in ids.items()}
    assert runs["service_died"]["status"] == "interrupted"
    assert "service stopped" in runs["service_died"]["error"]
    assert runs["cli_died"]["status"] == "failed"
    assert f"pid {gone}" in runs["cli_died"]["error"]
    assert runs["cli_alive"]["status"] == "running"
    assert (
        runs["cli_silent"]["status"] == "failed"
        and "stopped reporting" in runs["cli_silent"]["error"]
    )
    assert runs["remote_silent"]["status"] == "interrupted"
    assert runs["remote_alive"]["status"] == "running"
    for name in ("service_died", "cli_died", "cli_silent", "remote_silent"):
        assert runs[name]["finished_at"] is not None and runs[name]["worker_pid"] is None


def free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_a_killed_service_leaves_no_run_running(tmp_path, settings, make_client, fake_runner, poll):
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = {
        **os.environ,
        "REWARDLAB_DATABASE_URL": settings.database_url,
        "REWARDLAB_RUNS_DIR": str(tmp_path / "runs"),
        "REWARDLAB_HEARTBEAT_INTERVAL_S": "0.3",
        "REWARDLAB_WORKER_NICENESS": "0",
    }
    env.pop("REWARDLAB_TOKEN", None)
    service = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--port", str(port), "--max-workers", "1"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        poll(lambda: _healthy(url), timeout=120)
        body = {
            "env": "CartPole-v1",
            "method": "ppo",
            "total_steps": 1_000_000,
            "config": {"num_steps": 64, "num_minibatches": 2},
        }
        run_id = httpx.post(url + "/api/runs", json=body).json()["id"]
        run = poll(lambda: _running_with_progress(url, run_id), timeout=120)
        worker_pid = run["worker_pid"]
        service.send_signal(signal.SIGKILL)
        service.wait(timeout=5)
    finally:
        if service.poll() is None:
            service.kill()
            service.wait()

    # The orphaned worker notices within a heartbeat, records why, and exits.
    poll(lambda: not pid_alive(worker_pid), timeout=60)
    client = make_client(settings, runner=fake_runner)  # the restarted service
    assert client.get("/api/runs", params={"status": "running"}).json()["count"] == 0
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["status"] == "interrupted"
    assert (
        "the service that started this worker exited" in run["error"]
    )  # written by the worker itself


def _healthy(url):
    try:
        return httpx.get(url + "/api/health", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False


def _running_with_progress(url, run_id):
    run = httpx.get(f"{url}/api/runs/{run_id}").json()
    return (
        run if run["status"] == "running" and run["worker_pid"] and run["env_steps"] > 0 else None
    )
