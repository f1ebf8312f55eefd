"""z_phi trajectories of the implicit method on CartPole for harmful, random and helpful helpers, per solver.

    python benchmarks/z_trajectories.py [--steps 60000] [--seeds 2] [--solvers fisher,cg,identity] [--out z-trajectories]

Writes ``z_trajectories.csv`` (every outer step), ``z_<env>.png`` (mean z +- standard error over seeds per helper and
solver) and ``summary.md`` (final z, fraction of seeds flipped, final return) under --out.
"""

from __future__ import annotations

import argparse
import csv
import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from core import HELPER_PRESETS, HelperSpec, Metrics, make_train_config, train

ENVS = ("CartPole-v1", "ContinuousCartPole-v0")
HELPERS = (
    "cartpole_harmful",
    "cartpole_random",
    "cartpole_helpful_bonus",
    "cartpole_helpful_penalty",
)


def run(
    env_id: str, helper: str, solver: str, seed: int, steps: int
) -> tuple[list[int], list[float], float]:
    config = make_train_config(
        env_id=env_id,
        method="implicit",
        total_steps=steps,
        seed=seed,
        helpers=(HelperSpec(name="h", expression=HELPER_PRESETS[helper].expression),),
        hyperparameters={"solver": solver},
    )
    steps_seen, weights, returns = [], [], []
    for event in train(config):
        if isinstance(event, Metrics):
            steps_seen.append(event.env_steps)
            weights.append(event.values["shaping/helper_weight_mean/h"])
            returns += [e.episode_return for e in event.episodes]
    return steps_seen, weights, float(np.mean(returns[-20:]))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--solvers", default="fisher,cg,identity")
    parser.add_argument("--envs", default=",".join(ENVS))
    parser.add_argument("--out", default="z-trajectories")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    solvers = args.solvers.split(",")
    envs = args.envs.split(",")
    results: dict[tuple[str, str, str], list[tuple[list[int], list[float], float]]] = {}
    with (out / "z_trajectories.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["env", "helper", "solver", "seed", "env_steps", "z_mean"])
        for env_id, helper, solver, seed in itertools.product(
            envs, HELPERS, solvers, range(1, args.seeds + 1)
        ):
            steps_seen, weights, final = run(env_id, helper, solver, seed, args.steps)
            results.setdefault((env_id, helper, solver), []).append((steps_seen, weights, final))
            writer.writerows(
                [env_id, helper, solver, seed, s, w]
                for s, w in zip(steps_seen, weights, strict=True)
            )
            handle.flush()
            print(
                f"{env_id:22s} {helper:26s} {solver:8s} seed {seed}: z_end {np.mean(weights[-5:]):+.2f}, return {final:.0f}",
                flush=True,
            )

    lines = [
        f"Implicit method on CartPole, {args.steps} env steps, seeds 1..{args.seeds}, PPO defaults (2048 x 1 env).",
        "",
        "| env | helper | solver | final z (mean +- se) | seeds with z < 0 | final return (mean +- se) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for (env_id, helper, solver), runs in results.items():
        finals = np.array([np.mean(w[-5:]) for _, w, _ in runs])
        rets = np.array([r for _, _, r in runs])
        se = lambda x: x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else 0.0  # noqa: E731
        lines.append(
            f"| {env_id} | {helper} | {solver} | {finals.mean():+.2f} +- {se(finals):.2f} | "
            f"{int((finals < 0).sum())}/{len(finals)} | {rets.mean():.0f} +- {se(rets):.0f} |"
        )
    (out / "summary.md").write_text("\n".join(lines) + "\n")

    for env_id in envs:
        figure, axes = plt.subplots(1, len(HELPERS), figsize=(4 * len(HELPERS), 3.2), sharey=True)
        for axis, helper in zip(axes, HELPERS, strict=True):
            for solver in solvers:
                runs = results[(env_id, helper, solver)]
                length = min(len(w) for _, w, _ in runs)
                z = np.array([w[:length] for _, w, _ in runs])
                x = np.array(runs[0][0][:length])
                mean = z.mean(0)
                se = z.std(0, ddof=1) / np.sqrt(len(z)) if len(z) > 1 else np.zeros_like(mean)
                axis.plot(x, mean, label=solver)
                axis.fill_between(x, mean - se, mean + se, alpha=0.2)
            axis.axhline(0.0, color="k", lw=0.5)
            axis.set_title(helper.removeprefix("cartpole_"))
            axis.set_xlabel("env steps")
        axes[0].set_ylabel("mean z_phi")
        axes[0].legend()
        figure.suptitle(env_id)
        figure.tight_layout()
        figure.savefig(out / f"z_{env_id}.png", dpi=110)
        plt.close(figure)
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    main()
