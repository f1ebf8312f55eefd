"""The implicit learner's hyperparameters (Sec. 3 of the paper), apart from its torch code so that the CLI, the
API's catalog and the configs of runs can be read without importing torch."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

SolverChoice = Literal["fisher", "cg", "neumann", "identity"]


@dataclass(frozen=True, kw_only=True)
class ImplicitShapingConfig:
    """Bi-level reward learning with implicit gradients (the paper; docs/method.md).

    Defaults: the weights' step size and momentum come from a sweep over seeds (docs/helper_truth.md); one
    weight per helper (docs/method.md §7); CG budget and damping are TRPO's.
    """

    mode: Literal["shaping", "intrinsic", "intrinsic_only"] = "shaping"
    """shaping: r_p + z·r_h (+ f); intrinsic: r_p + f with no helpers (LIRPG's setting); intrinsic_only: f alone."""
    learn_helper_weights: bool = True
    """Learn z_phi, the weight of each helper (else z = 1)."""
    learn_bonus: bool = False
    """Learn the additive reward f_phi(s, a) (forced on in the intrinsic modes)."""
    learn_gamma: bool = False
    """Learn the inner discount gamma_phi = sigmoid(omega), initialised at the task gamma."""
    solver: SolverChoice = "fisher"
    """How u = A^-1 g_p is solved: fisher (CG on the KL Fisher, always PD), cg (CG on -H with a negative-curvature stop), neumann (series), identity (one-step meta-gradient)."""
    outer_surrogate: Literal["ppo", "raw"] = "ppo"
    """The inner objective differentiated: ppo (PPO's clipped surrogate on its scaled, per-minibatch standardised advantages, as the update really was) or raw (unclipped, unstandardised: the biased ablation)."""
    outer_gradient_batch: Literal["next", "same"] = "next"
    """Where g_p is measured: next (the following batch, collected by the updated policy: unbiased) or same (the batch PPO just fitted, importance-weighted: biased)."""
    outer_learning_rate: float = 3e-3
    """Adam step size of the reward networks (the state-dependent part of z_phi, f_phi, gamma_phi)."""
    helper_weight_learning_rate: float = 0.1
    """Adam step size of each helper's weight z-bar (the number the verdict reads)."""
    helper_weight_momentum: float = 0.9
    """Adam's beta1 for z-bar (0.9 measured best, docs/helper_truth.md); 0 moves z-bar only on the current outer step's evidence, while with momentum it coasts for about ten steps after the evidence stops."""
    state_dependent_weights: bool = False
    """Let z_phi vary over states and actions around z-bar (z = z-bar + delta(s, a) - mean delta); off: one weight per helper, which keeps a helper that only rescales r_p exactly at its weight (docs/method.md)."""
    state_dependence_penalty: float = 0.01
    """lambda_delta: penalty lambda_delta mean (delta - mean delta)^2 on how far z strays from z-bar across states."""
    outer_max_grad_norm: float = 1.0
    """Clip of the meta-gradient's global norm before the Adam step (0 disables)."""
    reward_normalisation: Literal["shaped", "primary"] = "shaped"
    """What PPO's reward scale is measured on: shaped (the running std of r_phi's discounted return, as PPO does for any reward) or primary (r_p's alone, so z also sets the size of the shaped reward; an ablation)."""
    outer_steps: int = 1
    """Outer (phi) steps per outer update, each recomputing the mixed term at the new phi."""
    outer_every: int = 1
    """Run the outer update every this many PPO iterations."""
    cg_iterations: int = 10
    """Conjugate-gradient iterations (fisher and cg solvers)."""
    cg_damping: float = 0.1
    """Damping delta added to A (fisher, cg, neumann)."""
    fisher_eta: float = 1.0
    """KL-proximal step eta of the Fisher operator A = F/eta."""
    neumann_alpha: float = 1e-3
    """Step alpha of the Neumann series u = alpha sum_j (I - alpha A)^j g_p."""
    neumann_terms: int = 5
    """K, the Neumann series' order (BARFI uses 5)."""
    identity_alpha: float = 1.0
    """Scale alpha of the identity solver u = alpha g_p."""
    max_importance_weight: float = 2.0
    """Truncation of pi_theta/pi_old where a batch is reused off-policy (outer_gradient_batch=same, outer_surrogate=raw)."""
    gamma_penalty: float = 1e-3
    """lambda_gamma: penalty lambda_gamma (gamma_phi - gamma)^2 on the learned discount's distance from the task's."""
    bonus_bound: float = 1.0
    """f_phi = c tanh(g / c) with c = bonus_bound x the running mean of |r_p| per step."""
    bonus_penalty: float = 1e-2
    """lambda_f: penalty lambda_f mean (f_phi / c)^2 on the learned reward's size."""
    reward_hidden_sizes: tuple[int, ...] = (64, 64)
    """Hidden widths of the z_phi and f_phi networks."""

    def __post_init__(self) -> None:
        for name in (
            "outer_learning_rate",
            "helper_weight_learning_rate",
            "outer_steps",
            "outer_every",
            "cg_iterations",
            "fisher_eta",
            "neumann_terms",
            "identity_alpha",
            "max_importance_weight",
            "bonus_bound",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(
                    f"ImplicitShapingConfig.{name} must be > 0, got {getattr(self, name)}"
                )
        for name in (
            "cg_damping",
            "outer_max_grad_norm",
            "gamma_penalty",
            "bonus_penalty",
            "state_dependence_penalty",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.helper_weight_momentum < 1:
            raise ValueError(
                f"helper_weight_momentum must be in [0, 1), got {self.helper_weight_momentum}"
            )
        if self.mode == "shaping" and not (
            self.learn_helper_weights or self.learn_bonus or self.learn_gamma
        ):
            raise ValueError(
                "mode 'shaping' with nothing learned: enable learn_helper_weights, learn_bonus or learn_gamma"
            )
