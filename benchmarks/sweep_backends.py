"""The same eight-run CartPole sweep through the local backend and through a private two-CPU Ray cluster.

Each round starts a fresh service (SQLite store in a temporary folder), POSTs the sweep and times it from the
POST to the moment every run has finished; rounds alternate local, ray, local, ray... so that a change in the
machine's load hits both. Ray's overhead is the ratio of the median wall times.

Then "runs started per second against an empty cluster": a private Ray cluster offering as many logical
CPUs as there are runs (so nothing waits for a slot) receives a sweep of long runs with 16-step rollouts, and
we time from the POST until every run has recorded its first iteration (its worker process is up, has
imported torch, built its envs and trained once). The local backend with as many worker slots is measured
the same way for reference. On 2 cores this is bound by the CPU the worker start-ups share; the time until
every run is merely launched (``running``: claimed and handed to a process or a Ray task) is printed too.

    python benchmarks/sweep_backends.py [--rounds 2] [--steps 20000] [--start-runs 8]

Run it on a quiet machine: the sweep uses both cores.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

from app.config import Settings
from app.main import create_app

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=".*starlette.testclient.*")
    from fastapi.testclient import TestClient

HELPER = [{"name": "harmful", "expression": "-0.1*(abs(theta)<0.05)"}]


def settings_for(folder: Path, backend: str, *, slots: int) -> Settings:
    return Settings(
        host="127.0.0.1",
        database_url=f"sqlite:///{folder / 'bench.db'}",
        artifact_root=folder / "runs",
        backend=backend,
        max_workers=slots,
        ray_num_cpus=slots,
        worker_niceness=0,
        heartbeat_interval_s=0.5,
        scheduler_tick_s=0.05,
        viewer=False,
    )


def sweep_body(steps: int) -> dict[str, Any]:
    return {
        "name": "bench",
        "env": "CartPole-v1",
        "total_steps": steps,
        "grid": {"method": ["ppo", "naive"], "helpers": {"harmful": HELPER}, "seed": [1, 2, 3, 4]},
    }


def wait_all(
    client: TestClient, sweep_id: int, done: set[str], timeout: float
) -> list[dict[str, Any]]:
    deadline = time.monotonic() + timeout
    while True:
        runs = client.get("/api/runs", params={"sweep": sweep_id, "limit": 1000}).json()["data"]
        if runs and all(r["status"] in done for r in runs):
            return runs
        if time.monotonic() > deadline:
            raise RuntimeError(f"sweep {sweep_id} did not end: {[r['status'] for r in runs]}")
        time.sleep(0.05)


def time_sweep(backend: str, steps: int) -> float:
    with tempfile.TemporaryDirectory() as folder:
        settings = settings_for(Path(folder), backend, slots=2)
        with TestClient(create_app(settings)) as client:
            started = time.perf_counter()
            sweep = client.post("/api/sweeps", json=sweep_body(steps)).json()
            runs = wait_all(client, sweep["id"], {"finished", "failed", "cancelled"}, 1800)
            elapsed = time.perf_counter() - started
    bad = [r for r in runs if r["status"] != "finished"]
    if bad:
        raise RuntimeError(
            f"{backend}: runs did not finish: {[(r['id'], r['error']) for r in bad]}"
        )
    return elapsed


def time_starts(backend: str, runs: int) -> tuple[float, float]:
    """Seconds from the POST until every run was launched (``running``: claimed and handed to a process or
    a Ray task), and until every run recorded its first iteration (all start at once)."""
    body = {
        "name": "starts",
        "env": "CartPole-v1",
        "method": "ppo",
        "total_steps": 2_000_000,
        "config": {"num_steps": 16, "num_minibatches": 2, "num_epochs": 1},
        "grid": {"seed": list(range(1, runs + 1))},
    }
    with tempfile.TemporaryDirectory() as folder:
        settings = settings_for(Path(folder), backend, slots=runs)
        with TestClient(create_app(settings)) as client:
            started = time.perf_counter()
            sweep = client.post("/api/sweeps", json=body).json()
            launched = None
            while True:
                listed = client.get("/api/runs", params={"sweep": sweep["id"]}).json()["data"]
                if launched is None and all(r["status"] == "running" for r in listed):
                    launched = time.perf_counter() - started
                if all(r["iteration"] >= 1 for r in listed):
                    elapsed = time.perf_counter() - started
                    break
                time.sleep(0.01)
            client.post(f"/api/sweeps/{sweep['id']}/cancel")
            wait_all(client, sweep["id"], {"cancelled", "failed", "finished"}, 120)
    return launched if launched is not None else elapsed, elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per run")
    parser.add_argument("--start-runs", type=int, default=8, help="runs for the start-rate measure")
    parser.add_argument("--starts-only", action="store_true", help="skip the sweep rounds")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)

    times: dict[str, list[float]] = {"local": [], "ray": []}
    for round_index in range(0 if args.starts_only else args.rounds):
        for backend in ("local", "ray"):
            elapsed = time_sweep(backend, args.steps)
            times[backend].append(elapsed)
            print(
                f"round {round_index + 1} {backend:5s}: 8 runs x {args.steps} steps in {elapsed:.1f} s"
            )
    if times["local"]:
        local, ray = statistics.median(times["local"]), statistics.median(times["ray"])
        print(
            f"median wall time: local {local:.1f} s, ray {ray:.1f} s; ray / local = {ray / local:.3f}"
        )

    n = args.start_runs
    for backend in ("ray", "local"):
        launched, trained = time_starts(backend, n)
        print(
            f"{backend:5s}: {n} runs launched in {launched:.3f} s ({n / launched:.0f} runs/s); all "
            f"at their first iteration in {trained:.2f} s ({n / trained:.2f} runs/s)"
        )


if __name__ == "__main__":
    main()
