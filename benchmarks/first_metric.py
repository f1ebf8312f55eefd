"""How long a designer waits after Start: POST /api/runs -> running -> the first metric point, on the local
backend, with cold worker processes (a fresh interpreter per run) and with warm ones (forked from a fork server
that imported torch and the project at start), side by side in one run.

    python benchmarks/first_metric.py [--rounds 5] [--env CartPole-v1] [--method ppo] [--num-steps 2048]

Each mode gets its own ``rewardlab serve`` (SQLite in a temporary folder, no viewer, one worker slot,
worker niceness 0). After the service answers, the benchmark waits ``--settle`` seconds, as a person opening
the page would, then per round posts a run, polls ``GET /api/runs/{id}`` and ``GET /api/runs/{id}/metrics``
every 10 ms, cancels the run once its first iteration's values are in (the first point, an episode's
return, comes before) and waits for the run to end before the next round.
The service is service_overhead.py's ``Service``. Target (issue 17): the first metric within 1 s of Start for
CartPole.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
from service_overhead import (  # this folder is on sys.path when a benchmark runs as a script
    Service,
    child_pids,
    rss_mib,
)

POLL_S = 0.01


def _memory(service_pid: int) -> str:
    """``service 180 MiB; children 412, 35 MiB``: what the service and its processes hold now."""
    children = []
    for pid in child_pids(service_pid):
        with contextlib.suppress(OSError):
            children.append(f"{rss_mib(pid):.0f}")
    return (
        f"service {rss_mib(service_pid):.0f} MiB; its processes {', '.join(children) or 'none'} MiB"
    )


@contextlib.contextmanager
def _service(folder: Path, *, warm: bool) -> Iterator[tuple[httpx.Client, int]]:
    """A client of a fresh service with one worker slot, and the service's pid."""
    service = Service(
        folder,
        f"sqlite:///{folder / 'bench.db'}",
        max_workers=1,
        worker_niceness=0,
        settings={
            "REWARDLAB_WARM_WORKERS": "true" if warm else "false",
            "REWARDLAB_SCHEDULER_TICK_S": "0.05",
            "REWARDLAB_VIEWER": "false",
        },
    )
    try:
        with httpx.Client(base_url=service.url, timeout=30) as client:
            yield client, service.process.pid
    finally:
        service.close()


def _one_round(
    client: httpx.Client, body: dict[str, object], memory: Callable[[], str]
) -> tuple[float, float, float]:
    """Seconds from the POST to ``running``, to the first stored point (an episode's return, reported as
    it ends) and to the first iteration's values (``train/value_loss``), and the memory at the first point."""
    start = time.perf_counter()
    response = client.post("/api/runs", json=body)
    response.raise_for_status()
    run_id = response.json()["id"]
    running_at = first_metric_at = None
    while True:
        now = time.perf_counter()
        if running_at is None:
            status = client.get(f"/api/runs/{run_id}").json()["status"]
            if status != "queued":
                running_at = now
            if status in ("failed", "cancelled", "finished"):
                raise RuntimeError(f"run {run_id} ended as {status} before its first metric")
        points = client.get(f"/api/runs/{run_id}/metrics")
        series = points.json()["series"] if points.status_code == 200 else {}
        if first_metric_at is None and any(s["steps"] for s in series.values()):
            first_metric_at = time.perf_counter()
            print(f"  at the first metric: {memory()}")
        if "train/value_loss" in series:
            first_iteration_at = time.perf_counter()
            break
        if now - start > 120:
            raise RuntimeError(f"run {run_id} had no iteration within 120 s")
        time.sleep(POLL_S)
    client.post(f"/api/runs/{run_id}/cancel")
    deadline = time.monotonic() + 60
    while client.get(f"/api/runs/{run_id}").json()["status"] == "running":
        if time.monotonic() > deadline:
            raise RuntimeError(f"run {run_id} did not stop after its cancel")
        time.sleep(0.1)
    assert running_at is not None
    assert first_metric_at is not None
    return running_at - start, first_metric_at - start, first_iteration_at - start


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--method", default="ppo")
    parser.add_argument("--num-steps", type=int, default=2048, help="PPO rollout length of the run")
    parser.add_argument(
        "--settle", type=float, default=15.0, help="seconds between start-up and the first POST"
    )
    args = parser.parse_args()
    body = {
        "env": args.env,
        "method": args.method,
        "total_steps": 1_000_000,
        "seed": 1,
        "config": {"num_steps": args.num_steps},
    }
    print(
        f"{args.env}, {args.method}, rollouts of {args.num_steps} steps, {args.rounds} rounds per mode"
    )
    results = {}
    for warm in (False, True):
        mode = "warm" if warm else "cold"
        with (
            tempfile.TemporaryDirectory() as folder,
            _service(Path(folder), warm=warm) as (client, pid),
        ):
            time.sleep(args.settle)
            print(f"{mode}, idle: {_memory(pid)}")
            rounds = []
            for _ in range(args.rounds):
                rounds.append(_one_round(client, body, lambda pid=pid: _memory(pid)))
                time.sleep(1.0)
        running = statistics.median(r[0] for r in rounds)
        first = statistics.median(r[1] for r in rounds)
        iteration = statistics.median(r[2] for r in rounds)
        results[mode] = first
        print(
            f"{mode}: POST -> running {running * 1000:.0f} ms, POST -> first metric {first:.2f} s "
            f"(median; rounds {', '.join(f'{r[1]:.2f}' for r in rounds)}), POST -> first iteration's "
            f"values {iteration:.2f} s"
        )
    print(f"cold / warm first metric: {results['cold'] / results['warm']:.2f}x")


if __name__ == "__main__":
    main()
