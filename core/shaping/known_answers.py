"""A bandit on which the true value of a helper is known exactly: the ground truth of the meta-gradient's tests.

One PPO-style inner step on a K-armed softmax bandit with Bernoulli primary rewards: a batch of N arms
a_i ~ π_θ₀ with r_p,i ∈ {0, 1} (success probability p(a_i)), shaped rewards r_φ,i = r_p,i + z r_h,i
standardised over the batch (Bessel std, ε = 1e-8, as PPO's update does), and

    θ'(z) = θ₀ + η ∇_θ mean_i min(ρ_i Â_i, clip(ρ_i) Â_i) |_θ₀ = θ₀ + η/N Σ_i Â_i(z) (e_{a_i} − π_θ₀)

The primary objective after the step is J(θ') = π_θ'ᵀ p. Its expectation over the batch, E[J](z), is a finite
sum over every batch (K^N arm tuples times 2^N reward tuples, times 2^N sign tuples for a noise helper), so
dE[J]/dz at any z is exact (``exact_derivative``): this is what a helper is worth to the update PPO really
makes. The primary reward is noisy on purpose: only then can a helper carry information r_p lacks, and only
then can flipping a helper be worth something. ``sampled_derivative``
is the learner's estimator on one drawn batch, built from the library's own pieces (``core.shaping.estimators``
and ``core.shaping.implicit``), so tests can check that it agrees with the truth in expectation and sign.
(The inner step is the first minibatch step of PPO, at ρ = 1, so the one-step meta-gradient, the identity
solver with α = η, is exact for it; B is evaluated at θ₀.)
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Literal

import torch

from core.shaping import estimators, implicit

DTYPE = torch.float64


@dataclass(frozen=True)
class BanditHelper:
    """A helper reward on the bandit: a fixed value per arm, a multiple of the sampled r_p, or iid ±1 noise."""

    name: str
    kind: Literal["arm", "primary", "noise"]
    arm_values: tuple[float, ...] = ()
    """r_h(a) per arm (kind ``arm``)."""
    primary_coefficient: float = 0.0
    """r_h,i = c r_p,i (kind ``primary``): a rescaling of the primary reward, sample by sample."""

    def values(
        self, arms: torch.Tensor, primary: torch.Tensor, signs: torch.Tensor
    ) -> torch.Tensor:
        """r_h for sampled arms, their primary rewards and ±1 signs (all the same shape)."""
        if self.kind == "arm":
            return torch.tensor(self.arm_values, dtype=DTYPE)[arms]
        if self.kind == "primary":
            return self.primary_coefficient * primary
        return signs


class StandardisedBandit:
    """K arms with success probabilities ``success`` and behaviour logits ``logits``; N samples; step size η."""

    def __init__(
        self,
        *,
        success: tuple[float, ...] = (0.8, 0.5, 0.2),
        logits: tuple[float, ...] = (0.0, 0.3, 0.6),
        batch_size: int = 5,
        step_size: float = 1.0,
        clip_coef: float = 0.2,
    ) -> None:
        if len(success) != len(logits):
            raise ValueError("one success probability and one logit per arm")
        self.success = torch.tensor(success, dtype=DTYPE)
        self.logits = torch.tensor(logits, dtype=DTYPE)
        self.arms = len(success)
        self.batch_size = batch_size
        self.step_size = step_size
        self.clip_coef = clip_coef

    def helpers(self) -> dict[str, BanditHelper]:
        """The four helpers of known value, each of the size of r_p's range (1):

        rescale (r_h = r_p): a positive rescaling, worthless; noise (iid ±1): worse than worthless, it fades;
        negative_rescale (r_h = −0.5 r_p): still a positive rescaling at z = 1, worthless; wrong_action (r_h = 0.3
        on the worst arm, −0.4 on the best): harmful, and its negation is a noise-free hint, so it flips. The
        values avoid ties between shaped rewards of different arms at the z the tests use: a batch whose shaped
        rewards tie exactly has std 0, and PPO's ε = 1e-8 then makes the derivative of the step ~1e8.
        """
        worst, best = int(self.success.argmin()), int(self.success.argmax())
        wrong = tuple(
            0.3 if arm == worst else -0.4 if arm == best else 0.0 for arm in range(self.arms)
        )
        return {
            "rescale": BanditHelper("rescale", "primary", primary_coefficient=1.0),
            "noise": BanditHelper("noise", "noise"),
            "negative_rescale": BanditHelper(
                "negative_rescale", "primary", primary_coefficient=-0.5
            ),
            "wrong_action": BanditHelper("wrong_action", "arm", arm_values=wrong),
        }

    # -- exact ---------------------------------------------------------------------------------------------------

    def _all_batches(
        self, helper: BanditHelper
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every batch: arms, primary rewards and helper values ``[M, N]``, and probabilities ``[M]``."""
        n = self.batch_size
        policy = torch.softmax(self.logits, 0)
        arms = torch.tensor(list(itertools.product(range(self.arms), repeat=n)), dtype=torch.long)
        outcomes = torch.tensor(list(itertools.product((0.0, 1.0), repeat=n)), dtype=DTYPE)
        signs = torch.tensor(
            list(itertools.product((-1.0, 1.0), repeat=n))
            if helper.kind == "noise"
            else [[1.0] * n],
            dtype=DTYPE,
        )
        # The product of the three sets of tuples, as aligned [M, N] tensors.
        a, o, s = (
            arms[:, None, None].expand(-1, len(outcomes), len(signs), n).reshape(-1, n),
            outcomes[None, :, None].expand(len(arms), -1, len(signs), n).reshape(-1, n),
            signs[None, None].expand(len(arms), len(outcomes), -1, n).reshape(-1, n),
        )
        success = self.success[a]
        probability = (policy[a] * torch.where(o > 0, success, 1.0 - success)).prod(1) / len(signs)
        return a, o, helper.values(a, o, s), probability

    def expected_return(self, helper: BanditHelper, weight: torch.Tensor) -> torch.Tensor:
        """E over batches of J(θ'(z)) at z = ``weight`` (a 0-d tensor; differentiable)."""
        arms, primary, values, probability = self._all_batches(helper)
        policy = torch.softmax(self.logits, 0)
        shaped = primary + weight * values
        advantages = (shaped - shaped.mean(1, keepdim=True)) / (shaped.std(1, keepdim=True) + 1e-8)
        scores = (
            torch.nn.functional.one_hot(arms, self.arms).to(DTYPE) - policy
        )  # ∇_θ log π(a) at θ₀
        theta = self.logits + self.step_size * (advantages.unsqueeze(-1) * scores).mean(1)
        returns = torch.softmax(theta, -1) @ self.success
        return probability @ returns

    def exact_derivative(self, helper: BanditHelper, weight: float) -> float:
        """dE[J(θ'(z))]/dz at z = ``weight``, exactly (by autograd through the enumeration)."""
        z = torch.tensor(weight, dtype=DTYPE, requires_grad=True)
        (derivative,) = torch.autograd.grad(self.expected_return(helper, z), z)
        return float(derivative)

    # -- sampled -------------------------------------------------------------------------------------------------

    def sampled_derivative(
        self,
        helper: BanditHelper,
        weight: float,
        *,
        generator: torch.Generator,
        outer_batch: Literal["next", "same"] = "next",
        surrogate: Literal["ppo", "raw"] = "ppo",
        outer_samples: int = 64,
    ) -> float:
        """One draw of the learner's estimate η g_pᵀ B of dJ/dz, from one inner batch.

        ``outer_batch="next"`` measures g_p on ``outer_samples`` fresh arms drawn from π_θ' (what the learner
        does); ``"same"`` on the inner batch itself at θ', importance-weighted (Remark 1's reuse).
        ``surrogate="raw"`` differentiates the raw surrogate mean ρ r_φ instead of PPO's standardised one.
        g_p uses leave-one-out baselines, which keep it unbiased for any batch size.
        """
        policy = torch.softmax(self.logits, 0)
        arms = torch.multinomial(policy, self.batch_size, replacement=True, generator=generator)
        primary = self._draw_rewards(arms, generator)
        signs = torch.randint(0, 2, (self.batch_size,), generator=generator).to(DTYPE) * 2 - 1
        values = helper.values(arms, primary, signs)
        theta = self.logits.clone().requires_grad_(True)
        z = torch.tensor(weight, dtype=DTYPE, requires_grad=True)
        old_log_prob = torch.log_softmax(self.logits, 0)[arms]
        log_prob = torch.log_softmax(theta, 0)[arms]
        shaped = primary + z * values
        if surrogate == "ppo":
            advantages = estimators.minibatch_standardised(
                shaped, order=torch.arange(self.batch_size), minibatch_size=self.batch_size
            )
            inner = estimators.clipped_inner_surrogate(
                log_prob=log_prob,
                old_log_prob=old_log_prob,
                advantages=advantages,
                clip_coef=self.clip_coef,
            )
        else:
            weights = estimators.importance_weights(
                log_prob=log_prob, old_log_prob=old_log_prob, max_weight=None
            )
            inner = estimators.inner_surrogate(weights=weights, shaped_advantages=shaped)
        inner_gradients = implicit.gradient_with_graph(inner, [theta])
        # The update the batch produced: θ' = θ₀ + η ∇_θ L (the real standardised step, whichever surrogate
        # the estimator differentiates).
        step_advantages = (shaped - shaped.mean()) / (shaped.std() + 1e-8)
        scores = torch.nn.functional.one_hot(arms, self.arms).to(DTYPE) - policy
        updated = (
            self.logits + self.step_size * (step_advantages.detach().unsqueeze(-1) * scores).mean(0)
        ).requires_grad_(True)
        if outer_batch == "next":
            outer_arms = torch.multinomial(
                torch.softmax(updated.detach(), 0),
                outer_samples,
                replacement=True,
                generator=generator,
            )
            outer_weights = torch.ones(outer_samples, dtype=DTYPE)
            rewards = self._draw_rewards(outer_arms, generator)
        else:
            outer_arms, rewards = arms, primary
            outer_weights = torch.exp(
                torch.log_softmax(updated.detach(), 0)[arms] - old_log_prob
            ).detach()
        count = rewards.shape[0]
        baselines = (rewards.sum() - rewards) / (count - 1)
        outer_log_prob = torch.log_softmax(updated, 0)[outer_arms]
        (g_p,) = torch.autograd.grad(
            (outer_weights * (rewards - baselines) * outer_log_prob).mean(), updated
        )
        result = implicit.implicit_gradient(
            outer_gradient=g_p,
            matvec=lambda vector: vector,
            mixed_vjp=implicit.hessian_phi_theta_vjp(inner_gradients, [z]),
            solve=implicit.make_linear_solver("identity", identity_alpha=self.step_size),
            compare_with_identity=False,
        )
        return float(result.phi_gradients[0])

    def _draw_rewards(self, arms: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """Bernoulli primary rewards r_p ∈ {0, 1} of sampled arms."""
        return (torch.rand(arms.shape, generator=generator, dtype=DTYPE) < self.success[arms]).to(
            DTYPE
        )
