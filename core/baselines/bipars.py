"""BiPaRS (Hu et al. 2020), MGL variant: the same z_φ(s, a) reward model as ours, one-step meta-gradient.

PPO trains on r_p + Σ_i z_φ,i(s, a) r_h,i, and φ ascends g_pᵀ B = ∇_φ (g_p · ∇_θ L(θ, φ)): the implicit
gradient g_pᵀ A⁻¹ B with A⁻¹ replaced by α I. Everything else, the reward model, the in-graph advantages,
the importance weights, the primary critic, is ``ImplicitShaping``'s own, so the comparison with the paper's
method isolates the outer estimator. ``BiparsConfig`` holds exactly the fields the two share, with the same
defaults, and ``implicit_config()`` fixes the rest: ``solver="identity"``, z only (no f_φ, no γ_φ).
"""

from __future__ import annotations

from core.baselines.configs import BiparsConfig
from core.rl.transform import TransformContext
from core.shaping.learner import ImplicitShaping


class BiparsShaping(ImplicitShaping):
    """``ImplicitShaping`` with ``solver="identity"``: φ ← φ + Adam(α g_pᵀ B)."""

    def __init__(self, context: TransformContext, config: BiparsConfig) -> None:
        super().__init__(context, config.implicit_config())
        self.bipars_config = config
