"""The paper's method on CartPole with a fixed seed and a small budget: the verdicts of helpers of known value.

A harmful near-upright penalty is flipped, a helper that only rescales r_p keeps z at 1, a helpful bonus is
kept and a helpful penalty is not flipped; ``benchmarks/helper_truth.py`` runs the same helpers over 5 seeds on
both CartPoles (docs/helper_truth.md). Service defaults; seed 1; each run takes 25-40 s on one core.
"""

import numpy as np

from core import HELPER_PRESETS, HelperSpec, Metrics, helper_verdict, make_train_config, train

STEPS = 100_000
CONTROL_STEPS = 60_000


def _run(expression: str, *, steps: int, seed: int = 1):
    """(the verdict of the helper, mean return of the last 20 episodes, every z̄ logged)."""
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
    return verdict, float(np.mean(returns[-20:])), means


def test_a_harmful_helper_is_flipped_and_the_agent_still_learns_the_task():
    verdict, final_return, _ = _run(HELPER_PRESETS["cartpole_harmful"].expression, steps=STEPS)
    assert verdict.verdict == "flip", verdict
    assert final_return >= 300.0  # a random policy balances for about 22 steps


def test_a_helper_that_only_rescales_the_reward_keeps_its_weight():
    # r_p = 1 on every CartPole step, so -0.5 makes every reward 0.5: PPO's update cannot tell the difference.
    verdict, _, means = _run("-0.5", steps=CONTROL_STEPS)
    assert verdict.verdict == "keep"
    assert min(means) >= 0.9 and max(means) <= 1.1


def test_a_helpful_bonus_is_kept():
    verdict, _, _ = _run(HELPER_PRESETS["cartpole_helpful_bonus"].expression, steps=CONTROL_STEPS)
    assert verdict.verdict == "keep", verdict


def test_a_helpful_penalty_is_not_flipped():
    # Guards against an estimator biased toward flipping every penalty (docs/method.md §4). On discrete
    # CartPole its early evidence is negative, so it may fade (docs/helper_truth.md), but never flips.
    verdict, _, _ = _run(HELPER_PRESETS["cartpole_helpful_penalty"].expression, steps=CONTROL_STEPS)
    assert verdict.verdict != "flip", verdict
