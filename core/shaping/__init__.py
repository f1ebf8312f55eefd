"""Reward shaping by bi-level implicit gradients: the math of docs/method.md, as pure functions.

Modules:
    ``core.shaping.reward_model``: the learned reward r_φ of Eq. (4) and the regulariser of Eq. (5).
    ``core.shaping.implicit``: solver-agnostic implicit meta-gradient (Eq. (3), (7)), linear solvers,
        Hessian- and Fisher-vector products.
    ``core.shaping.estimators``: the sampled RL estimators of g_p, L(θ, φ) and uᵀB from one batch.

This package module imports nothing, so ``import core.shaping`` stays cheap; import the submodules.

Glossary (paper symbol -> code name):

=====================  =========================  ==================================================
paper                  code                       meaning
=====================  =========================  ==================================================
θ                      ``theta``                  policy parameters (a list of tensors)
φ                      ``phi``                    reward-model parameters (a list of tensors)
r_p                    ``primary_reward``         the task's own reward, ``[B]``
r_h                    ``helper_reward(s)``       user-specified helper rewards, ``[B, K]``
z_φ(s, a)              ``helper_weight(s)``       learned per-helper weight, ``[B, K]``, 1 at init
f_φ(s, a)              ``bonus_reward``           learned additive reward, ``[B]``, 0 at init
γ_φ                    ``learned_gamma``          learned discount σ(ω) of the inner problem
r_φ                    ``shaped_reward``          r_p + Σ_i z_φ,i r_h,i + f_φ (Eq. (4))
J_p                    ``primary objective``      outer objective: primary return, task γ
L(θ, φ)                ``inner_surrogate``        inner objective PPO maximises on r_φ, γ_φ
g_p = ∇_θ J_p          ``outer_gradient``         flat ``[P]``
H_θ = ∇²_θ L           ``hessian_theta``          inner Hessian; A = −H_θ (+ δI) for a maximisation
H_φθ = ∇_φ ∇_θ L       ``hessian_phi_theta``      mixed second derivative, called B in docs/method.md
u = A⁻¹ g_p            ``solution`` / ``u``       the linear-solve result
λ_γ, λ_f               ``gamma_penalty``,         regulariser weights of Eq. (5)
                       ``bonus_penalty``
=====================  =========================  ==================================================

Sign convention (docs/method.md §2, used everywhere here): both levels are maximisations,
θ*(φ) = argmax_θ L(θ, φ) and φ* = argmax_φ J_p(θ*(φ)). Then dθ*/dφ = A⁻¹B with A = −H_θ and
dJ_p/dφ = g_pᵀ A⁻¹ B, which is Eq. (7)'s −g H_θ⁻¹ H_φ written with a positive-definite A. Every returned
meta-gradient is an *ascent* direction: give a torch optimiser ``-grad`` or ``maximize=True``.
"""
