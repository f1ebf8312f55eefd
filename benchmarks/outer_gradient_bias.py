"""The meta-gradient's estimators on a bandit whose truth is exact: PPO's surrogate vs the raw one, g_p measured
on the next batch vs on the batch the update just fitted.

    python benchmarks/outer_gradient_bias.py [--draws 4000] [--weight 1.0]

``core.shaping.known_answers.StandardisedBandit``: 3 arms with Bernoulli rewards, one standardised PPO step on a
batch of 5, E[J] after the step summed over every batch. For each helper of known value it prints the exact
dE[J]/dz and, over ``--draws`` independent batches, the mean ± standard error of three estimators: the
learner's (PPO's surrogate, g_p on the next batch), the same with g_p on the batch just fitted, and the raw
surrogate of earlier versions. The bias column is (mean − exact) / standard error.
"""

from __future__ import annotations

import argparse
import statistics

import torch

from core.shaping.known_answers import StandardisedBandit

ESTIMATORS = (
    ("ppo surrogate, next batch (ours)", {"surrogate": "ppo", "outer_batch": "next"}),
    ("ppo surrogate, same batch", {"surrogate": "ppo", "outer_batch": "same"}),
    ("raw surrogate, next batch", {"surrogate": "raw", "outer_batch": "next"}),
)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--draws", type=int, default=4000)
    parser.add_argument("--weight", type=float, default=1.0, help="the z at which to differentiate")
    args = parser.parse_args()
    torch.set_num_threads(1)
    bandit = StandardisedBandit()
    print(f"dE[J]/dz at z = {args.weight}, {args.draws} draws per estimator\n")
    print(f"| helper | exact | {' | '.join(name for name, _ in ESTIMATORS)} |")
    print(f"| --- | ---: | {' | '.join('---:' for _ in ESTIMATORS)} |")
    for name, helper in bandit.helpers().items():
        exact = bandit.exact_derivative(helper, args.weight)
        cells = []
        for _, options in ESTIMATORS:
            generator = torch.Generator().manual_seed(2026)
            draws = [
                bandit.sampled_derivative(helper, args.weight, generator=generator, **options)  # type: ignore[arg-type]
                for _ in range(args.draws)
            ]
            mean = statistics.fmean(draws)
            error = statistics.stdev(draws) / len(draws) ** 0.5
            bias = (mean - exact) / error if error > 0 else 0.0
            cells.append(f"{mean:+.2e} ± {error:.1e} (bias {bias:+.1f} s.e.)")
        print(f"| {name} | {exact:+.2e} | {' | '.join(cells)} |", flush=True)


if __name__ == "__main__":
    main()
