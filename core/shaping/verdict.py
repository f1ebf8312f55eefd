"""A verdict per helper, read off its learned weight z_φ: keep, fade or flip, with a confidence.

z starts at 1 (the helper as written). The verdict reads z̄, the mean of the batch-mean z over the last quarter
of the outer steps (where the learner has had its say), in three bands:

    keep   z̄ ≥ 0.5            the learner uses the helper at least at half the weight it was written with
    flip   z̄ ≤ −0.25          the learner reverses it, decisively (a quarter of the written weight, negated)
    fade   in between         the learner has turned it (nearly) off

The flip band starts below 0, not at 0, so a faded helper whose weight hovers around 0 is not called flipped.
The confidence is the fraction of bootstrap replicates of z̄ that land in the same band, and the interval is their
95% percentile interval. A replicate resamples the window's iterations in circular blocks of ⌈n^(1/3)⌉ (z drifts
slowly, so neighbouring iterations are not independent) and, within each iteration, the states of its batch,
by the central-limit form of resampling them: the batch mean plus N(0, std² / batch size).

Across seeds (``seed_agreement``) the consensus is the band of the mean z̄ over the seeds, and the agreement is
how many seeds' own verdicts match it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

Verdict = Literal["keep", "fade", "flip"]

KEEP_AT_LEAST = 0.5
"""z̄ at or above this: keep."""
FLIP_AT_MOST = -0.25
"""z̄ at or below this: flip."""
WINDOW_FRACTION = 0.25
"""The verdict reads the last quarter of the outer steps."""
BOOTSTRAP_REPLICATES = 2000


def verdict_of(weight: float) -> Verdict:
    """The band of a helper weight z̄ (see the module docstring)."""
    if weight >= KEEP_AT_LEAST:
        return "keep"
    if weight <= FLIP_AT_MOST:
        return "flip"
    return "fade"


@dataclass(frozen=True, kw_only=True)
class HelperVerdict:
    """The verdict on one helper of one run."""

    verdict: Verdict
    weight: float
    """z̄: the mean batch-mean z over the window."""
    interval: tuple[float, float]
    """95% bootstrap interval of z̄."""
    confidence: float
    """Fraction of bootstrap replicates of z̄ in the same band as z̄, in [0, 1]."""
    window_start_step: int
    """The env step of the window's first iteration."""
    iterations: int
    """Outer steps in the window."""


def helper_verdict(
    steps: Sequence[float],
    means: Sequence[float],
    stds: Sequence[float] | None = None,
    *,
    batch_size: int | None = None,
    window_fraction: float = WINDOW_FRACTION,
    replicates: int = BOOTSTRAP_REPLICATES,
    seed: int = 0,
) -> HelperVerdict | None:
    """The verdict from a run's per-iteration z statistics (``shaping/helper_weight_{mean,std}/<name>``).

    Args:
        steps: env steps of the iterations, ascending.
        means: batch-mean z per iteration.
        stds: batch std of z per iteration (over states), or None to resample iterations only.
        batch_size: states per batch (the CLT scale of the within-batch resampling); None or with ``stds``
            None: no within-batch noise.
        window_fraction: the fraction of the last iterations the verdict reads.
        replicates: bootstrap replicates.
        seed: of the bootstrap's generator (the verdict of the same data is always the same).

    Returns:
        The verdict, or None with fewer than 2 iterations (nothing learned yet to judge).
    """
    if len(steps) != len(means) or (stds is not None and len(stds) != len(means)):
        raise ValueError(
            f"steps, means and stds must have one entry per iteration, got "
            f"{len(steps)}, {len(means)} and {None if stds is None else len(stds)}"
        )
    if not 0 < window_fraction <= 1:
        raise ValueError(f"window_fraction must be in (0, 1], got {window_fraction}")
    if len(means) < 2:
        return None
    size = max(1, math.ceil(window_fraction * len(means)))
    window = np.asarray(means[-size:], dtype=np.float64)
    spread = (
        np.zeros_like(window)
        if stds is None or not batch_size
        else np.asarray(stds[-size:], dtype=np.float64) / math.sqrt(batch_size)
    )
    weight = float(window.mean())
    generator = np.random.default_rng(seed)
    block = max(1, math.ceil(size ** (1 / 3)))
    blocks = math.ceil(size / block)
    starts = generator.integers(0, size, size=(replicates, blocks))
    replicate_weights = block_bootstrap_means(
        window, spread, starts, block=block, normals=generator.standard_normal(replicates)
    )
    verdict = verdict_of(weight)
    bands = np.where(
        replicate_weights >= KEEP_AT_LEAST,
        "keep",
        np.where(replicate_weights <= FLIP_AT_MOST, "flip", "fade"),
    )
    low, high = np.percentile(replicate_weights, [2.5, 97.5])
    return HelperVerdict(
        verdict=verdict,
        weight=weight,
        interval=(float(low), float(high)),
        confidence=float((bands == verdict).mean()),
        window_start_step=int(steps[-size]),
        iterations=size,
    )


