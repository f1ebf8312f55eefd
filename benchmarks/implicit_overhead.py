"""Wall time per env step of the implicit method against plain PPO: same env, steps and seed, alternating.

    python benchmarks/implicit_overhead.py [--env Hopper-v5] [--steps 20480] [--rounds 2] [--solver fisher]

The implicit run learns z_phi for the torque helper with the outer step every iteration and 10 CG iterations
(the target: within 1.1x of PPO's time per step; measured 0.99-1.01x, and 1.07x since PPO's update
got faster, docs/method.md §5).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from core import HELPER_PRESETS, HelperSpec, make_train_config, train


def seconds_per_step(method: str, *, env_id: str, steps: int, seed: int, solver: str) -> float:
    preset = HELPER_PRESETS[f"torque_{env_id.split('-')[0].lower()}"]
    hyperparameters = (
        {"solver": solver, "cg_iterations": 10, "outer_every": 1} if method == "implicit" else {}
    )
    config = make_train_config(
        env_id=env_id,
        method=method,
        total_steps=steps,
        seed=seed,
        helpers=(HelperSpec(name="torque", expression=preset.expression),),
        hyperparameters=hyperparameters,
    )
    start = time.perf_counter()
    for _ in train(config):
        pass
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=20_480)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument(
        "--solver", default="fisher", choices=["fisher", "cg", "neumann", "identity"]
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    timings: dict[str, list[float]] = {"ppo": [], "implicit": []}
    for round_index in range(args.rounds):
        for method in timings:
            per_step = seconds_per_step(
                method, env_id=args.env, steps=args.steps, seed=round_index + 1, solver=args.solver
            )
            timings[method].append(per_step)
            print(f"round {round_index + 1}: {method:8s} {per_step * 1e6:7.1f} us/step", flush=True)
    ppo, ours = statistics.median(timings["ppo"]), statistics.median(timings["implicit"])
    print(
        f"\n{args.env}, {args.steps} steps x {args.rounds} rounds, solver {args.solver}, outer step every iteration"
    )
    print(f"ppo       {ppo * 1e6:7.1f} us/step")
    print(f"implicit  {ours * 1e6:7.1f} us/step")
    print(f"ratio     {ours / ppo:7.2f}x")


if __name__ == "__main__":
    main()
