"""The local runner's warm workers: each run forked from a fork server that preloaded torch and the project.

Runs on SQLite only: the start method is the runner's own business; the store's part (the run's worker pid)
is what every test of test_worker.py checks on both stores.
"""

import os
import signal
import sys
from pathlib import Path

from app.worker.preload import PRELOAD
from app.worker.recovery import pid_alive
from tests.service_fixtures import submit

WITHIN_S = 120


def parent_pid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def modules_of(pid: int) -> str:
    """The Python modules a process has mapped: their shared objects, from /proc/PID/maps."""
    return Path(f"/proc/{pid}/maps").read_text()


def test_each_run_is_forked_from_the_preloaded_server_into_a_process_of_its_own(
    make_settings, make_client, wait_for_status, poll
):
    client = make_client(make_settings(max_workers=1, warm_workers=True))
    runner = client.app.state.runner
    assert runner.warm_workers and "torch" in PRELOAD and "app.worker.job" in PRELOAD

    workers, servers = [], set()
    for seed in (1, 2):
        run_id = submit(client, total_steps=1_000_000, seed=seed)
        pid = poll(
            lambda run_id=run_id: client.get(f"/api/runs/{run_id}").json()["worker_pid"],
            timeout=WITHIN_S,
        )
        poll(
            lambda run_id=run_id: client.get(f"/api/runs/{run_id}").json()["env_steps"] > 0,
            timeout=WITHIN_S,
        )
        server = parent_pid(pid)
        # Forked by the fork server (not the service), which holds torch's library already.
        assert server != os.getpid() and "libtorch" in modules_of(server)
        workers.append(pid)
        servers.add(server)
        client.post(f"/api/runs/{run_id}/cancel")
        assert (
            wait_for_status(client, run_id, {"cancelled"}, timeout=WITHIN_S)["status"]
            == "cancelled"
        )
        poll(lambda pid=pid: not pid_alive(pid), timeout=WITHIN_S)
    assert workers[0] != workers[1] and len(servers) == 1  # a fresh process per run, one server


def test_a_killed_fork_server_fails_its_running_run_with_the_reason_and_the_next_run_trains(
    make_settings, make_client, wait_for_status, poll
):
    client = make_client(make_settings(max_workers=1, warm_workers=True))
    first = submit(client, total_steps=1_000_000)
    pid = poll(lambda: client.get(f"/api/runs/{first}").json()["worker_pid"], timeout=WITHIN_S)
    server = parent_pid(pid)
    os.kill(server, signal.SIGKILL)
    poll(lambda: not pid_alive(server), timeout=WITHIN_S)
    # Nothing reports that worker's end any more: the runner stops it and says why, rather than leave a
    # run trained by a process it cannot watch.
    run = wait_for_status(client, first, {"failed"}, timeout=WITHIN_S)
    assert "fork server" in run["error"] and str(pid) in run["error"], run["error"]
    poll(lambda: not pid_alive(pid), timeout=WITHIN_S)

    second = submit(client, seed=2)
    run = wait_for_status(client, second, {"finished", "failed"}, timeout=WITHIN_S)
    assert run["status"] == "finished", run["error"]


def test_without_warm_workers_each_run_is_a_fresh_interpreter_spawned_by_the_service(
    make_settings, make_client, poll
):
    client = make_client(make_settings(max_workers=1, warm_workers=False))
    run_id = submit(client, total_steps=1_000_000)
    pid = poll(lambda: client.get(f"/api/runs/{run_id}").json()["worker_pid"], timeout=WITHIN_S)
    assert parent_pid(pid) == os.getpid()
    assert Path(f"/proc/{pid}/exe").resolve() == Path(sys.executable).resolve()
    client.post(f"/api/runs/{run_id}/cancel")
    poll(lambda: not pid_alive(pid), timeout=WITHIN_S)


def test_every_preloaded_module_imports():
    # The fork server skips a preload module that fails to import, silently: each must exist.
    import importlib

    for module in PRELOAD:
        importlib.import_module(module)
