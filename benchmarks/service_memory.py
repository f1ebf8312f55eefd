"""What the service and a worker hold in memory (RSS): a worker training Hopper, and the service over a
100-run sweep, whose own memory should stay flat (issue 17).

    python benchmarks/service_memory.py [--runs 100] [--steps 512] [--hopper-seconds 20]

One ``rewardlab serve`` (SQLite in a temporary folder, no viewer, two worker slots, warm workers: the
defaults) serves both parts:

1. a PPO run on Hopper-v5 trains for ``--hopper-seconds``; the service's RSS and each of its processes'
   (the fork server, the worker) are sampled every second, then the run is cancelled;
2. a sweep of ``--runs`` CartPole PPO runs (seeds times ceil(N/64) learning rates, ``--steps`` steps each)
   is posted; while it trains,
   a client lists the sweep's runs and reads one run's metrics every half second, as an open compare page
   would, and the service's RSS is printed after every tenth finished run. The verdict is the growth from the
   tenth finished run to the last (the first runs warm caches and the allocator up) and the least-squares
   slope in KiB per run over the same span.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import httpx
from service_overhead import Service, child_pids, rss_mib  # this folder is on sys.path as a script


def _descendants(pid: int) -> list[int]:
    found, stack = [], [pid]
    while stack:
        for child in child_pids(stack.pop()):
            found.append(child)
            stack.append(child)
    return found


def _hopper(client: httpx.Client, service_pid: int, seconds: float) -> None:
    run = client.post(
        "/api/runs",
        json={"env": "Hopper-v5", "method": "ppo", "total_steps": 1_000_000, "seed": 1},
    ).json()
    deadline = time.monotonic() + 120
    while client.get(f"/api/runs/{run['id']}").json()["env_steps"] == 0:
        if time.monotonic() > deadline:
            raise RuntimeError("the Hopper run recorded nothing within 120 s")
        time.sleep(0.2)
    worker_pid = client.get(f"/api/runs/{run['id']}").json()["worker_pid"]
    service, worker, others = [], [], []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        service.append(rss_mib(service_pid))
        worker.append(rss_mib(worker_pid))
        others.append(sum(rss_mib(p) for p in _descendants(service_pid) if p != worker_pid))
        time.sleep(1.0)
    steps = client.get(f"/api/runs/{run['id']}").json()["env_steps"]
    client.post(f"/api/runs/{run['id']}/cancel")
    print(
        f"Hopper-v5 PPO, {seconds:.0f} s of training ({steps} env steps), RSS median (max):\n"
        f"  worker {statistics.median(worker):.0f} MiB ({max(worker):.0f})\n"
        f"  service {statistics.median(service):.0f} MiB ({max(service):.0f})\n"
        f"  the service's other processes (the fork server) {statistics.median(others):.0f} MiB"
    )
    while client.get(f"/api/runs/{run['id']}").json()["status"] == "running":
        time.sleep(0.2)


def _slope_kib_per_run(points: list[tuple[int, float]]) -> float:
    xs, ys = [x for x, _ in points], [y for _, y in points]
    mean_x, mean_y = statistics.fmean(xs), statistics.fmean(ys)
    num = sum((x - mean_x) * (y - mean_y) for x, y in points)
    den = sum((x - mean_x) ** 2 for x in xs)
    return num / den * 1024


def _sweep(client: httpx.Client, service_pid: int, runs: int, steps: int) -> None:
    rates = -(-runs // 64)  # an axis takes at most 64 values: seeds times a few learning rates
    learning_rates = [3e-4 * (1 - 0.05 * i) for i in range(rates)]
    created = client.post(
        "/api/sweeps",
        json={
            "name": "memory",
            "env": "CartPole-v1",
            "method": "ppo",
            "total_steps": steps,
            "config": {"num_steps": 64, "num_minibatches": 2, "num_epochs": 2},
            "grid": {"seed": list(range(1, runs // rates + 1)), "learning_rate": learning_rates},
        },
    )
    if created.status_code != 201:
        raise RuntimeError(f"the sweep was refused: {created.text}")
    sweep = created.json()
    runs = sweep["num_runs"]
    first_run = sweep["run_ids"][0]
    start = time.monotonic()
    print(f"sweep of {runs} runs: service RSS {rss_mib(service_pid):.0f} MiB before it")
    samples: list[tuple[int, float]] = []
    next_report = 10
    while True:
        listed = client.get("/api/runs", params={"sweep": sweep["id"], "limit": runs}).json()
        client.get(f"/api/runs/{first_run}/metrics")  # an open page reads points too
        done = sum(r["status"] in ("finished", "failed", "cancelled") for r in listed["data"])
        if done >= next_report or done == runs:
            rss = rss_mib(service_pid)
            samples.append((done, rss))
            print(
                f"  {done:4d} runs ended, {time.monotonic() - start:6.1f} s: service {rss:.0f} MiB"
            )
            next_report = done + 10
        if done == runs:
            break
        time.sleep(0.5)
    failed = [r["id"] for r in listed["data"] if r["status"] != "finished"]
    if failed:
        raise RuntimeError(f"runs {failed} did not finish")
    span = [(n, rss) for n, rss in samples if n >= 10]
    print(
        f"service RSS from the 10th run to the {runs}th: {span[0][1]:.0f} -> {span[-1][1]:.0f} MiB "
        f"({span[-1][1] - span[0][1]:+.1f} MiB), slope {_slope_kib_per_run(span):+.0f} KiB per run"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--steps", type=int, default=512, help="env steps of each sweep run")
    parser.add_argument("--hopper-seconds", type=float, default=20.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        service = Service(
            Path(folder),
            f"sqlite:///{Path(folder) / 'bench.db'}",
            max_workers=2,
            settings={"REWARDLAB_VIEWER": "false"},
        )
        try:
            with httpx.Client(base_url=service.url, timeout=30) as client:
                time.sleep(5.0)  # the fork server's imports
                print(f"idle: service {rss_mib(service.process.pid):.0f} MiB")
                _hopper(client, service.process.pid, args.hopper_seconds)
                _sweep(client, service.process.pid, args.runs, args.steps)
        finally:
            service.close()


if __name__ == "__main__":
    main()
