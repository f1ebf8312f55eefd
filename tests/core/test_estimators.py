"""The sampled estimators of docs/method.md §4-5 on the entropy-regularised bandit: with actions drawn from a
behaviour policy π_old ≠ π_θ (Remark 1's reuse of the batch), the score-function g_p, the surrogate's Hessian
and mixed term, and the whole implicit meta-gradient agree with the exact values within a few standard errors
(20 independent repeats × 20k samples, seeded), and in sign."""

from __future__ import annotations

from collections.abc import Sequence

import pytest
import torch

from core.shaping.estimators import (
    importance_weights,
    inner_surrogate,
    primary_surrogate,
    standardised_advantages,
)
from core.shaping.implicit import (
    flatten_tensors,
    gradient_with_graph,
    hessian_phi_theta_vjp,
    hessian_vector_product,
    implicit_gradient,
    make_linear_solver,
    negated_hessian_matvec,
)

torch.set_num_threads(1)
DTYPE = torch.float64
REPEATS, SAMPLES = 20, 20_000
STANDARD_ERRORS = 4.0


class SampledBandit:
    """K arms, logits (θ, 0), r_φ = r_p + w r_h + b, inner π·r_φ + τH(π) at its optimum θ*, outer π·r_p."""

    def __init__(self, *, arms: int = 4, tau: float = 0.7, seed: int = 1) -> None:
        generator = torch.Generator().manual_seed(seed)
        self.arms, self.tau = arms, tau
        self.primary = torch.randn(arms, generator=generator, dtype=DTYPE)
        self.helper = torch.randn(arms, generator=generator, dtype=DTYPE)
        self.weight = torch.tensor(0.5, dtype=DTYPE)
        self.bias = 0.3 * torch.randn(arms, generator=generator, dtype=DTYPE)
        reward = self.primary + self.weight * self.helper + self.bias
        self.theta_star = (reward[:-1] - reward[-1]) / tau
        # The behaviour policy that collected the batch: θ before the (last) inner update.
        self.behaviour_logits = torch.cat(
            [
                self.theta_star + 0.4 * torch.randn(arms - 1, generator=generator, dtype=DTYPE),
                torch.zeros(1, dtype=DTYPE),
            ]
        )

    def log_policy(self, theta: torch.Tensor) -> torch.Tensor:
        return torch.log_softmax(torch.cat([theta, theta.new_zeros(1)]), dim=0)

    # ---- exact quantities at θ* ------------------------------------------------------------------------------

    def exact_pieces(self) -> dict[str, torch.Tensor]:
        """g_p, A = −H_θ and B = ∇_φ∇_θ L (columns w, b_1..b_K) by autograd on the exact objectives."""
        theta = self.theta_star.clone().requires_grad_(True)
        weight = self.weight.clone().requires_grad_(True)
        bias = self.bias.clone().requires_grad_(True)
        log_pi = self.log_policy(theta)
        pi = log_pi.exp()
        inner = pi @ (self.primary + weight * self.helper + bias) - self.tau * (pi @ log_pi)
        inner_gradients = gradient_with_graph(inner, [theta])
        outer_gradient = torch.autograd.grad(pi @ self.primary, theta, retain_graph=True)[0]
        eye = torch.eye(self.arms - 1, dtype=DTYPE)
        hessian = torch.stack(
            [hessian_vector_product(inner_gradients, [theta], eye[i]) for i in range(self.arms - 1)]
        )
        mixed = hessian_phi_theta_vjp(inner_gradients, [weight, bias])
        mixed_matrix = torch.stack(
            [flatten_tensors(mixed(eye[i])) for i in range(self.arms - 1)]
        )  # [P_θ, P_φ]
        negated_hessian = -hessian
        meta_gradient = torch.linalg.solve(negated_hessian, outer_gradient) @ mixed_matrix
        return {
            "g": outer_gradient,
            "A": negated_hessian,
            "B": mixed_matrix,
            "meta_gradient": meta_gradient,
        }

    # ---- sampled quantities from one batch -------------------------------------------------------------------

    def sampled_pieces(
        self, generator: torch.Generator, *, max_weight: float | None = None, scale: bool = False
    ) -> dict[str, torch.Tensor]:
        actions = torch.multinomial(
            torch.softmax(self.behaviour_logits, 0), SAMPLES, replacement=True, generator=generator
        )
        old_log_prob = torch.log_softmax(self.behaviour_logits, 0)[actions]
        theta = self.theta_star.clone().requires_grad_(True)
        weight = self.weight.clone().requires_grad_(True)
        bias = self.bias.clone().requires_grad_(True)
        log_pi = self.log_policy(theta)
        weights = importance_weights(
            log_prob=log_pi[actions], old_log_prob=old_log_prob, max_weight=max_weight
        )
        # 1. g_p from centred primary advantages (one-step episodes: A_p = r_p − baseline).
        primary_advantages = standardised_advantages(self.primary[actions], scale=scale)
        surrogate = primary_surrogate(weights=weights, primary_advantages=primary_advantages)
        outer_gradient = torch.autograd.grad(surrogate, theta, retain_graph=True)[0]
        # 2. L(θ, φ) = mean w A_φ + τ H(π_θ), A_φ = r_φ(a) − V with a detached critic V.
        shaped = (self.primary + weight * self.helper + bias)[actions]
        critic = shaped.detach().mean()
        entropy = -(log_pi.exp() @ log_pi)
        inner = inner_surrogate(
            weights=weights,
            shaped_advantages=shaped - critic,
            entropy=entropy.expand(SAMPLES),
            entropy_coef=self.tau,
        )
        inner_gradients = gradient_with_graph(inner, [theta])
        matvec = negated_hessian_matvec(inner_gradients, [theta])
        mixed = hessian_phi_theta_vjp(inner_gradients, [weight, bias])
        result = implicit_gradient(
            outer_gradient=outer_gradient,
            matvec=matvec,
            mixed_vjp=mixed,
            solve=make_linear_solver("exact", damping=0.0),
        )
        exact_u = torch.linalg.solve(self.exact_pieces_cache["A"], self.exact_pieces_cache["g"])
        return {
            "g": outer_gradient,
            "A_u": matvec(exact_u),
            "uB": flatten_tensors(mixed(exact_u)),
            "meta_gradient": flatten_tensors(result.phi_gradients),
        }

    @property
    def exact_pieces_cache(self) -> dict[str, torch.Tensor]:
        if not hasattr(self, "_exact"):
            self._exact = self.exact_pieces()
        return self._exact


