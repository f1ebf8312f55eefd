"""The helper verdict (keep, fade, flip) on z series whose answer is known by construction."""

from __future__ import annotations

import numpy as np
import pytest

from core import helper_verdict, seed_agreement
from core.shaping.verdict import (
    FLIP_AT_MOST,
    KEEP_AT_LEAST,
    block_bootstrap_means,
    evidence_t,
    pooled_evidence_t,
    verdict_of,
)


def _series(
    values: list[float], *, std: float = 0.0
) -> tuple[list[float], list[float], list[float]]:
    steps = [2048.0 * (i + 1) for i in range(len(values))]
    return steps, values, [std] * len(values)


def test_bands() -> None:
    assert verdict_of(1.0) == "keep"
    assert verdict_of(KEEP_AT_LEAST) == "keep"
    assert verdict_of(0.49) == "fade"
    assert verdict_of(0.0) == "fade"
    assert verdict_of(-0.2) == "fade"
    assert verdict_of(FLIP_AT_MOST) == "flip"
    assert verdict_of(-3.0) == "flip"


def test_an_untouched_helper_is_kept_with_full_confidence() -> None:
    verdict = helper_verdict(*_series([1.0] * 40), batch_size=2048)
    assert verdict is not None
    assert verdict.verdict == "keep"
    assert verdict.weight == pytest.approx(1.0)
    assert verdict.interval == pytest.approx((1.0, 1.0))
    assert verdict.confidence == 1.0
    assert verdict.iterations == 10
    assert verdict.window_start_step == 2048 * 31


def test_only_the_last_quarter_counts() -> None:
    # Trusted for three quarters of the run, flipped at the end: the verdict is the end.
    values = [1.0] * 30 + [-1.0] * 10
    verdict = helper_verdict(*_series(values))
    assert verdict is not None
    assert verdict.verdict == "flip"
    assert verdict.weight == pytest.approx(-1.0)


def test_a_weight_hovering_around_zero_fades_and_is_not_called_flipped() -> None:
    rng = np.random.default_rng(0)
    values = list(0.1 * rng.standard_normal(80))
    verdict = helper_verdict(*_series(values, std=0.3), batch_size=2048)
    assert verdict is not None
    assert verdict.verdict == "fade"
    assert verdict.confidence > 0.99
    low, high = verdict.interval
    assert low < verdict.weight < high
    assert low > -0.25 and high < 0.5


def test_confidence_falls_near_a_band_edge_and_the_interval_covers_it() -> None:
    rng = np.random.default_rng(1)
    values = list(KEEP_AT_LEAST + 0.3 * rng.standard_normal(200))
    verdict = helper_verdict(*_series(values))
    assert verdict is not None
    assert 0.2 < verdict.confidence < 0.95
    assert verdict.interval[0] < KEEP_AT_LEAST < verdict.interval[1]


def test_within_batch_spread_widens_the_interval() -> None:
    values = [0.8, 0.82, 0.79, 0.81] * 10
    narrow = helper_verdict(*_series(values, std=0.0), batch_size=16)
    wide = helper_verdict(*_series(values, std=2.0), batch_size=16)
    assert narrow is not None and wide is not None
    assert (wide.interval[1] - wide.interval[0]) > 2 * (narrow.interval[1] - narrow.interval[0])


def test_the_same_data_always_gives_the_same_verdict() -> None:
    rng = np.random.default_rng(2)
    series = _series(list(rng.standard_normal(30)), std=0.5)
    assert helper_verdict(*series, batch_size=64) == helper_verdict(*series, batch_size=64)


