"""What the service costs: training with metric storage vs core.train alone, reading 100k metric points through
the API, and GET /api/runs latency under 50 concurrent clients while two runs train.

    python benchmarks/service_overhead.py [--part training|metrics|latency|all] [--rounds 3]
        [--postgres postgresql+psycopg://postgres@127.0.0.1:5432]

With ``--postgres`` every store is a new database on that server instead of a SQLite file.

Targets (issue 6): storage slows training by at most 5%; 100k points read through the API in under 200 ms;
p99 of GET /api/runs under 100 ms at 50 concurrent clients with two runs training. The load test is bounded
(50 clients x a fixed number of requests, a time limit) and talks to 127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import torch
from sqlalchemy.orm import Session

import core
from app.db.crud.recording import record_metrics
from app.db.crud.runs import NewRun, create_run, transition_run
from app.db.engine import make_engine
from app.db.schema import upgrade_schema
from app.worker import recording
from app.worker.recording import Heartbeat, RunRecorder, train_and_record

LOOPBACK = "127.0.0.1"


# --- 1. training with and without storage ---------------------------------------------------------------


def _train_plain(config: core.TrainConfig) -> float:
    start = time.perf_counter()
    for _ in core.train(config):
        pass
    return time.perf_counter() - start


class _FlushClock:
    """Adds up the wall time the training thread spends writing (``BatchingRecorder.flush``, where every
    transaction of a recorded run happens): the recording's cost measured directly, without the run-to-run
    noise of comparing two whole trainings."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._flush = recording.BatchingRecorder.flush

    def __enter__(self) -> _FlushClock:
        flush = self._flush

        def timed_flush(batches: recording.BatchingRecorder) -> bool:
            start = time.perf_counter()
            try:
                return flush(batches)
            finally:
                self.seconds += time.perf_counter() - start

        recording.BatchingRecorder.flush = timed_flush  # type: ignore[method-assign]
        return self

    def __exit__(self, *_: object) -> None:
        recording.BatchingRecorder.flush = self._flush  # type: ignore[method-assign]


def _train_recorded(
    config: core.TrainConfig,
    database_url: str,
    *,
    batched: bool = True,
    clock: _FlushClock | None = None,
) -> float:
    """core.train with every event recorded exactly as a worker does (``train_and_record``: events grouped
    into a transaction every half second, heartbeat), or with ``batched=False`` one transaction per event
    (the recorder before grouping, for comparison). ``clock`` adds up the time spent writing."""
    engine = make_engine(database_url, pool_size=2)
    upgrade_schema(engine)
    with Session(engine) as session, session.begin():
        run = create_run(
            session=session,
            run=NewRun(
                env=config.env_id,
                method=config.method,
                total_steps=config.total_steps,
                seed=config.seed,
                status="running",
            ),
        )
        run_id = run.id
    heartbeat = Heartbeat(engine=engine, run_id=run_id, interval_s=2.0)
    heartbeat.start()
    start = time.perf_counter()
    if batched:
        with clock or contextlib.nullcontext():
            status = train_and_record(engine=engine, run_id=run_id, config=config)
    else:
        recorder = RunRecorder(engine=engine, run_id=run_id)
        for event in core.train(config):
            recorder.record(event)
        status = "finished"
    elapsed = time.perf_counter() - start
    heartbeat.stop()
    engine.dispose()
    assert status == "finished", status
    return elapsed


