"""Run reproductions as a grid of parallel processes, one (experiment, task, seed) each, resumably.

    python benchmarks/reproduce_grid.py --experiments mujoco-torque,mujoco-delayed --steps 300000 --jobs 2
    python benchmarks/reproduce_grid.py --experiments mujoco-torque --jobs 16 --out reproduction   # a 16-core box

Each job is ``rewardlab reproduce EXPERIMENT --task T --seed K`` (finished runs are skipped, so an interrupted
grid resumes), with ``--no-record`` and its log in ``<out>/logs/``. At the end every experiment's report is
written over all the seeds that finished. Longest tasks go first, so the jobs finish together.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from core import EXPERIMENTS

TASK_COST = {"Hopper-v5": 1.0, "Walker2d-v5": 1.0, "HalfCheetah-v5": 0.5}
"""Relative wall time per step (HalfCheetah steps about 3x faster); unlisted tasks cost 0.1."""


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--experiments", required=True, help="comma-separated experiment names")
    parser.add_argument(
        "--steps", type=int, default=None, help="env steps per run (default: each's)"
    )
    parser.add_argument("--seeds", type=int, default=None, help="seeds per curve (default: each's)")
    parser.add_argument("--tasks", default=None, help="comma-separated tasks (default: all)")
    parser.add_argument("--jobs", type=int, default=2, help="processes at once (one per core)")
    parser.add_argument("--out", default="reproduction")
    args = parser.parse_args()
    out = Path(args.out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    jobs = []
    for name in args.experiments.split(","):
        experiment = EXPERIMENTS[name]
        seeds = args.seeds or experiment.default_seeds
        tasks = args.tasks.split(",") if args.tasks else list(experiment.env_ids)
        for task in (t for t in tasks if t in experiment.env_ids):
            for seed in range(1, seeds + 1):
                jobs.append((TASK_COST.get(task, 0.1), name, task, seed, seeds))
    jobs.sort(key=lambda job: -job[0])

    def run(job: tuple[float, str, str, int, int]) -> str:
        _, name, task, seed, seeds = job
        command = [
            sys.executable,
            "-m",
            "app",
            "reproduce",
            name,
            "--task",
            task,
            "--seed",
            str(seed),
        ]
        command += ["--seeds", str(seeds), "--out", str(out), "--no-record"]
        if args.steps:
            command += ["--steps", str(args.steps)]
        start = time.perf_counter()
        log = out / "logs" / f"{name}__{task}__seed{seed}.log"
        with log.open("a") as handle:
            done = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT, check=False)
        return f"{name} {task} seed {seed}: exit {done.returncode} after {time.perf_counter() - start:.0f} s"

    print(f"{len(jobs)} jobs on {args.jobs} processes", flush=True)
    with ThreadPoolExecutor(args.jobs) as pool:
        for future in as_completed([pool.submit(run, job) for job in jobs]):
            print(future.result(), flush=True)
    for name in args.experiments.split(","):
        command = [sys.executable, "-m", "app", "reproduce", name, "--out", str(out), "--no-record"]
        if args.steps:
            command += ["--steps", str(args.steps)]
        if args.seeds:
            command += ["--seeds", str(args.seeds)]
        if args.tasks:
            command += [arg for task in args.tasks.split(",") for arg in ("--task", task)]
        subprocess.run(command, check=False)  # every run is done: this only writes the report


if __name__ == "__main__":
    main()
