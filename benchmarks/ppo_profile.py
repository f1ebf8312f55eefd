"""Where a PPO iteration's time goes: env stepping, acting and bookkeeping, the batch's tensors, GAE, the update.

    python benchmarks/ppo_profile.py [--env Hopper-v5] [--steps 20480]

Wraps the trainer's parts in wall-clock timers (no profiler, so no profiler overhead), trains PPO with its
defaults on one torch thread, and prints milliseconds per iteration for each part; "rest" is what the
trainer's own loop spends between them. The first iteration (warm-up) is left out.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch

import core.rl.experience as experience
import core.rl.trainer as trainer
from core import Metrics, TrainConfig, train

totals: dict[str, float] = defaultdict(float)


def timed(name: str, function: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - start

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=20_480)
    args = parser.parse_args()
    torch.set_num_threads(1)
    experience.LockstepEnvs.step = timed("env step", experience.LockstepEnvs.step)  # type: ignore[method-assign]
    experience.NumpyPolicy.act = timed("acting (numpy policy)", experience.NumpyPolicy.act)  # type: ignore[method-assign]
    trainer.shaping_batch = timed("batch tensors, log-probs, values", trainer.shaping_batch)
    trainer.gae_advantages = timed("GAE", trainer.gae_advantages)
    trainer.ppo_update = timed("PPO update (10 epochs x 32 minibatches)", trainer.ppo_update)

    iterations, first_end = 0, 0.0
    for event in train(TrainConfig(env_id=args.env, total_steps=args.steps, seed=1)):
        if isinstance(event, Metrics):
            iterations += 1
            if iterations == 1:
                first_end = time.perf_counter()
                totals.clear()
    wall = time.perf_counter() - first_end
    measured = iterations - 1
    collect = totals["env step"] + totals["acting (numpy policy)"]
    print(f"{args.env}, {measured} iterations of 2048 steps after the first, ms per iteration:")
    for name, seconds in totals.items():
        print(f"  {name:42s} {1000 * seconds / measured:7.1f}")
    rest = wall - sum(totals.values())
    print(f"  {'rest (collect loop, normalisation, trainer)':42s} {1000 * rest / measured:7.1f}")
    print(f"  {'whole iteration':42s} {1000 * wall / measured:7.1f}")
    print(
        f"  env-steps/s {2048 * measured / wall:.0f}; acting + env step {1000 * collect / measured:.1f} ms"
    )


if __name__ == "__main__":
    main()
