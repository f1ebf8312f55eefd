"""Helpers of known value on a bandit with PPO's standardised step, against the exact derivative dE[J]/dz.

The truth (``StandardisedBandit.exact_derivative``) is a sum over every possible batch; the learner's sampled
estimator (``sampled_derivative``, built from core.shaping's own estimators) must agree with it in expectation,
within a few standard errors, and in sign. The raw surrogate of earlier versions is checked to FAIL the same
tests, so they can tell the bug from the fix.
"""

from __future__ import annotations

import statistics

import pytest
import torch

from core.shaping.known_answers import StandardisedBandit

torch.set_num_threads(1)
DRAWS = 1500
STANDARD_ERRORS = 4.0

BANDIT = StandardisedBandit()
HELPERS = BANDIT.helpers()


def _sampled(name: str, weight: float = 1.0, **options: str) -> tuple[float, float]:
    """Mean and standard error of the sampled estimator over DRAWS independent batches."""
    generator = torch.Generator().manual_seed(12_345)
    draws = [
        BANDIT.sampled_derivative(HELPERS[name], weight, generator=generator, **options)  # type: ignore[arg-type]
        for _ in range(DRAWS)
    ]
    return statistics.fmean(draws), statistics.stdev(draws) / DRAWS**0.5


@pytest.fixture(scope="module")
def exact() -> dict[str, float]:
    return {name: BANDIT.exact_derivative(helper, 1.0) for name, helper in HELPERS.items()}


@pytest.fixture(scope="module")
def sampled() -> dict[str, tuple[float, float]]:
    return {name: _sampled(name) for name in HELPERS}


def test_a_pure_rescale_is_worth_at_least_20x_less_than_a_harmful_helper_of_the_same_size(exact):
    assert abs(exact["rescale"]) * 20 <= abs(exact["wrong_action"])
    assert abs(exact["negative_rescale"]) * 20 <= abs(exact["wrong_action"])


def test_iid_noise_fades_from_either_side(exact):
    assert exact["noise"] < 0.0  # at z = 1: shrink toward 0
    assert BANDIT.exact_derivative(HELPERS["noise"], 0.6) < 0.0
    assert BANDIT.exact_derivative(HELPERS["noise"], -0.3) > 0.0  # below 0: grow toward 0


def test_a_helper_that_rewards_the_wrong_action_flips():
    for weight in (1.0, 0.5, -0.25):  # the ascent keeps going past 0
        assert BANDIT.exact_derivative(HELPERS["wrong_action"], weight) < 0.0


def test_the_primary_return_after_the_step_says_the_same():
    def value(name: str, weight: float) -> float:
        return float(
            BANDIT.expected_return(HELPERS[name], torch.tensor(weight, dtype=torch.float64))
        )

    assert value("rescale", 0.5) == pytest.approx(value("rescale", 1.0), abs=1e-9)
    assert value("noise", 0.0) > value("noise", 1.0)
    assert value("wrong_action", -1.0) > value("wrong_action", 0.0) > value("wrong_action", 1.0)


@pytest.mark.parametrize("name", list(HELPERS))
def test_the_sampled_estimator_agrees_with_the_exact_derivative(name, exact, sampled):
    mean, error = sampled[name]
    assert abs(mean - exact[name]) <= STANDARD_ERRORS * error + 1e-12, (mean, error, exact[name])


def test_the_sampled_estimator_has_the_signs_that_decide_the_verdicts(sampled):
    noise, noise_error = sampled["noise"]
    wrong, wrong_error = sampled["wrong_action"]
    assert noise + STANDARD_ERRORS * noise_error < 0.0
    assert wrong + STANDARD_ERRORS * wrong_error < 0.0
    for rescale in ("rescale", "negative_rescale"):
        assert abs(sampled[rescale][0]) * 20 <= abs(wrong)


def test_the_raw_surrogate_fails_what_the_standardised_one_passes(exact):
    """Regression: the surrogate of earlier versions pushes a positive rescale up and flips a negative one."""
    rescale, rescale_error = _sampled("rescale", surrogate="raw")
    negative, negative_error = _sampled("negative_rescale", surrogate="raw")
    wrong, _ = _sampled("wrong_action", surrogate="raw")
    assert rescale - STANDARD_ERRORS * rescale_error > 0.0
    assert negative + STANDARD_ERRORS * negative_error < 0.0
    assert abs(rescale) * 20 > abs(wrong)  # the 20x test above would catch it
    assert abs(rescale - exact["rescale"]) > 10 * rescale_error


def test_measuring_g_p_on_the_batch_just_fitted_is_biased(exact):
    """Why the learner measures g_p on the next rollout: the same-batch estimate overstates the fade."""
    mean, error = _sampled("noise", outer_batch="same")
    assert mean - exact["noise"] < -STANDARD_ERRORS * error