def bench_training(rounds: int, only_short: bool = False) -> None:
    torch.set_num_threads(1)
    cases = {
        "CartPole-v1, PPO defaults (2048-step rollouts)": core.TrainConfig(
            env_id="CartPole-v1",
            method="naive",
            total_steps=8 * 2048,
            seed=1,
            helpers=(core.HelperSpec(name="upright", expression="-0.1 * (abs(theta) < 0.05)"),),
        ),
        "CartPole-v1, 128-step rollouts (an event every few ms: worst case)": core.TrainConfig(
            env_id="CartPole-v1",
            method="naive",
            total_steps=64 * 128,
            seed=1,
            helpers=(core.HelperSpec(name="upright", expression="-0.1 * (abs(theta) < 0.05)"),),
            ppo=core.PPOConfig(num_steps=128, num_minibatches=4, num_epochs=4),
        ),
    }
    print("1. training with metric storage vs core.train alone (alternating rounds, one thread)")
    if only_short:  # the worst case alone
        cases = dict(list(cases.items())[1:])
    for label, config in cases.items():
        _train_plain(dataclasses.replace(config, total_steps=config.ppo.batch_size))  # warm up
        plain, recorded, synchronous, writing = [], [], [], []
        with tempfile.TemporaryDirectory() as folder:
            for i in range(rounds):
                plain.append(_train_plain(config))
                clock = _FlushClock()
                recorded.append(
                    _train_recorded(config, _store_url(Path(folder), f"r{i}"), clock=clock)
                )
                writing.append(clock.seconds / recorded[-1])
                synchronous.append(
                    _train_recorded(config, _store_url(Path(folder), f"s{i}"), batched=False)
                )
        ratio = statistics.median(recorded) / statistics.median(plain)
        # Each round's recorded run against the plain run just before it: robust to the machine's drift.
        paired = statistics.median(r / p for r, p in zip(recorded, plain, strict=True))
        sync_ratio = statistics.median(synchronous) / statistics.median(plain)
        print(f"   {label}: {config.total_steps} steps")
        print(f"     core.train alone  {_fmt(plain)} s   with storage {_fmt(recorded)} s")
        print(
            f"     slowdown {100 * (ratio - 1):+.1f}% (target <= +5%)  [median ratio {ratio:.3f}; "
            f"median of the rounds' ratios {paired:.3f}]"
        )
        print(
            f"     time the training thread spent writing: {100 * statistics.median(writing):.1f}% "
            f"of the recorded run (median; rounds {', '.join(f'{100 * w:.1f}' for w in writing)})"
        )
        print(
            f"     one transaction per event (the recorder before batching): "
            f"{_fmt(synchronous)} s, slowdown {100 * (sync_ratio - 1):+.1f}%"
        )


def _fmt(values: list[float]) -> str:
    return (
        "median "
        + f"{statistics.median(values):.2f}"
        + " ("
        + ", ".join(f"{v:.2f}" for v in values)
        + ")"
    )


# --- a service in its own process -------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind((LOOPBACK, 0))
        return sock.getsockname()[1]


