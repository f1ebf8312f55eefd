"""Solver-agnostic implicit meta-gradient of a bi-level maximisation (paper Eq. (3), (7); docs/method.md §2, §5).

Everything here is a pure function over lists of parameter tensors and flat vectors: the curvature enters only
through a ``matvec`` (v ↦ A v), the mixed term only through a ``mixed_vjp`` (u ↦ uᵀB), so the same
``implicit_gradient`` serves closed-form tests, the bandit and the PPO learner.

Conventions (checked by tests/core/test_implicit_gradient.py):
    θ*(φ) = argmax_θ L(θ, φ),  A = −∇²_θ L (+ δI),  B = ∇_φ ∇_θ L,  dθ*/dφ = A⁻¹ B,
    dJ/dφ = g_pᵀ A⁻¹ B + ∂J/∂φ   with g_p = ∇_θ J at θ*.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Literal, NamedTuple, Protocol

import torch

Matvec = Callable[[torch.Tensor], torch.Tensor]
"""v ↦ A v on flat ``[P]`` vectors."""

MixedVjp = Callable[[torch.Tensor], list[torch.Tensor]]
"""u ↦ uᵀB = ∇_φ (u · ∇_θ L), one tensor per φ parameter."""

SolverName = Literal["exact", "cg", "neumann", "identity"]

DEFAULT_CG_ITERATIONS = 10
"""TRPO's conjugate-gradient budget (Schulman et al. 2015; SB3's TRPO uses 15)."""
DEFAULT_DAMPING = 0.1
"""TRPO's cg_damping, on a curvature of order 1 (docs/method.md §10: −H eigenvalues measured in [−2.7, 3.9])."""
DEFAULT_TOLERANCE = 1e-10
"""Relative residual ‖r‖/‖b‖ at which CG stops early; small so the iteration budget normally decides."""
DEFAULT_NEUMANN_ALPHA = 1e-3
"""BARFI's step size. With K = 5 this is ≈ 6α·b, i.e. the identity direction (docs/method.md §10)."""
DEFAULT_NEUMANN_TERMS = 5
"""BARFI's K: u = α Σ_{j=0..K} (I − αA)^j b uses K + 1 terms."""
DEFAULT_IDENTITY_ALPHA = 1.0
"""Scale of the one-step meta-gradient u = α b; with Adam on φ only its size relative to the regulariser matters."""
DEFAULT_FISHER_ETA = 1.0
"""KL-proximal step size η of the Fisher operator F/η."""


class LinearSolve(NamedTuple):
    """Approximate solution of (A + δI) u = b and how it was obtained."""

    solution: torch.Tensor
    """u, flat ``[P]``, detached."""
    residual_norm: float
    """‖b − (A + δI) u‖ (nan where the solver never touches A, i.e. ``identity_solve``)."""
    iterations: int
    """CG updates applied, Neumann terms after the first, the dimension for ``exact_solve``, 0 for identity."""
    negative_curvature: bool
    """A direction p with pᵀ(A + δI)p ≤ 0 was met: A is not positive definite there (the inner point is a saddle)."""


class LinearSolver(Protocol):
    """A solver with its hyperparameters bound: ``solve(matvec, b) -> LinearSolve``."""

    def __call__(self, matvec: Matvec, b: torch.Tensor, /) -> LinearSolve: ...


class ImplicitGradient(NamedTuple):
    """Result of ``implicit_gradient``."""

    phi_gradients: list[torch.Tensor]
    """dJ/dφ, one tensor per φ parameter, an ASCENT direction (J is maximised)."""
    solve: LinearSolve
    """The linear solve for u = A⁻¹ g_p."""
    stats: dict[str, float]
    """Plain keys (the caller maps them to its metric names), all finite: u_norm, iterations,
    negative_curvature (0/1), meta_gradient_norm, outer_gradient_norm; residual_norm and relative_residual
    unless the solver computed none (identity); cosine_to_identity when requested."""


# ---------------------------------------------------------------------------------------------------------------
# Flat-vector utilities
# ---------------------------------------------------------------------------------------------------------------


