"""The Ray backend against a real private Ray cluster (2 CPUs, loopback only) that the service starts itself.

One cluster serves the module (``ray.init`` takes a few seconds); runs are tiny CartPole runs. The tests that
need no such cluster (one hides ray, one runs a whole service with its own cluster in a subprocess) come
first, before it exists, and the shutdown test last, because it stops it.
"""

import datetime as dt
import ipaddress
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update
from sqlalchemy.orm import Session

import core
from app.cli import main as cli_main
from app.db.crud.runs import NewRun, create_run, read_run
from app.db.engine import make_engine
from app.db.models import Run
from app.db.schema import upgrade_schema
from app.main import create_app
from app.run_config import build_train_config
from app.worker.ray_runner import (
    LOOPBACK_ONLY_ENV,
    RAY_INSTALL_HINT,
    RayRunner,
    _keeping_sigterm_handler,
    _Task,
    import_ray,
)
from app.worker.recovery import end_orphaned_runs, pid_alive, this_host
from tests.service_fixtures import (
    TINY_CONFIG,
    FakeRunner,
    insert_running_run,
    run_body,
    service_settings,
    submit,
    wait_until,
)

ROOT = Path(__file__).resolve().parents[2]
LONG = 1_000_000
"""Steps of a run that trains until the test stops it."""

# Generous bounds on waits for real components (a Ray worker importing torch, a process exiting): a condition
# is polled, so a quick machine never waits for them, and a busy one (the suite beside a training run on
# every core) does not fail for being slow.
STARTS_WITHIN_S = 120
EXITS_WITHIN_S = 120
"""A process under load (two CPU-bound trainings beside the suite) took over 30 s to exit after its task."""
CANCELLED_WITHIN_S = 60
"""A cancel is honoured at the run's next event, or forced after the grace period (1 s here): seconds when
idle, but an iteration on a busy machine takes much longer."""


def get_run(client, run_id):
    return client.get(f"/api/runs/{run_id}").json()


def wait_for(client, run_id, statuses, timeout=float(4 * STARTS_WITHIN_S)):
    try:
        return wait_until(
            lambda: (run := get_run(client, run_id))["status"] in statuses and run,
            timeout=timeout,
        )
    except AssertionError:
        raise AssertionError(
            f"run {run_id} did not reach {statuses}: {get_run(client, run_id)}"
        ) from None


# --- without ray: these hide the package, so they run before the module's cluster exists -----------------


def test_without_ray_the_backend_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(
        sys.modules, "ray", None
    )  # what `import ray` finds when ray is not installed
    with pytest.raises(
        RuntimeError, match=RAY_INSTALL_HINT.replace("[", r"\[").replace("]", r"\]")
    ):
        import_ray()
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["serve", "--backend", "ray", "--db", str(tmp_path / "x.db"), "--no-viewer"])
    assert exit_info.value.code == 2
    assert RAY_INSTALL_HINT in capsys.readouterr().err


def test_the_default_backend_is_local_processes(tmp_path):
    assert service_settings(tmp_path).backend == "local"


def test_starting_ray_keeps_the_services_sigterm_handler():
    def graceful(signum, frame):
        pass

    previous = signal.signal(signal.SIGTERM, graceful)
    try:
        with _keeping_sigterm_handler():
            signal.signal(
                signal.SIGTERM, lambda signum, frame: sys.exit(signum)
            )  # what ray.init does
        assert signal.getsignal(signal.SIGTERM) is graceful
    finally:
        signal.signal(signal.SIGTERM, previous)


def free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def serve_command(tmp_path, port, *flags):
    command = [sys.executable, "-m", "app", "serve", "--backend", "ray", *flags]
    command += ["--port", str(port), "--db", str(tmp_path / "app.db"), "--no-viewer"]
    return [*command, "--artifact-root", str(tmp_path / "runs")]


SERVE_ENV = {
    k: v for k, v in os.environ.items() if not k.startswith("REWARDLAB_") and k != LOOPBACK_ONLY_ENV
} | {
    "REWARDLAB_HEARTBEAT_INTERVAL_S": "0.5",
    "REWARDLAB_WORKER_NICENESS": "0",
}


