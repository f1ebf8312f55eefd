"""BiPaRS (Hu et al. 2020), MGL variant: the same z_φ(s, a) reward model as ours, one-step meta-gradient.

PPO trains on r_p + Σ_i z_φ,i(s, a) r_h,i, and φ ascends g_pᵀ B = ∇_φ (g_p · ∇_θ L(θ, φ)): the implicit
gradient g_pᵀ A⁻¹ B with A⁻¹ replaced by α I. Everything else, the reward model, the in-graph advantages,
the importance weights, the primary critic, is ``ImplicitShaping``'s own, so the comparison with the paper's
method isolates the outer estimator. ``BiparsConfig`` holds exactly the fields the two share, with the same
defaults, and ``implicit_config()`` fixes the rest: ``solver="identity"``, z only (no f_φ, no γ_φ).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from core.rl.transform import TransformContext
from core.shaping.learner import ImplicitShaping, ImplicitShapingConfig

_IMPLICIT_DEFAULTS = ImplicitShapingConfig()


@dataclass(frozen=True, kw_only=True)
class BiparsConfig:
    """BiPaRS-MGL (Hu et al. 2020): z_phi(s, a) helper weights learned by the one-step meta-gradient.

    Every field is ImplicitShapingConfig's field of the same name, with the same default and meaning.
    """

    outer_surrogate: Literal["ppo", "raw"] = _IMPLICIT_DEFAULTS.outer_surrogate
    """The inner objective differentiated: ppo (PPO's clipped surrogate on its scaled, per-minibatch standardised advantages, as the update really was) or raw (unclipped, unstandardised: the biased ablation)."""
    outer_gradient_batch: Literal["next", "same"] = _IMPLICIT_DEFAULTS.outer_gradient_batch
    """Where g_p is measured: next (the following batch, collected by the updated policy: unbiased) or same (the batch PPO just fitted, importance-weighted: biased)."""
    outer_learning_rate: float = _IMPLICIT_DEFAULTS.outer_learning_rate
    """Adam step size of the reward networks (the state-dependent part of z_phi)."""
    helper_weight_learning_rate: float = _IMPLICIT_DEFAULTS.helper_weight_learning_rate
    """Adam step size of each helper's weight z-bar (the number the verdict reads)."""
    helper_weight_momentum: float = _IMPLICIT_DEFAULTS.helper_weight_momentum
    """Adam's beta1 for z-bar (0.9 measured best, docs/helper_truth.md); 0 moves z-bar only on the current outer step's evidence, while with momentum it coasts for about ten steps after the evidence stops."""
    state_dependent_weights: bool = _IMPLICIT_DEFAULTS.state_dependent_weights
    """Let z_phi vary over states and actions around z-bar (z = z-bar + delta(s, a) - mean delta); off: one weight per helper, which keeps a helper that only rescales r_p exactly at its weight (docs/method.md)."""
    state_dependence_penalty: float = _IMPLICIT_DEFAULTS.state_dependence_penalty
    """lambda_delta: penalty lambda_delta mean (delta - mean delta)^2 on how far z strays from z-bar across states."""
    outer_max_grad_norm: float = _IMPLICIT_DEFAULTS.outer_max_grad_norm
    """Clip of the meta-gradient's global norm before the Adam step (0 disables)."""
    outer_steps: int = _IMPLICIT_DEFAULTS.outer_steps
    """Outer (phi) steps per outer update, each recomputing the mixed term at the new phi."""
    outer_every: int = _IMPLICIT_DEFAULTS.outer_every
    """Run the outer update every this many PPO iterations."""
    identity_alpha: float = _IMPLICIT_DEFAULTS.identity_alpha
    """Scale alpha of the identity solver u = alpha g_p."""
    max_importance_weight: float = _IMPLICIT_DEFAULTS.max_importance_weight
    """Truncation of pi_theta/pi_old where a batch is reused off-policy (outer_gradient_batch=same, outer_surrogate=raw)."""
    reward_hidden_sizes: tuple[int, ...] = _IMPLICIT_DEFAULTS.reward_hidden_sizes
    """Hidden widths of the z_phi and f_phi networks."""

    def implicit_config(self) -> ImplicitShapingConfig:
        """The paper's learner with the one-step outer estimator: the only difference from ``implicit``."""
        return ImplicitShapingConfig(
            mode="shaping",
            learn_helper_weights=True,
            learn_bonus=False,
            learn_gamma=False,
            solver="identity",
            **dataclasses.asdict(self),
        )

    def __post_init__(self) -> None:
        self.implicit_config()  # validates the shared fields with ImplicitShapingConfig's own checks


class BiparsShaping(ImplicitShaping):
    """``ImplicitShaping`` with ``solver="identity"``: φ ← φ + Adam(α g_pᵀ B)."""

    def __init__(self, context: TransformContext, config: BiparsConfig) -> None:
        super().__init__(context, config.implicit_config())
        self.bipars_config = config