def block_bootstrap_means(
    window: np.ndarray,
    spread: np.ndarray,
    starts: np.ndarray,
    *,
    block: int,
    normals: np.ndarray,
) -> np.ndarray:
    """The bootstrap replicates of z̄: circular blocks of ``window`` resampled, each element with its noise.

    Replicate r concatenates the blocks of length ``block`` that start at ``starts[r]`` (wrapping around the
    window), cut to the window's length n, and averages x_i + spread_i ε_i over those n indices i, with
    independent standard normal ε_i. That noise sums to sqrt(Σ_i spread_i²) times one standard normal
    (``normals[r]``), and a block's sums come from prefix sums: O(replicates × blocks) work and memory,
    where indexing every element would take O(replicates × n), 400 MB per array for n = 25k.

    Args:
        window: the n batch-mean z values the verdict reads.
        spread: per element, the standard deviation of its within-batch noise (std / sqrt(batch size)).
        starts: ``[replicates, blocks]`` block starts in [0, n), with ``blocks = ceil(n / block)``.
        block: the block length, at most n.
        normals: ``[replicates]`` standard normal draws, one per replicate.

    Returns:
        ``[replicates]`` replicate means.
    """
    size = window.shape[0]
    last = (
        size - (starts.shape[1] - 1) * block
    )  # what the last block keeps after the cut: 1 to block
    first = np.arange(size)

    def block_sums(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Sums of the whole and of the cut block starting at each index, circularly.
        prefix = np.concatenate([[0.0], np.cumsum(np.concatenate([values, values[:block]]))])
        return prefix[first + block] - prefix[first], prefix[first + last] - prefix[first]

    whole, cut = block_sums(window)
    whole_var, cut_var = block_sums(spread**2)
    totals = whole[starts[:, :-1]].sum(axis=1) + cut[starts[:, -1]]
    variances = whole_var[starts[:, :-1]].sum(axis=1) + cut_var[starts[:, -1]]
    means: np.ndarray = (totals + np.sqrt(np.maximum(variances, 0.0)) * normals) / size
    return means


@dataclass(frozen=True, kw_only=True)
class SeedAgreement:
    """The verdict on one helper across the seeds of a group of runs."""

    verdict: Verdict
    """The band of the mean z̄ over the seeds."""
    weight: float
    """Mean z̄ over the seeds."""
    standard_error: float
    """Standard error of that mean (0 for one seed)."""
    agreeing: int
    """Seeds whose own verdict is ``verdict``."""
    seeds: int


def seed_agreement(verdicts: Sequence[HelperVerdict]) -> SeedAgreement | None:
    """How many seeds agree on a helper (None for no verdicts)."""
    if not verdicts:
        return None
    weights = np.asarray([v.weight for v in verdicts])
    weight = float(weights.mean())
    consensus = verdict_of(weight)
    error = float(weights.std(ddof=1) / math.sqrt(len(weights))) if len(weights) > 1 else 0.0
    return SeedAgreement(
        verdict=consensus,
        weight=weight,
        standard_error=error,
        agreeing=sum(v.verdict == consensus for v in verdicts),
        seeds=len(verdicts),
    )


def evidence_t(gradients: Sequence[float]) -> float:
    """How far a run's evidence on a helper stands out from noise: Σ dJ_p/dz̄ over σ √n.

    ``gradients`` are the outer steps' dJ_p/dz̄ (``shaping/helper_weight_gradient/<name>``); σ is one step's noise,
    measured robustly from the steps' successive differences (1.4826 · MAD / √2, so a burst of real evidence
    or a drifting mean does not count as noise). Under independent zero-mean noise the statistic is about
    N(0, 1), so z̄ can end far from 1 with |t| < 2: the step on z̄ (Adam's) is the same size whether the evidence
    is signal or noise. A short burst of evidence, as a harmful helper gives on the first outer steps, reads
    large. nan with fewer than three finite steps or no measurable noise.
    """
    values = np.asarray([g for g in gradients if math.isfinite(g)], dtype=np.float64)
    if values.size < 3:
        return math.nan
    differences = np.diff(values)
    noise = 1.4826 * float(np.median(np.abs(differences - np.median(differences)))) / math.sqrt(2)
    if noise == 0.0:
        return math.nan
    return float(values.sum()) / (noise * math.sqrt(values.size))


def pooled_evidence_t(statistics: Sequence[float]) -> float:
    """Seeds' :func:`evidence_t` pooled by Stouffer's rule, Σ t_i / √k over the finite ones (nan for none)."""
    finite = [t for t in statistics if math.isfinite(t)]
    return sum(finite) / math.sqrt(len(finite)) if finite else math.nan