def flatten_tensors(tensors: Sequence[torch.Tensor]) -> torch.Tensor:
    """Concatenate tensors into one flat ``[P]`` vector (keeps the graph)."""
    if len(tensors) == 0:
        raise ValueError("flatten_tensors needs at least one tensor")
    return torch.cat([tensor.reshape(-1) for tensor in tensors])


def unflatten_vector(vector: torch.Tensor, like: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    """Split a flat ``[P]`` vector into tensors shaped as ``like`` (the inverse of ``flatten_tensors``)."""
    sizes = [tensor.numel() for tensor in like]
    if vector.dim() != 1 or vector.numel() != sum(sizes):
        raise ValueError(
            f"vector of shape {tuple(vector.shape)} does not match {sum(sizes)} parameters "
            f"in shapes {[tuple(tensor.shape) for tensor in like]}"
        )
    return [
        piece.view_as(tensor)
        for piece, tensor in zip(torch.split(vector, sizes), like, strict=True)
    ]


def gradient_with_graph(
    objective: torch.Tensor, params: Sequence[torch.Tensor]
) -> list[torch.Tensor]:
    """∇_params objective with ``create_graph=True``, so it can be differentiated again (zeros where unused).

    Build it once per outer step and reuse it for every Hessian-vector product and the mixed term: rebuilding
    the first-order graph per product costs about 1.6x (stack-notes.md).
    """
    if objective.dim() != 0:
        raise ValueError(f"objective must be a scalar, got shape {tuple(objective.shape)}")
    return list(
        torch.autograd.grad(
            objective, list(params), create_graph=True, allow_unused=True, materialize_grads=True
        )
    )


def _vector_jacobian(
    gradients: Sequence[torch.Tensor], params: Sequence[torch.Tensor], vector: torch.Tensor
) -> list[torch.Tensor]:
    """∇_params (vector · gradients), detached, zeros where a parameter does not enter."""
    pieces = unflatten_vector(vector.detach().to(gradients[0].dtype), gradients)
    dot = sum((gradient * piece).sum() for gradient, piece in zip(gradients, pieces, strict=True))
    assert isinstance(dot, torch.Tensor)
    if not dot.requires_grad:
        # No gradient carries a graph (e.g. L is linear in θ): the second derivative is exactly zero.
        return [torch.zeros_like(param) for param in params]
    return list(
        torch.autograd.grad(
            dot, list(params), retain_graph=True, allow_unused=True, materialize_grads=True
        )
    )


# ---------------------------------------------------------------------------------------------------------------
# Curvature operators
# ---------------------------------------------------------------------------------------------------------------


def hessian_vector_product(
    gradients: Sequence[torch.Tensor], params: Sequence[torch.Tensor], vector: torch.Tensor
) -> torch.Tensor:
    """H v = ∇_θ (∇_θ L · v) by double backward; ``gradients`` = ``gradient_with_graph(L, params)``.

    Args:
        gradients: ∇_θ L built with ``create_graph=True``, one tensor per parameter.
        params: θ, the tensors ``gradients`` was taken with respect to.
        vector: v, flat ``[P]``.

    Returns:
        H v, flat ``[P]``, detached (the graph of ``gradients`` is retained for further products).
    """
    return flatten_tensors(_vector_jacobian(gradients, params, vector)).detach()


def hessian_matvec(gradients: Sequence[torch.Tensor], params: Sequence[torch.Tensor]) -> Matvec:
    """v ↦ H_θ v (``hessian_theta``); pass it as A only to check signs, A for a maximisation is −H_θ."""
    return functools.partial(hessian_vector_product, gradients, params)


def negated_hessian_matvec(
    gradients: Sequence[torch.Tensor], params: Sequence[torch.Tensor]
) -> Matvec:
    """v ↦ −H_θ v: the operator A of docs/method.md §2 (positive definite near a maximum of L)."""

    def matvec(vector: torch.Tensor) -> torch.Tensor:
        return -hessian_vector_product(gradients, params, vector)

    return matvec


def fisher_matvec(
    mean_kl: torch.Tensor | Callable[[], torch.Tensor],
    params: Sequence[torch.Tensor],
    *,
    eta: float = DEFAULT_FISHER_ETA,
    damping: float = 0.0,
) -> Matvec:
    """v ↦ (F/η + δI) v with F v = ∇²_θ KL(π_fixed ‖ π_θ) v at θ = current (TRPO's Fisher-vector product).

    A = F/η is the curvature of the KL-proximal inner step argmax_θ L − KL/η (docs/method.md §5, solver
    ``fisher``): positive semi-definite whatever the surrogate's curvature, so CG on it is safe.

    Args:
        mean_kl: the mean over the batch of KL(π_fixed(·|s_t) ‖ π_θ(·|s_t)), with a graph to ``params``, or a
            callable returning it (called once). π_fixed must be the CURRENT policy detached
            (e.g. ``Categorical(logits=logits.detach())``): the Hessian of the KL equals the Fisher matrix only
            where the two policies coincide; with π_fixed = π_old after the PPO epochs it is not even PSD.
        params: θ.
        eta: η; u = A⁻¹ g scales with η, so η trades off against the outer learning rate.
        damping: δ added here; leave 0 when the solver adds its own damping (the solvers do), or it counts twice.

    Returns:
        The matvec on flat ``[P]`` vectors. It keeps the KL graph alive until it is dropped.
    """
    kl = mean_kl() if callable(mean_kl) else mean_kl
    kl_gradients = gradient_with_graph(kl, params)

    def matvec(vector: torch.Tensor) -> torch.Tensor:
        product = hessian_vector_product(kl_gradients, params, vector) / eta
        return product + damping * vector if damping else product

    return matvec


def hessian_phi_theta_vjp(
    inner_gradients: Sequence[torch.Tensor], phi: Sequence[torch.Tensor]
) -> MixedVjp:
    """u ↦ uᵀ H_φθ = ∇_φ (u · ∇_θ L) by double backward (B of docs/method.md §2, H_φ of Eq. (7)).

    Args:
        inner_gradients: ∇_θ L from ``gradient_with_graph(L, theta)``; L must have its graph to φ (in-graph GAE).
        phi: the reward-model parameters.

    Returns:
        A callable from flat ``[P_θ]`` u to one detached tensor per φ parameter (zeros where one does not enter).
    """

    def mixed_vjp(u: torch.Tensor) -> list[torch.Tensor]:
        return [piece.detach() for piece in _vector_jacobian(inner_gradients, phi, u)]

    return mixed_vjp


def materialise_matrix(
    matvec: Matvec, dim: int, *, dtype: torch.dtype, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """The dense ``[P, P]`` matrix of a matvec, column by column (P products: tests and diagnostics only)."""
    eye = torch.eye(dim, dtype=dtype, device=device)
    return torch.stack([matvec(eye[:, column]) for column in range(dim)], dim=1)


# ---------------------------------------------------------------------------------------------------------------
# Linear solvers for (A + δI) u = b
# ---------------------------------------------------------------------------------------------------------------


def exact_solve(matvec: Matvec, b: torch.Tensor, *, damping: float = 0.0) -> LinearSolve:
    """u = (A + δI)⁻¹ b by a dense solve of the materialised matrix (tiny problems and tests only).

    ``negative_curvature`` reports whether the symmetric part of A + δI has an eigenvalue ≤ 0.
    """
    b = b.detach()
    dim = b.numel()
    matrix = materialise_matrix(matvec, dim, dtype=b.dtype, device=b.device)
    matrix = matrix + damping * torch.eye(dim, dtype=b.dtype, device=b.device)
    solution = torch.linalg.solve(matrix, b)
    smallest_eigenvalue = torch.linalg.eigvalsh(0.5 * (matrix + matrix.T))[0]
    return LinearSolve(
        solution=solution,
        residual_norm=float(torch.linalg.vector_norm(b - matrix @ solution)),
        iterations=dim,
        negative_curvature=bool(smallest_eigenvalue <= 0),
    )


def conjugate_gradient(
    matvec: Matvec,
    b: torch.Tensor,
    *,
    iterations: int = DEFAULT_CG_ITERATIONS,
    damping: float = DEFAULT_DAMPING,
    tolerance: float = DEFAULT_TOLERANCE,
) -> LinearSolve:
    """Truncated conjugate gradient for (A + δI) u = b from u₀ = 0, with the Steihaug negative-curvature stop.

    αₖ = rₖᵀrₖ / pₖᵀ(A + δI)pₖ,  uₖ₊₁ = uₖ + αₖpₖ,  rₖ₊₁ = rₖ − αₖ(A + δI)pₖ,  pₖ₊₁ = rₖ₊₁ + (rₖ₊₁ᵀrₖ₊₁ / rₖᵀrₖ) pₖ

    If pₖᵀ(A + δI)pₖ ≤ 0 (A indefinite, as the PPO surrogate is after its epochs), CG stops and returns the
    current iterate uₖ, or b itself when that happens at k = 0 (the identity direction with α = 1; Steihaug would
    step to a trust-region boundary, we have none), and flags ``negative_curvature``. Exact in ``dim`` iterations
    for a positive-definite A in exact arithmetic.

    Args:
        matvec: v ↦ A v on flat ``[P]`` vectors (A symmetric).
        b: the right-hand side, flat ``[P]`` (g_p for the implicit gradient).
        iterations: the most CG updates to apply (one matvec each).
        damping: δ ≥ 0 added to A.
        tolerance: stop once ‖rₖ‖ ≤ tolerance · ‖b‖.

    Returns:
        ``LinearSolve``; ``iterations`` counts the updates applied to u, ``residual_norm`` is the recursive
        residual ‖rₖ‖ (equal to ‖b − (A + δI)uₖ‖ up to rounding).
    """
    if iterations < 1:
        raise ValueError(f"conjugate_gradient needs iterations >= 1, got {iterations}")
    if damping < 0:
        raise ValueError(f"damping must be >= 0, got {damping}")
    b = b.detach()
    solution = torch.zeros_like(b)
    residual = b.clone()
    direction = b.clone()
    residual_sq = float(residual @ residual)
    stop_at = (tolerance * math.sqrt(residual_sq)) ** 2
    if residual_sq == 0.0:
        return LinearSolve(
            solution=solution, residual_norm=0.0, iterations=0, negative_curvature=False
        )
    for step in range(iterations):
        product = matvec(direction).detach() + damping * direction
        curvature = float(direction @ product)
        if curvature <= 0.0:
            # Steihaug: the quadratic model has no minimiser along p; keep what we had.
            if step == 0:
                solution = b.clone()
                residual_norm = float(
                    torch.linalg.vector_norm(b - matvec(b).detach() - damping * b)
                )
            else:
                residual_norm = math.sqrt(residual_sq)
            return LinearSolve(
                solution=solution,
                residual_norm=residual_norm,
                iterations=step,
                negative_curvature=True,
            )
        step_size = residual_sq / curvature
        solution = solution + step_size * direction
        residual = residual - step_size * product
        new_residual_sq = float(residual @ residual)
        if new_residual_sq <= stop_at:
            return LinearSolve(
                solution=solution,
                residual_norm=math.sqrt(new_residual_sq),
                iterations=step + 1,
                negative_curvature=False,
            )
        direction = residual + (new_residual_sq / residual_sq) * direction
        residual_sq = new_residual_sq
    return LinearSolve(
        solution=solution,
        residual_norm=math.sqrt(residual_sq),
        iterations=iterations,
        negative_curvature=False,
    )


def neumann_series(
    matvec: Matvec,
    b: torch.Tensor,
    *,
    alpha: float = DEFAULT_NEUMANN_ALPHA,
    terms: int = DEFAULT_NEUMANN_TERMS,
    damping: float = 0.0,
) -> LinearSolve:
    """u = α Σ_{j=0..K} (I − α(A + δI))^j b, the truncated Neumann series of (A + δI)⁻¹ b (Lorraine et al. 2020).

    Converges to (A + δI)⁻¹ b as K → ∞ only when 0 < α λ < 2 for every eigenvalue λ of A + δI; it diverges
    geometrically along negative-curvature directions. With BARFI's α = 1e-3, K = 5 it is ≈ 6α b, the identity
    direction: check the logged cosine before crediting curvature (docs/method.md §10).

    The residual is exact and free: b − (A + δI)u = (I − α(A + δI))^{K+1} b, the next term of the series.
    ``negative_curvature`` is set if some series term pⱼ has pⱼᵀ(A + δI)pⱼ ≤ 0 (a free by-product of the
    matvecs, not a full check).

    Args:
        matvec: v ↦ A v on flat ``[P]`` vectors.
        b: the right-hand side, flat ``[P]``.
        alpha: α > 0.
        terms: K ≥ 0; K + 1 matvecs are made (K for the series, one for the residual).
        damping: δ ≥ 0 added to A.
    """
    if terms < 0 or alpha <= 0:
        raise ValueError(
            f"neumann_series needs terms >= 0 and alpha > 0, got terms={terms}, alpha={alpha}"
        )
    b = b.detach()
    term = b.clone()
    total = b.clone()
    negative_curvature = False
    for step in range(terms + 1):
        product = matvec(term).detach() + damping * term
        negative_curvature = negative_curvature or float(term @ product) <= 0.0
        term = term - alpha * product
        if step < terms:
            total = total + term
    return LinearSolve(
        solution=alpha * total,
        residual_norm=float(torch.linalg.vector_norm(term)),
        iterations=terms,
        negative_curvature=negative_curvature,
    )


def identity_solve(b: torch.Tensor, *, alpha: float = DEFAULT_IDENTITY_ALPHA) -> LinearSolve:
    """u = α b: A replaced by I/α, the one-step meta-gradient of LIRPG / BiPaRS-MGL (the curvature ablation)."""
    return LinearSolve(
        solution=alpha * b.detach(), residual_norm=math.nan, iterations=0, negative_curvature=False
    )


def make_linear_solver(
    name: SolverName,
    *,
    iterations: int = DEFAULT_CG_ITERATIONS,
    damping: float = DEFAULT_DAMPING,
    tolerance: float = DEFAULT_TOLERANCE,
    neumann_alpha: float = DEFAULT_NEUMANN_ALPHA,
    neumann_terms: int = DEFAULT_NEUMANN_TERMS,
    identity_alpha: float = DEFAULT_IDENTITY_ALPHA,
) -> LinearSolver:
    """Bind a solver's hyperparameters: ``solve = make_linear_solver("cg", iterations=10); solve(matvec, b)``.

    docs/method.md's ``fisher`` solver is ``"cg"`` applied to ``fisher_matvec``; its ``cg`` is ``"cg"`` applied to
    ``negated_hessian_matvec``. ``damping`` applies to exact, cg and neumann; identity ignores A altogether.
    """
    if name == "exact":
        return lambda matvec, b: exact_solve(matvec, b, damping=damping)
    if name == "cg":
        return lambda matvec, b: conjugate_gradient(
            matvec, b, iterations=iterations, damping=damping, tolerance=tolerance
        )
    if name == "neumann":
        return lambda matvec, b: neumann_series(
            matvec, b, alpha=neumann_alpha, terms=neumann_terms, damping=damping
        )
    if name == "identity":
        return lambda _matvec, b: identity_solve(b, alpha=identity_alpha)
    raise ValueError(f"unknown solver {name!r}; valid: 'exact', 'cg', 'neumann', 'identity'")


# ---------------------------------------------------------------------------------------------------------------
# The implicit meta-gradient
# ---------------------------------------------------------------------------------------------------------------


def cosine_similarity(
    first: torch.Tensor | Sequence[torch.Tensor], second: torch.Tensor | Sequence[torch.Tensor]
) -> float:
    """cos = ⟨x, y⟩ / (‖x‖ ‖y‖) over all entries (tensors or lists of tensors); 0.0 if either is zero."""
    x = first.reshape(-1) if isinstance(first, torch.Tensor) else flatten_tensors(first)
    y = second.reshape(-1) if isinstance(second, torch.Tensor) else flatten_tensors(second)
    x, y = x.detach().double(), y.detach().double()
    denominator = float(torch.linalg.vector_norm(x) * torch.linalg.vector_norm(y))
    return float(x @ y) / denominator if denominator > 0.0 else 0.0


def implicit_gradient(
    *,
    outer_gradient: torch.Tensor,
    matvec: Matvec,
    mixed_vjp: MixedVjp,
    solve: LinearSolver,
    direct_gradients: Sequence[torch.Tensor] | None = None,
    compare_with_identity: bool = True,
) -> ImplicitGradient:
    """dJ/dφ = g_pᵀ A⁻¹ B + ∂J/∂φ, A = −H_θ (+ δI), B = H_φθ: implements Eq. (3) and (7) for a maximisation.

    The paper writes Eq. (3) for argmin problems and Eq. (7) as ∂_φJ = −∂_θJ H_θ⁻¹ H_φ. Both levels here are
    maximisations (θ* = argmax L, φ* = argmax J_p), and with A = −H_θ the same formula reads g_pᵀ A⁻¹ B: the
    minus sign of Eq. (7) is absorbed into A, which is positive definite near a maximum. Passing A = +H_θ
    negates the result exactly (tested). Steps: u = solve(A, g_p); return uᵀB (+ direct terms).

    Args:
        outer_gradient: g_p = ∇_θ J_p at the inner solution, flat ``[P_θ]``.
        matvec: v ↦ A v, e.g. ``negated_hessian_matvec(∇_θL, θ)`` or ``fisher_matvec(kl, θ)``.
        mixed_vjp: u ↦ uᵀB, e.g. ``hessian_phi_theta_vjp(∇_θL, φ)`` or the JVP form in ``estimators``.
        solve: a ``LinearSolver`` (``make_linear_solver(...)``), so the solver is a hyperparameter.
        direct_gradients: ∂J/∂φ at fixed θ (e.g. the regulariser of Eq. (5)), added per φ tensor.
        compare_with_identity: also compute g_pᵀB (one extra mixed product) and log the cosine between it and
            the implicit meta-gradient: ≈ 1 means the curvature changed nothing (docs/method.md §10).

    Returns:
        ``ImplicitGradient`` with the ascent gradients per φ tensor, the solve, and a stats dict.
    """
    if outer_gradient.dim() != 1:
        raise ValueError(
            f"outer_gradient must be a flat [P] vector (use flatten_tensors), got shape {tuple(outer_gradient.shape)}"
        )
    outer_gradient = outer_gradient.detach()
    linear_solve = solve(matvec, outer_gradient)
    implicit_part = mixed_vjp(linear_solve.solution)
    phi_gradients = implicit_part
    if direct_gradients is not None:
        phi_gradients = [
            gradient + direct.detach()
            for gradient, direct in zip(implicit_part, direct_gradients, strict=True)
        ]
    b_norm = float(torch.linalg.vector_norm(outer_gradient))
    stats = {
        "u_norm": float(torch.linalg.vector_norm(linear_solve.solution)),
        "iterations": float(linear_solve.iterations),
        "negative_curvature": float(linear_solve.negative_curvature),
        "meta_gradient_norm": float(torch.linalg.vector_norm(flatten_tensors(phi_gradients))),
        "outer_gradient_norm": b_norm,
    }
    if not math.isnan(linear_solve.residual_norm):
        # Left out when the solver never computed it (identity), so every logged value stays finite.
        stats["residual_norm"] = linear_solve.residual_norm
        stats["relative_residual"] = linear_solve.residual_norm / b_norm if b_norm > 0 else 0.0
    if compare_with_identity:
        # B is linear, so the cosine with the identity direction needs g_pᵀB only, not α.
        # Direct terms are left out of both sides: the cosine compares uᵀB with g_pᵀB.
        stats["cosine_to_identity"] = cosine_similarity(implicit_part, mixed_vjp(outer_gradient))
    return ImplicitGradient(phi_gradients=phi_gradients, solve=linear_solve, stats=stats)