def _healthy(url):
    try:
        return httpx.get(url + "/api/health", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False


def _training(url, run_id):
    run = httpx.get(f"{url}/api/runs/{run_id}").json()
    return run if run["env_steps"] > 0 else None


def test_sigterm_to_the_service_interrupts_its_runs_and_stops_its_private_cluster(tmp_path):
    """The real `rewardlab serve --backend ray`, in its own process: uvicorn's graceful shutdown (not
    Ray's SIGTERM handler) runs, so the run is interrupted and no Ray process outlives the service."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    service = subprocess.Popen(
        serve_command(tmp_path, port, "--ray-num-cpus", "1"),
        cwd=ROOT,
        env=SERVE_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_until(lambda: _healthy(url), timeout=STARTS_WITHIN_S)
        run_id = httpx.post(url + "/api/runs", json=run_body(total_steps=LONG)).json()["id"]
        wait_until(lambda: _training(url, run_id), timeout=STARTS_WITHIN_S)
        ray_processes = _descendants(service.pid)
        assert ray_processes
        service.send_signal(signal.SIGTERM)
        # uvicorn re-raises the signal after its shutdown
        assert service.wait(timeout=EXITS_WITHIN_S) != 0
    finally:
        if service.poll() is None:
            service.kill()
            service.wait(timeout=5)
    wait_until(lambda: not any(pid_alive(pid) for pid in ray_processes), timeout=EXITS_WITHIN_S)
    engine = make_engine(f"sqlite:///{tmp_path / 'app.db'}")
    with Session(engine) as session:
        run = read_run(session=session, run_id=run_id)
        assert run.status == "interrupted" and "shut down" in run.error
    engine.dispose()


# --- the module's service on a private cluster -------------------------------------------------------------


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> Iterator[SimpleNamespace]:
    root = tmp_path_factory.mktemp("ray")
    settings = service_settings(
        root, backend="ray", ray_num_cpus=2, cancel_grace_s=1.0, viewer=False
    )
    with TestClient(create_app(settings)) as client:
        yield SimpleNamespace(
            client=client, settings=settings, root=root, runner=client.app.state.runner
        )


def _descendants(root_pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, stack = [], [root_pid]
    while stack:
        for child in children.get(stack.pop(), []):
            found.append(child)
            stack.append(child)
    return found


def _socket_owners(pids: list[int]) -> dict[str, int]:
    """Socket inode -> pid, for the sockets these processes hold."""
    owners = {}
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                owners[target[len("socket:[") : -1]] = pid
    return owners


def _address(hex_address: str) -> tuple[ipaddress.IPv4Address | ipaddress.IPv6Address, int]:
    """/proc/net/tcp's ``0100007F:1F90`` -> (127.0.0.1, 8080); IPv6 as four little-endian words."""
    ip_hex, port_hex = hex_address.split(":")
    raw = bytes.fromhex(ip_hex)
    if len(raw) == 4:
        return ipaddress.IPv4Address(raw[::-1]), int(port_hex, 16)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
    return ipaddress.IPv6Address(words), int(port_hex, 16)


def _is_loopback(ip: ipaddress.IPv4Address | ipaddress.IPv6Address) -> bool:
    mapped = getattr(ip, "ipv4_mapped", None)
    return ip.is_loopback or (mapped is not None and mapped.is_loopback)


def _listening(pids: list[int]) -> list[tuple[int, str, str, int]]:
    """(pid, protocol, address, port) of every listening TCP socket and bound UDP socket of ``pids``."""
    owners = _socket_owners(pids)
    found = []
    for protocol in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{protocol}").read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if inode not in owners or (protocol.startswith("tcp") and state != "0A"):
                continue
            ip, port = _address(local)
            found.append((owners[inode], protocol, str(ip), port))
    return found


def test_the_service_starts_a_private_ray_cluster_listening_on_loopback_only(service):
    import ray  # already imported and initialised by the service

    assert isinstance(service.runner, RayRunner)
    assert ray.is_initialized()
    assert ray.cluster_resources()["CPU"] == 2
    assert ray.get_runtime_context().gcs_address.startswith("127.0.0.1:")
    ray_pids = [
        pid
        for pid in _descendants(os.getpid())
        if "ray" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    ]
    commands = {Path(f"/proc/{pid}/comm").read_text().strip() for pid in ray_pids}
    assert {"gcs_server", "raylet"} <= commands, commands
    sockets = _listening([os.getpid(), *ray_pids])
    owners = {pid for pid, *_ in sockets}
    # Not vacuous: the GCS, the raylet and this driver all listen.
    assert len(sockets) >= 5 and os.getpid() in owners, sockets
    exposed = [s for s in sockets if not _is_loopback(ipaddress.ip_address(s[2]))]
    assert not exposed, exposed


def in_process_metrics(body, run_dir):
    """What core.train yields for the same run in this process: {key: (steps, values)}, without time/."""
    config = build_train_config(
        env=body["env"],
        method=body["method"],
        helpers=[],
        total_steps=body["total_steps"],
        seed=body["seed"],
        delay=0,
        config=body["config"],
        run_dir=str(run_dir),
    )
    series: dict[str, tuple[list, list]] = {}
    for event in core.train(config):
        if isinstance(event, core.Metrics):
            for key, value in event.values.items():
                if not key.startswith("time/"):
                    steps, values = series.setdefault(key, ([], []))
                    steps.append(event.env_steps)
                    values.append(value)
    return series


def test_a_run_trains_as_a_ray_task_to_finished_with_the_metrics_core_yields(service, tmp_path):
    client = service.client
    run_id = submit(client)
    run = wait_for(client, run_id, {"finished", "failed", "cancelled"})
    assert run["status"] == "finished", run
    assert run["env_steps"] == 256 and run["iteration"] == 4 and run["error"] is None
    assert run["summary"]["episodes"] > 0
    stored = client.get(f"/api/runs/{run_id}/metrics").json()["series"]
    stored.pop("episode/return")
    stored.pop("episode/length")
    stored = {k: (v["steps"], v["values"]) for k, v in stored.items() if not k.startswith("time/")}
    assert stored == in_process_metrics(run_body(), tmp_path / "in-process")
    assert (service.root / "runs" / str(run_id) / "checkpoints").is_dir()
    # The worker records "finished" before its task returns: on a busy machine Ray reports the end later.
    status = wait_until(
        lambda: (s := service.runner.status(run_id)).state == "exited" and s,
        timeout=EXITS_WITHIN_S,
    )
    assert status.host == this_host()
    assert status.pid is not None and status.pid != os.getpid()
    assert service.runner.status(10_000).state == "not_started"


def test_runs_beyond_the_clusters_room_stay_queued_and_a_cancel_stops_a_run_within_seconds(service):
    client, runner = service.client, service.runner
    # One run honours the cancel at its next event; the other is inside a rollout of a million steps and
    # is force-cancelled after the grace period (1 s here). Both CPUs are taken: the third run must wait.
    quick = submit(client, total_steps=LONG)
    stuck = submit(client, total_steps=LONG, config={"num_steps": LONG, "num_minibatches": 1})
    waiting = submit(client, total_steps=LONG, seed=3)
    wait_until(lambda: get_run(client, quick)["env_steps"] > 0, timeout=STARTS_WITHIN_S)
    wait_until(lambda: get_run(client, stuck)["worker_pid"], timeout=STARTS_WITHIN_S)
    time.sleep(0.5)  # several scheduler ticks with no free CPU
    assert get_run(client, waiting)["status"] == "queued"
    pids = {run_id: get_run(client, run_id)["worker_pid"] for run_id in (quick, stuck)}
    status = runner.status(quick)
    assert (status.state, status.pid, status.host) == ("running", pids[quick], this_host())
    start = time.monotonic()
    for run_id in (quick, stuck):
        assert client.post(f"/api/runs/{run_id}/cancel").json()["cancel_requested"] is True
    for run_id in (quick, stuck):
        run = wait_for(
            client, run_id, {"cancelled", "failed", "finished"}, timeout=CANCELLED_WITHIN_S
        )
        assert run["status"] == "cancelled", run
    cancelled_after = time.monotonic() - start
    wait_until(lambda: not any(pid_alive(pid) for pid in pids.values()), timeout=EXITS_WITHIN_S)
    # The freed CPUs go to the queued run.
    wait_until(lambda: get_run(client, waiting)["status"] == "running", timeout=STARTS_WITHIN_S)
    client.post(f"/api/runs/{waiting}/cancel")
    run = wait_for(client, waiting, {"cancelled", "failed"}, timeout=CANCELLED_WITHIN_S)
    assert run["status"] == "cancelled"
    print(f"both runs cancelled {cancelled_after:.1f} s after the request")


def test_a_sigkilled_ray_worker_fails_its_run_naming_the_worker_and_delete_stops_one_first(service):
    client = service.client
    victim = submit(client, total_steps=LONG)
    doomed = submit(client, total_steps=LONG, seed=2)
    for run_id in (victim, doomed):
        wait_until(
            lambda run_id=run_id: get_run(client, run_id)["env_steps"] > 0, timeout=STARTS_WITHIN_S
        )
    pid = get_run(client, victim)["worker_pid"]
    os.kill(pid, signal.SIGKILL)
    killed_at = time.monotonic()
    run = wait_for(client, victim, {"failed", "finished", "cancelled"}, timeout=CANCELLED_WITHIN_S)
    print(f"the runner saw the killed worker {time.monotonic() - killed_at:.1f} s after the kill")
    assert run["status"] == "failed"
    assert f"ray worker on {this_host()} (pid {pid}) died: WorkerCrashedError" in run["error"]
    doomed_pid = get_run(client, doomed)["worker_pid"]
    assert client.delete(f"/api/runs/{doomed}").status_code == 204
    assert client.get(f"/api/runs/{doomed}").status_code == 404
    wait_until(lambda: not pid_alive(doomed_pid), timeout=EXITS_WITHIN_S)


def test_after_an_api_restart_no_ray_run_stays_running(service, tmp_path):
    """A service killed with SIGKILL while its run trains on the cluster: the next service's start-up
    ends the run. The killed service is a real `rewardlab serve --backend ray` process joining the
    module's cluster by address; Ray itself ends a dead driver's tasks."""
    import ray

    port = free_port()
    url = f"http://127.0.0.1:{port}"
    settings = service_settings(tmp_path, viewer=False)
    address = ray.get_runtime_context().gcs_address
    first = subprocess.Popen(
        serve_command(tmp_path, port, "--ray-address", address),
        cwd=ROOT,
        env=SERVE_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_until(lambda: _healthy(url), timeout=STARTS_WITHIN_S)
        run_id = httpx.post(url + "/api/runs", json=run_body(total_steps=LONG)).json()["id"]
        run = wait_until(lambda: _training(url, run_id), timeout=STARTS_WITHIN_S)
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=5)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(timeout=5)
    engine = make_engine(settings.database_url)
    with Session(engine) as session:
        row = read_run(session=session, run_id=run_id)
        assert row.status == "running" and row.runner_pid == first.pid
        assert row.worker_host == this_host() and row.worker_pid == run["worker_pid"]
    engine.dispose()
    with TestClient(create_app(settings, runner=FakeRunner())) as client:
        after = get_run(client, run_id)
        assert after["status"] == "interrupted", after
        assert "the service stopped while this run was training" in after["error"]
        assert client.get("/api/runs?status=running").json()["count"] == 0
    wait_until(lambda: not pid_alive(run["worker_pid"]), timeout=EXITS_WITHIN_S)


def test_a_ray_run_on_another_node_is_ended_once_its_heartbeat_is_stale(tmp_path):
    """Reconciliation cannot check a pid on another node: it waits for the heartbeat to go stale."""
    settings = service_settings(tmp_path)
    engine = make_engine(settings.database_url)
    upgrade_schema(engine)
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    dead_api_pid = int(gone.stdout)
    with Session(engine) as session, session.begin():
        run_id = insert_running_run(
            session, source="api", worker_pid=4242, runner_pid=dead_api_pid, host="ray-node-7"
        )
    with Session(engine) as session, session.begin():
        assert end_orphaned_runs(session=session, stale_after_s=30.0) == []
    stale = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=60)
    with Session(engine) as session, session.begin():
        session.execute(update(Run).where(Run.id == run_id).values(heartbeat_at=stale))
        (ended,) = end_orphaned_runs(session=session, stale_after_s=30.0)
    assert ended.run_id == run_id and ended.status == "interrupted"
    assert "its worker on ray-node-7 stopped reporting" in ended.reason
    engine.dispose()


