"""The baselines' hyperparameters, one frozen dataclass per method, apart from their torch code so that the CLI,
the API's catalog and the configs of runs can be read without importing torch."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from core.shaping.config import ImplicitShapingConfig


@dataclass(frozen=True, kw_only=True)
class DPBAConfig:
    """Dynamic potential-based advice (Harutyunyan et al. 2015): a potential Φ(s, a) learned by TD on −r_h."""

    potential_learning_rate: float = 1e-3
    """Adam step size of the potential network Phi(s, a)."""
    potential_steps: int = 32
    """Full-batch semi-gradient TD (SARSA) steps on Phi per batch; targets are recomputed at every step."""
    potential_hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden widths of the tanh MLP Phi(s, a) on [normalised obs, action features]."""

    def __post_init__(self) -> None:
        for name in ("potential_learning_rate", "potential_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"DPBAConfig.{name} must be > 0, got {getattr(self, name)}")


LirpgVariant = Literal["mixed", "intrinsic_only"]


@dataclass(frozen=True, kw_only=True)
class LirpgConfig:
    """LIRPG (Zheng et al. 2018): intrinsic reward tanh(MLP(s, a)) learned through a look-ahead policy step."""

    lirpg_variant: LirpgVariant = "mixed"
    """mixed: PPO trains on r_p + lambda f (LIRPG); intrinsic_only: on lambda f alone (LIRPG_In)."""
    intrinsic_coef: float = 1.0
    """lambda, the weight of f = tanh(MLP(s, a)) in the training reward (the reference's r_in_coef = 1)."""
    intrinsic_learning_rate: float = 1e-4
    """beta, Adam step size of the intrinsic-reward parameters eta (the reference's lr_beta)."""
    lookahead_learning_rate: float = 3e-4
    """alpha of the look-ahead step theta' = theta - alpha grad_theta L_mix (the reference uses PPO's rate)."""
    lookahead_clip_coef: float = 0.2
    """Surrogate clipping epsilon of L_mix and L_ex (PPO's clip_coef, which the transform does not see)."""
    intrinsic_hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden widths of the tanh MLP of the intrinsic reward f_eta(s, a)."""

    def __post_init__(self) -> None:
        if self.lirpg_variant not in ("mixed", "intrinsic_only"):
            raise ValueError(
                f"lirpg_variant must be 'mixed' or 'intrinsic_only', got {self.lirpg_variant!r}"
            )
        for name in (
            "intrinsic_coef",
            "intrinsic_learning_rate",
            "lookahead_learning_rate",
            "lookahead_clip_coef",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"LirpgConfig.{name} must be > 0, got {getattr(self, name)}")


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
