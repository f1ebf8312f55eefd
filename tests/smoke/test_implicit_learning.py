"""The paper's method on CartPole over three seeds: the verdicts of helpers of known value, by majority.

A harmful near-upright penalty is flipped, a helper that only rescales r_p keeps z at 1, a helpful bonus is
kept and a helpful penalty is not flipped. Each check asks for the expected outcome in at least two of three
seeds, with thresholds set from ``benchmarks/helper_truth.py``'s five seeds (docs/helper_truth.md), not from
one seed's numbers; the verdict's own thresholds (keep at z̄ >= 0.5, flip at z̄ <= -0.25) are the margins.

Marked slow (twelve runs of 25-40 s each on one core): ``benchmarks/learning_checks.sh`` runs them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pytest

from core import (
    HELPER_PRESETS,
    HelperSpec,
    HelperVerdict,
    Metrics,
    helper_verdict,
    make_train_config,
    train,
)

pytestmark = pytest.mark.slow

STEPS = 100_000
CONTROL_STEPS = 60_000
SEEDS = (1, 2, 3)
MAJORITY = 2
RANDOM_POLICY_RETURN = 22.0
"""Mean CartPole-v1 return of uniformly random actions (the episode ends when the pole falls)."""


@dataclass(frozen=True)
class LearningRun:
    seed: int
    verdict: HelperVerdict
    final_return: float
    """Mean primary return of the last 20 episodes."""
    weight_means: tuple[float, ...]
    """z̄ at every outer step."""


@functools.cache
def _run(expression: str, *, steps: int, seed: int) -> LearningRun:
    config = make_train_config(
        env_id="CartPole-v1",
        method="implicit",
        total_steps=steps,
        seed=seed,
        helpers=(HelperSpec(name="h", expression=expression),),
    )
    at, means, stds, returns = [], [], [], []
    for event in train(config):
        if isinstance(event, Metrics):
            at.append(event.env_steps)
            means.append(event.values["shaping/helper_weight_mean/h"])
            stds.append(event.values["shaping/helper_weight_std/h"])
            returns += [e.episode_return for e in event.episodes]
    verdict = helper_verdict(at, means, stds, batch_size=config.ppo.batch_size)
    assert verdict is not None
    return LearningRun(seed, verdict, float(np.mean(returns[-20:])), tuple(means))


def _runs(expression: str, steps: int) -> list[LearningRun]:
    return [_run(expression, steps=steps, seed=seed) for seed in SEEDS]


def _table(runs: list[LearningRun]) -> str:
    return "; ".join(
        f"seed {r.seed}: {r.verdict.verdict} (z̄ {r.verdict.weight:+.2f}), return {r.final_return:.0f}"
        for r in runs
    )


def test_a_harmful_helper_is_flipped_and_the_agent_still_learns_the_task():
    runs = _runs(HELPER_PRESETS["cartpole_harmful"].expression, STEPS)
    assert sum(r.verdict.verdict == "flip" for r in runs) >= MAJORITY, _table(runs)
    # Learning the task despite the helper: far above a random policy's ~22 steps in most seeds.
    assert sum(r.final_return >= 10 * RANDOM_POLICY_RETURN for r in runs) >= MAJORITY, _table(runs)


def test_a_helper_that_only_rescales_the_reward_keeps_its_weight():
    # r_p = 1 on every CartPole step, so -0.5 makes every reward 0.5: PPO's update cannot tell the difference.
    # An invariance, not a tendency: it must hold in every seed.
    runs = _runs("-0.5", CONTROL_STEPS)
    for run in runs:
        assert run.verdict.verdict == "keep", _table(runs)
        assert min(run.weight_means) >= 0.9 and max(run.weight_means) <= 1.1, _table(runs)


def test_a_helpful_bonus_is_kept():
    runs = _runs(HELPER_PRESETS["cartpole_helpful_bonus"].expression, CONTROL_STEPS)
    assert sum(r.verdict.verdict == "keep" for r in runs) >= MAJORITY, _table(runs)


def test_a_helpful_penalty_is_not_flipped():
    # Guards against an estimator biased toward flipping every penalty (docs/method.md §4). On discrete
    # CartPole its early evidence is negative, so it may fade (docs/helper_truth.md), but it never flips.
    runs = _runs(HELPER_PRESETS["cartpole_helpful_penalty"].expression, CONTROL_STEPS)
    assert all(r.verdict.verdict != "flip" for r in runs), _table(runs)