def test_too_little_data_has_no_verdict_and_bad_input_is_refused() -> None:
    assert helper_verdict([2048.0], [1.0]) is None
    with pytest.raises(ValueError, match="one entry per iteration"):
        helper_verdict([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="window_fraction"):
        helper_verdict([1.0, 2.0], [1.0, 1.0], window_fraction=0.0)


def test_seed_agreement_counts_the_seeds_that_share_the_consensus() -> None:
    runs = [[-1.0] * 8, [-0.8] * 8, [-1.2] * 8, [0.1] * 8, [1.0] * 8]
    verdicts = [helper_verdict(*_series(values)) for values in runs]
    agreement = seed_agreement([v for v in verdicts if v is not None])
    assert agreement is not None
    assert agreement.verdict == "flip"  # mean of (-1, -0.8, -1.2, 0.1, 1.0) = -0.38
    assert agreement.agreeing == 3
    assert agreement.seeds == 5
    assert agreement.weight == pytest.approx(-0.38)
    assert agreement.standard_error == pytest.approx(
        np.std([-1, -0.8, -1.2, 0.1, 1.0], ddof=1) / 5**0.5
    )
    assert seed_agreement([]) is None


@pytest.mark.parametrize("size", [1, 2, 7, 40, 1001])
def test_block_bootstrap_means_equal_the_mean_over_every_resampled_element(size: int) -> None:
    # The reference indexes every element of every replicate, as the module docstring defines a replicate,
    # with the within-batch noise written as one normal of the summed variance (a sum of independent normals).
    rng = np.random.default_rng(size)
    window, spread = rng.normal(size=size), rng.uniform(0.0, 2.0, size=size)
    block = max(1, int(np.ceil(size ** (1 / 3))))
    blocks = int(np.ceil(size / block))
    starts = rng.integers(0, size, size=(50, blocks))
    normals = rng.standard_normal(50)
    index = ((starts[:, :, None] + np.arange(block)) % size).reshape(50, -1)[:, :size]
    expected = (window[index].sum(1) + np.sqrt((spread[index] ** 2).sum(1)) * normals) / size
    got = block_bootstrap_means(window, spread, starts, block=block, normals=normals)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_the_within_batch_noise_of_a_replicate_has_the_variance_of_its_elements_noise() -> None:
    # One replicate's noise, drawn element by element, against the one-normal form: same variance.
    rng = np.random.default_rng(3)
    size, block = 64, 4
    spread = rng.uniform(0.0, 1.0, size=size)
    starts = rng.integers(0, size, size=(1, size // block))
    index = ((starts[:, :, None] + np.arange(block)) % size).reshape(-1)
    per_element = (spread[index] * rng.standard_normal((20_000, size))).mean(1)
    one_normal = block_bootstrap_means(
        np.zeros(size),
        spread,
        np.repeat(starts, 20_000, 0),
        block=block,
        normals=rng.standard_normal(20_000),
    )
    assert per_element.var() == pytest.approx(one_normal.var(), rel=0.05)
    assert one_normal.var() == pytest.approx((spread[index] ** 2).sum() / size**2, rel=0.05)


def test_evidence_t_by_hand() -> None:
    # Differences 1, 2, 3, 4: median 2.5, absolute deviations 1.5, 0.5, 0.5, 1.5, their median 1, so
    # σ = 1.4826 / √2; Σ = 25 over n = 5 steps.
    want = 25.0 / (1.4826 / np.sqrt(2.0) * np.sqrt(5.0))
    assert evidence_t([1, 2, 4, 7, 11]) == pytest.approx(want, rel=1e-12)
    assert evidence_t([1, 2, float("nan"), 4, 7, 11]) == pytest.approx(want, rel=1e-12)
    assert np.isnan(evidence_t([1.0, 2.0]))  # too short to measure the noise
    assert np.isnan(evidence_t([0.5] * 27))  # no noise to measure


def test_evidence_t_is_standard_normal_under_noise_and_grows_with_signal() -> None:
    generator = np.random.default_rng(3)
    noise = [evidence_t(generator.normal(0.0, 3e-3, size=488)) for _ in range(400)]
    assert abs(float(np.mean(noise))) < 0.15
    assert 0.85 < float(np.std(noise)) < 1.15
    # A mean of a tenth of the noise's sd over 488 steps: t near 0.1 √488 = 2.2.
    signal = [evidence_t(generator.normal(3e-4, 3e-3, size=488)) for _ in range(400)]
    assert 1.9 < float(np.mean(signal)) < 2.5


def test_a_burst_of_evidence_reads_large_where_a_t_test_of_the_mean_would_not() -> None:
    # A harmful helper's evidence: ten large steps, then noise (docs/helper_truth.md, harmful_pd).
    generator = np.random.default_rng(4)
    quiet = generator.normal(0.0, 1e-3, size=185)
    small, large = (np.concatenate([np.full(10, burst), quiet]) for burst in (-0.03, -0.3))
    assert evidence_t(small) < -10.0
    assert evidence_t(large) == pytest.approx(10 * evidence_t(small), rel=0.05)

    # The plain t of the mean (its error from the spread of the same steps) saturates near −√10 instead.
    def plain(g: np.ndarray) -> float:
        return float(g.mean() / (g.std(ddof=1) / np.sqrt(g.size)))

    assert -3.5 < plain(large) < plain(small) < -2.5


def test_pooled_evidence_t_is_stouffers() -> None:
    assert pooled_evidence_t([1.0, 1.0, 1.0, 1.0]) == pytest.approx(2.0)
    assert pooled_evidence_t([2.0, float("nan")]) == pytest.approx(2.0)
    assert np.isnan(pooled_evidence_t([]))