def test_the_reasons_name_the_worker_and_what_ended_it(service):
    import ray

    describe = service.runner._describe_end
    known = _Task(run_id=1, ref=None, pid=123, host="node-a")
    raised = ray.exceptions.RayTaskError("run_job", "Traceback ...", ValueError("bad value"))
    assert describe(known, raised) == "ray worker on node-a (pid 123) raised ValueError: bad value"
    assert describe(known, ray.exceptions.WorkerCrashedError()).startswith(
        "ray worker on node-a (pid 123) died: WorkerCrashedError: The worker died unexpectedly"
    )
    unknown = _Task(run_id=2, ref=None)
    assert describe(unknown, None) == (
        "ray worker (before it reported its host and pid) ended without recording a result"
    )


def test_a_run_asking_for_a_gpu_the_cluster_lacks_stays_queued(service, tmp_path, caplog):
    """A second runner on the module's cluster (it reuses this process's Ray connection, and so must not
    shut it down) with runs that ask for a GPU: the 2-CPU cluster has none, so nothing is claimed."""
    import ray

    settings = service_settings(tmp_path)
    engine = make_engine(settings.database_url)
    upgrade_schema(engine)
    with Session(engine) as session, session.begin():
        run_id = create_run(
            session=session,
            run=NewRun(
                env="CartPole-v1",
                method="ppo",
                total_steps=256,
                seed=1,
                config=dict(TINY_CONFIG),
            ),
        ).id
    runner = RayRunner(
        database_url=settings.database_url,
        runs_dir=tmp_path / "runs",
        gpus_per_run=1.0,
        tick_s=0.05,
    )
    try:
        runner.start(run_id)
        wait_until(lambda: "no room for a run" in caplog.text, timeout=30)
        with Session(engine) as session:
            assert read_run(session=session, run_id=run_id).status == "queued"
        assert runner.status(run_id).state == "not_started"
    finally:
        runner.shutdown()
        engine.dispose()
    assert ray.is_initialized()


