"""PPO's returns at a budget, one seed per line: the check that a speed change left learning as it was.

    python benchmarks/ppo_returns.py [--env Hopper-v5] [--steps 1000000] [--seeds 1,2,3]

Each seed trains ``core.train(TrainConfig(env_id, total_steps, seed))`` with PPO's defaults on one torch thread
and prints the mean return of its last 20 episodes and its wall time, then the mean and standard error.
docs/ppo.md quotes these numbers before and after each change to the update.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from core import Metrics, TrainConfig, train


def final_return(env_id: str, steps: int, seed: int) -> float:
    returns = [
        episode.episode_return
        for event in train(TrainConfig(env_id=env_id, total_steps=steps, seed=seed))
        if isinstance(event, Metrics)
        for episode in event.episodes
    ]
    return float(np.mean(returns[-20:]))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--seeds", default="1,2,3", help="comma-separated seeds")
    args = parser.parse_args()
    torch.set_num_threads(1)
    finals = []
    for seed in (int(s) for s in args.seeds.split(",")):
        start = time.perf_counter()
        finals.append(final_return(args.env, args.steps, seed))
        print(
            f"{args.env} seed {seed}: {finals[-1]:.1f} after {args.steps} steps "
            f"({time.perf_counter() - start:.0f} s)",
            flush=True,
        )
    if len(finals) > 1:
        se = statistics.stdev(finals) / len(finals) ** 0.5
        print(f"mean {statistics.mean(finals):.1f} +- {se:.1f} (se) over {len(finals)} seeds")


if __name__ == "__main__":
    main()
