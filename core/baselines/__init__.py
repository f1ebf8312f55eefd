"""The literature's baselines, each a small reward transform on the shared PPO loop (docs/method.md §10).

Modules:
    ``core.baselines.potentials``: F = γ Φ(next) − Φ(now), the potential-based shaping both DPBA and PBRS use.
    ``core.baselines.dpba``: DPBA (Harutyunyan et al. 2015), Φ(s, a) learned by SARSA on −r_h.
    ``core.baselines.pbrs``: dynamic PBRS (Devlin & Kudenko 2012), the arrival potential Φ(s_t, t) = r_h,t−1.
    ``core.baselines.bipars``: BiPaRS-MGL (Hu et al. 2020), ``ImplicitShaping`` with the identity solver.
    ``core.baselines.lirpg``: LIRPG (Zheng et al. 2018), intrinsic f_η through a differentiable look-ahead step.

``ppo`` and ``naive`` live in ``core.rl.transform``. Every method is registered in ``core.methods``.
"""
