"""Benchmark (not a test): how fast compiled helper rewards evaluate, and what they cost inside training.

Measures
    1. A typical helper on a 100k-row batch: the torque preset on Hopper-v5 and the harmful CartPole preset,
       in float64 numpy.
    2. The per-env-step overhead in training: the torque helper evaluated once over a 2,048-step rollout
       batch (how the trainer calls it), against 2,048 raw ``Hopper-v5`` steps with random actions. The
       target is under 5 % of the step time. For comparison, the cost if a loop called it once per step.
    3. The cost of a refusal and of a compile.

Run: ``python benchmarks/expression_speed.py`` (about 10 s). Timings are the median of several repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from core.envs.registry import describe_env, make_env
from core.rewards import HELPER_PRESETS, HelperInputs, HelperRewardError, compile_helper_reward

ROLLOUT_STEPS = 2048
OVERHEAD_TARGET_PERCENT = 5.0


def median_seconds(function: Callable[[], object], *, repeats: int, number: int = 1) -> float:
    """Median over ``repeats`` of the mean time of ``number`` back-to-back calls."""
    function()  # warm up caches and lazy imports
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            function()
        samples.append((time.perf_counter() - start) / number)
    return statistics.median(samples)


def random_batch(env_id: str, rows: int, seed: int = 0) -> HelperInputs:
    """Random transitions with the env's shapes (values do not change the cost of these helpers)."""
    env = describe_env(env_id)
    rng = np.random.default_rng(seed)
    if env.action_kind == "discrete":
        action = rng.integers(0, 2, size=(rows, 1)).astype(np.float64)
    else:
        action = rng.uniform(-1, 1, size=(rows, env.action_dim))
    return HelperInputs(
        obs=rng.normal(size=(rows, env.obs_dim)).astype(
            np.float32
        ),  # envs hand out float32 observations
        action=action,
        next_obs=rng.normal(size=(rows, env.obs_dim)).astype(np.float32),
        t=rng.integers(0, 1000, size=rows).astype(np.float64),
        done=(rng.random(rows) < 0.01).astype(np.float64),
    )


def raw_env_steps(env_id: str, steps: int, seed: int = 0) -> Callable[[], None]:
    """A closure that steps one env ``steps`` times with random actions, resetting as episodes end."""
    env = make_env(env_id)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    actions = [env.action_space.sample() for _ in range(steps)]

    def run() -> None:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=100_000, help="rows of the large batch")
    parser.add_argument("--repeats", type=int, default=15, help="repeats per measurement")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the training workers run

    print(f"1. One evaluation of a {args.rows:,}-row batch (median of {args.repeats})")
    for preset_name, env_id in [
        ("torque_hopper", "Hopper-v5"),
        ("cartpole_harmful", "CartPole-v1"),
    ]:
        expression = HELPER_PRESETS[preset_name].expression
        helper = compile_helper_reward(expression, describe_env(env_id))
        batch = random_batch(env_id, args.rows)
        numpy_s = median_seconds(lambda h=helper, b=batch: h(b), repeats=args.repeats)
        print(f"   {preset_name:<17} {expression:<40} {numpy_s * 1e3:6.2f} ms")

    print(f"\n2. Overhead per env step in training (Hopper-v5, {ROLLOUT_STEPS}-step rollout)")
    helper = compile_helper_reward(
        HELPER_PRESETS["torque_hopper"].expression, describe_env("Hopper-v5")
    )
    rollout = random_batch("Hopper-v5", ROLLOUT_STEPS)
    env_s = median_seconds(raw_env_steps("Hopper-v5", ROLLOUT_STEPS), repeats=5)
    batched_s = median_seconds(lambda: helper(rollout), repeats=args.repeats, number=20)
    single_rows = [
        HelperInputs(*(field[i : i + 1] for field in rollout)) for i in range(ROLLOUT_STEPS)
    ]

    def per_step() -> None:
        for row in single_rows:
            helper(row)

    per_step_s = median_seconds(per_step, repeats=3)
    batched_percent = 100 * batched_s / env_s
    print(
        f"   {ROLLOUT_STEPS} raw env steps           {env_s * 1e3:8.1f} ms  ({ROLLOUT_STEPS / env_s:,.0f} steps/s)"
    )
    print(
        f"   helper, one batched call     {batched_s * 1e3:8.3f} ms  = {batched_percent:.3f} % of the step time "
        f"({'within' if batched_percent < OVERHEAD_TARGET_PERCENT else 'OVER'} the {OVERHEAD_TARGET_PERCENT:g} % target)"
    )
    print(
        f"   helper, called once per step {per_step_s * 1e3:8.1f} ms  = {100 * per_step_s / env_s:.1f} % "
        f"({per_step_s / ROLLOUT_STEPS * 1e6:.1f} us per call; for comparison only, the trainer batches)"
    )

    print("\n3. Compile and refusal")
    env = describe_env("CartPole-v1")
    compile_s = median_seconds(
        lambda: compile_helper_reward(HELPER_PRESETS["cartpole_harmful"].expression, env),
        repeats=args.repeats,
        number=50,
    )
    print(f"   compile cartpole_harmful      {compile_s * 1e6:8.1f} us")
    for label, source in [
        ("attribute chain", "().__class__.__bases__[0].__subclasses__()"),
        ("999-deep unary chain", "-" * 998 + "1"),
        ("500-term comparison", "<".join(["x"] * 500)),
        ("20k-character bracket bomb", "(" * 10_000 + ")" * 10_000),
    ]:

        def refuse(source: str = source) -> None:
            try:
                compile_helper_reward(source, env)
            except HelperRewardError:
                return
            raise AssertionError("accepted")

        print(
            f"   refuse {label:<27}{median_seconds(refuse, repeats=args.repeats, number=5) * 1e3:8.3f} ms"
        )


if __name__ == "__main__":
    main()