def rss_mib(pid: int) -> float:
    """Resident memory of ``pid`` in MiB (Linux: /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def child_pids(pid: int) -> list[int]:
    """The direct children of ``pid`` (Linux: /proc/PID/task/*/children)."""
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            found += [int(c) for c in (task / "children").read_text().split()]
    return found


class Service:
    """``rewardlab serve`` in a subprocess, on a free loopback port (so the load generator has its own GIL)."""

    def __init__(
        self,
        folder: Path,
        database_url: str,
        max_workers: int = 2,
        worker_niceness: int | None = None,
        settings: dict[str, str] | None = None,
    ) -> None:
        """``settings``: more ``REWARDLAB_*`` variables for the service (``{"REWARDLAB_VIEWER": "false"}``)."""
        self.database_url = database_url
        self.port = _free_port()
        self.url = f"http://{LOOPBACK}:{self.port}"
        env = {
            **os.environ,
            "REWARDLAB_ARTIFACT_ROOT": str(folder / "runs"),
            "REWARDLAB_DATABASE_URL": self.database_url,
        }
        env.pop("REWARDLAB_TOKEN", None)
        if worker_niceness is not None:
            env["REWARDLAB_WORKER_NICENESS"] = str(worker_niceness)
        env.update(settings or {})
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "app",
                "serve",
                "--host",
                LOOPBACK,
                "--port",
                str(self.port),
                "--max-workers",
                str(max_workers),
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/api/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        raise RuntimeError("the service did not start")

    def close(self) -> None:
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def _insert_finished_runs(
    database_url: str, count: int, points_per_run: int = 0, keys: int = 40
) -> list[int]:
    engine = make_engine(database_url, pool_size=1)
    upgrade_schema(engine)
    ids = []
    with Session(engine) as session, session.begin():
        for i in range(count):
            run = create_run(
                session=session,
                run=NewRun(
                    env="CartPole-v1",
                    method="naive",
                    helpers=[{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}],
                    total_steps=100_000,
                    seed=i,
                    config={"num_steps": 1024},
                    tags=["history", f"batch{i % 3}"],
                    notes="a finished run",
                    status="running",
                ),
            )
            ids.append(run.id)
            cache: dict[str, int] = {}
            for step in range(1, points_per_run // keys + 1):
                values = {f"train/key_{k:02d}": step * 0.001 + k for k in range(keys)}
                record_metrics(
                    session=session,
                    run_id=run.id,
                    key_ids=cache,
                    event=core.Metrics(iteration=step, env_steps=step * 2048, values=values),
                )
            transition_run(
                session=session, run_id=run.id, to="finished", from_statuses=("running",)
            )
    engine.dispose()
    return ids


# --- 2. reading 100k points -------------------------------------------------------------------------------


def bench_metrics_read(rounds: int) -> None:
    print("2. reading 100k metric points through the API (GET /api/runs/{id}/metrics, loopback)")
    with tempfile.TemporaryDirectory() as folder_name:
        folder = Path(folder_name)
        database_url = _store_url(folder, "bench")
        (run_id,) = _insert_finished_runs(database_url, 1, points_per_run=100_000)
        service = Service(folder, database_url)
        try:
            with httpx.Client(base_url=service.url, timeout=30) as client:
                client.get(f"/api/runs/{run_id}/metrics")  # warm up (imports, caches)
                timings, points = [], 0
                for _ in range(max(rounds, 5)):
                    start = time.perf_counter()
                    response = client.get(f"/api/runs/{run_id}/metrics")
                    timings.append(time.perf_counter() - start)
                    response.raise_for_status()
                series = response.json()["series"]
                points = sum(len(s["values"]) for s in series.values())
                size = len(response.content)
        finally:
            service.close()
    print(f"   {points} points in {len(series)} series, {size / 1e6:.1f} MB of JSON")
    print(
        f"   request to last byte: median {1000 * statistics.median(timings):.0f} ms, "
        f"max {1000 * max(timings):.0f} ms (target < 200 ms)"
    )


# --- 3. GET /api/runs under load --------------------------------------------------------------------------

_CONTENT_LENGTH = re.compile(rb"content-length:\s*(\d+)", re.IGNORECASE)


async def _client(
    port: int, requests: int, think_s: float, latencies: list[float], errors: list[str]
) -> None:
    """One keep-alive HTTP/1.1 connection issuing GET /api/runs; a minimal client so the load generator's
    own CPU stays small next to the server's."""
    reader, writer = await asyncio.open_connection(LOOPBACK, port)
    request = f"GET /api/runs HTTP/1.1\r\nHost: {LOOPBACK}:{port}\r\n\r\n".encode()
    try:
        for _ in range(requests):
            start = time.perf_counter()
            writer.write(request)
            await writer.drain()
            head = await reader.readuntil(b"\r\n\r\n")
            match = _CONTENT_LENGTH.search(head)
            body = await reader.readexactly(int(match.group(1)) if match else 0)
            latencies.append(time.perf_counter() - start)
            if not head.startswith(b"HTTP/1.1 200") or not body.startswith(b'{"data"'):
                errors.append(head.split(b"\r\n", 1)[0].decode())
            if think_s:
                await asyncio.sleep(think_s)
    finally:
        writer.close()


async def _load(
    port: int, clients: int, requests: int, think_s: float, limit_s: float
) -> tuple[list[float], list[str], float]:
    latencies: list[float] = []
    errors: list[str] = []
    start = time.perf_counter()
    await asyncio.wait_for(
        asyncio.gather(
            *(_client(port, requests, think_s, latencies, errors) for _ in range(clients))
        ),
        limit_s,
    )
    return latencies, errors, time.perf_counter() - start


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def bench_latency(clients: int = 50, requests: int = 40, worker_niceness: int = 10) -> None:
    print(
        f"3. GET /api/runs latency, {clients} concurrent clients x {requests} requests, two runs training "
        f"(workers at nice +{worker_niceness})"
    )
    with tempfile.TemporaryDirectory() as folder_name:
        folder = Path(folder_name)
        database_url = _store_url(folder, "bench")
        _insert_finished_runs(database_url, 30)
        service = Service(folder, database_url, max_workers=2, worker_niceness=worker_niceness)
        try:
            body = {
                "env": "CartPole-v1",
                "method": "naive",
                "total_steps": 10_000_000,
                "helpers": [{"name": "upright", "expression": "-0.1 * (abs(theta) < 0.05)"}],
            }
            training = [
                httpx.post(service.url + "/api/runs", json=body).json()["id"] for _ in range(2)
            ]
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                runs = [httpx.get(f"{service.url}/api/runs/{i}").json() for i in training]
                if all(r["status"] == "running" and r["env_steps"] > 0 for r in runs):
                    break
                time.sleep(0.5)
            else:
                raise RuntimeError(f"the training runs did not start: {runs}")
            count = httpx.get(service.url + "/api/runs").json()["count"]
            steps_before = [r["env_steps"] for r in runs]
            print(f"   {count} runs listed per response; training runs at {steps_before} env steps")
            # Warm up (untimed): the server opens its pooled connections on the first burst.
            asyncio.run(_load(service.port, clients, 5, 0.0, 60))
            load_start = time.perf_counter()
            for label, think_s in (
                ("dashboard-like: 50 ms pause between a client's requests", 0.05),
                ("back to back: no pause (saturation)", 0.0),
            ):
                latencies, errors, elapsed = asyncio.run(
                    _load(service.port, clients, requests, think_s, 120)
                )
                rate = len(latencies) / elapsed
                print(
                    f"   {label}: {len(latencies)} requests in {elapsed:.1f} s ({rate:.0f}/s), "
                    f"{len(errors)} errors"
                )
                p50, p95, p99 = (1000 * _percentile(latencies, q) for q in (0.5, 0.95, 0.99))
                print(
                    f"     p50 {p50:.0f} ms  p95 {p95:.0f} ms  p99 {p99:.0f} ms  "
                    f"max {1000 * max(latencies):.0f} ms (target p99 < 100 ms)"
                )
            load_s = time.perf_counter() - load_start
            runs = [httpx.get(f"{service.url}/api/runs/{i}").json() for i in training]
            gained = [r["env_steps"] - before for r, before in zip(runs, steps_before, strict=True)]
            print(
                f"   meanwhile the runs trained {gained} env steps in {load_s:.1f} s "
                f"(statuses {[r['status'] for r in runs]})"
            )
        finally:
            service.close()


POSTGRES_SERVER: str | None = None
"""``--postgres``: the server to make each store on, instead of SQLite files."""


def _store_url(folder: Path, name: str) -> str:
    """A new, empty run store: ``folder/<name>.db``, or a new database on the ``--postgres`` server."""
    if POSTGRES_SERVER is None:
        return f"sqlite:///{folder / f'{name}.db'}"
    import uuid

    from sqlalchemy import create_engine, text

    database = f"bench_{name}_{uuid.uuid4().hex[:8]}"
    admin = create_engine(f"{POSTGRES_SERVER.rstrip('/')}/postgres", isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{database}"'))
    admin.dispose()
    return f"{POSTGRES_SERVER.rstrip('/')}/{database}"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--part", choices=["training", "metrics", "latency", "all"], default="all")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument(
        "--short-only", action="store_true", help="training: only the 128-step case (the worst)"
    )
    parser.add_argument(
        "--worker-niceness", type=int, default=10, help="os.nice of the workers in the latency test"
    )
    parser.add_argument(
        "--postgres",
        default=None,
        help="a PostgreSQL server (postgresql+psycopg://user@host:port): each store a new database on it",
    )
    args = parser.parse_args()
    global POSTGRES_SERVER
    POSTGRES_SERVER = args.postgres
    if args.part in ("training", "all"):
        bench_training(args.rounds, args.short_only)
    if args.part in ("metrics", "all"):
        bench_metrics_read(args.rounds)
    if args.part in ("latency", "all"):
        bench_latency(worker_niceness=args.worker_niceness)


if __name__ == "__main__":
    main()