def test_a_four_run_sweep_finishes_on_the_cluster_with_every_runs_metrics(service):
    client = service.client
    created = client.post(
        "/api/sweeps",
        json={
            "name": "ray-sweep",
            "env": "CartPole-v1",
            "total_steps": 256,
            "config": TINY_CONFIG,
            "grid": {
                "method": ["ppo", "naive"],
                "helpers": {
                    "harmful": [{"name": "harmful", "expression": "-0.1*(abs(theta)<0.05)"}]
                },
                "seed": [1, 2],
            },
        },
    )
    assert created.status_code == 201, created.text
    sweep = created.json()
    assert sweep["num_runs"] == 4
    runs = [
        wait_for(client, run_id, {"finished", "failed", "cancelled"}) for run_id in sweep["run_ids"]
    ]
    assert [r["status"] for r in runs] == ["finished"] * 4, [r["error"] for r in runs]
    for run in runs:
        series = client.get(f"/api/runs/{run['id']}/metrics").json()["series"]
        assert series["train/value_loss"]["steps"] == [64, 128, 192, 256]
        assert len(series["episode/return"]["steps"]) == run["summary"]["episodes"] > 0
    # Two CPUs: never more than two of the sweep's runs trained at once.
    intervals = [(r["started_at"], r["finished_at"]) for r in runs]
    assert all(sum(1 for s, f in intervals if s <= start < f) <= 2 for start, _ in intervals)
    assert client.get(f"/api/sweeps/{sweep['id']}").json()["status"] == "finished"


# --- last: stops the module's cluster ------------------------------------------------------------------------


def test_shutdown_interrupts_running_runs_stops_their_workers_and_the_private_cluster(service):
    import ray

    client = service.client
    run_id = submit(client, total_steps=LONG)
    wait_until(lambda: get_run(client, run_id)["env_steps"] > 0, timeout=STARTS_WITHIN_S)
    pid = get_run(client, run_id)["worker_pid"]
    service.runner.shutdown()  # what the app's lifespan does at exit; a second call is a no-op
    run = get_run(client, run_id)
    assert run["status"] == "interrupted" and "shut down" in run["error"]
    assert not ray.is_initialized()
    wait_until(lambda: not pid_alive(pid), timeout=EXITS_WITHIN_S)