def _mean_and_standard_error(samples: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    stacked = torch.stack(list(samples))
    return stacked.mean(0), stacked.std(0) / len(samples) ** 0.5


@pytest.fixture(scope="module")
def repeats() -> tuple[SampledBandit, list[dict[str, torch.Tensor]]]:
    bandit = SampledBandit()
    generator = torch.Generator().manual_seed(2024)
    return bandit, [bandit.sampled_pieces(generator) for _ in range(REPEATS)]


@pytest.mark.parametrize("name", ["g", "A_u", "uB", "meta_gradient"])
def test_sampled_estimator_agrees_with_the_exact_value(
    repeats: tuple[SampledBandit, list[dict[str, torch.Tensor]]], name: str
) -> None:
    bandit, samples = repeats
    exact = bandit.exact_pieces_cache
    u = torch.linalg.solve(exact["A"], exact["g"])
    expected = {
        "g": exact["g"],
        "A_u": exact["A"] @ u,
        "uB": u @ exact["B"],
        "meta_gradient": exact["meta_gradient"],
    }[name]
    mean, standard_error = _mean_and_standard_error([sample[name] for sample in samples])
    assert bool((standard_error > 0).all())
    deviation = (mean - expected).abs()
    assert bool((deviation <= STANDARD_ERRORS * standard_error).all()), (
        name,
        mean,
        expected,
        standard_error,
    )
    # Each component is resolved (|exact| > 4 SE), so agreement in sign is a real check.
    assert bool((expected.abs() > STANDARD_ERRORS * standard_error).all()), (
        name,
        expected,
        standard_error,
    )
    assert torch.equal(torch.sign(mean), torch.sign(expected))


def test_scaled_primary_advantages_keep_the_direction_of_g(
    repeats: tuple[SampledBandit, list[dict[str, torch.Tensor]]],
) -> None:
    bandit, _ = repeats
    generator = torch.Generator().manual_seed(7)
    exact = bandit.exact_pieces_cache["g"]
    scaled = torch.stack(
        [bandit.sampled_pieces(generator, scale=True)["g"] for _ in range(3)]
    ).mean(0)
    cosine = float(scaled @ exact / (scaled.norm() * exact.norm()))
    assert cosine > 0.99


def test_truncated_importance_weights_cap_the_value_and_the_score() -> None:
    log_prob = torch.log(torch.tensor([0.5, 0.2, 0.9], dtype=DTYPE)).requires_grad_(True)
    old_log_prob = torch.log(torch.tensor([0.1, 0.4, 0.9], dtype=DTYPE))
    weights = importance_weights(log_prob=log_prob, old_log_prob=old_log_prob, max_weight=2.0)
    ratio = torch.tensor([5.0, 0.5, 1.0], dtype=DTYPE)
    torch.testing.assert_close(weights.detach(), ratio.clamp(max=2.0))
    (gradient,) = torch.autograd.grad(weights.sum(), log_prob, create_graph=True)
    # ∂w/∂log π = min(ρ, c): the truncated sample keeps its capped score (clamp would give 0).
    torch.testing.assert_close(gradient, ratio.clamp(max=2.0))
    (second,) = torch.autograd.grad(gradient.sum(), log_prob)
    torch.testing.assert_close(second, ratio.clamp(max=2.0))
    plain = importance_weights(log_prob=log_prob, old_log_prob=old_log_prob, max_weight=None)
    torch.testing.assert_close(plain.detach(), ratio)
    with pytest.raises(ValueError, match="max_weight"):
        importance_weights(log_prob=log_prob, old_log_prob=old_log_prob, max_weight=0.0)


def test_standardised_advantages_are_centred_scaled_and_detached() -> None:
    advantages = torch.tensor([[1.0, 2.0], [3.0, 6.0]], dtype=DTYPE, requires_grad=True)
    standardised = standardised_advantages(advantages)
    assert not standardised.requires_grad
    assert float(standardised.mean()) == pytest.approx(0.0, abs=1e-12)
    assert float(standardised.std(correction=0)) == pytest.approx(1.0, abs=1e-6)
    torch.testing.assert_close(
        standardised_advantages(advantages, scale=False), advantages.detach() - 3.0
    )


def test_inner_surrogate_adds_the_entropy_bonus() -> None:
    weights = torch.tensor([1.0, 2.0], dtype=DTYPE)
    advantages = torch.tensor([3.0, -1.0], dtype=DTYPE)
    entropy = torch.tensor([0.5, 0.7], dtype=DTYPE)
    assert float(inner_surrogate(weights=weights, shaped_advantages=advantages)) == pytest.approx(
        0.5
    )
    with_entropy = inner_surrogate(
        weights=weights, shaped_advantages=advantages, entropy=entropy, entropy_coef=0.1
    )
    assert float(with_entropy) == pytest.approx(0.5 + 0.1 * 0.6)
    with pytest.raises(ValueError, match="must match"):
        primary_surrogate(weights=weights, primary_advantages=advantages[:1])
