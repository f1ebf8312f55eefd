"""The implicit meta-gradient against closed forms and finite differences, in float64 (docs/method.md §2).

Two problems with exact answers: (a) ridge regression with a learned log-regulariser (jaxopt's test problem, in
our maximisation convention L = −inner loss, J = −F), (b) an entropy-regularised K-armed bandit, the RL case.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import pytest
import torch

from core.shaping.implicit import (
    ImplicitGradient,
    LinearSolver,
    conjugate_gradient,
    cosine_similarity,
    exact_solve,
    fisher_matvec,
    flatten_tensors,
    gradient_with_graph,
    hessian_matvec,
    hessian_phi_theta_vjp,
    hessian_vector_product,
    identity_solve,
    implicit_gradient,
    make_linear_solver,
    materialise_matrix,
    negated_hessian_matvec,
    neumann_series,
    unflatten_vector,
)

torch.set_num_threads(1)
DTYPE = torch.float64
FD_EPS = 1e-5


def central_difference(
    function: Callable[[torch.Tensor], float], point: torch.Tensor
) -> torch.Tensor:
    """(f(x + εeᵢ) − f(x − εeᵢ)) / 2ε for every coordinate i of a flat point."""
    gradient = torch.zeros_like(point)
    for index in range(point.numel()):
        step = torch.zeros_like(point)
        step[index] = FD_EPS
        gradient[index] = (function(point + step) - function(point - step)) / (2 * FD_EPS)
    return gradient


# ---------------------------------------------------------------------------------------------------------------
# (a) Ridge bilevel: θ*(φ) = argmin ½‖Xθ − y‖² + ½e^φ‖θ‖²,  F(φ) = ½‖Cθ*(φ) − d‖²
# ---------------------------------------------------------------------------------------------------------------


class Ridge:
    def __init__(self, *, seed: int = 0, samples: int = 12, dim: int = 5, targets: int = 4) -> None:
        generator = torch.Generator().manual_seed(seed)
        self.X = torch.randn(samples, dim, generator=generator, dtype=DTYPE)
        self.y = torch.randn(samples, generator=generator, dtype=DTYPE)
        self.C = torch.randn(targets, dim, generator=generator, dtype=DTYPE)
        self.d = torch.randn(targets, generator=generator, dtype=DTYPE)
        self.dim = dim

    def inner_objective(self, theta: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """L(θ, φ) = −(½‖Xθ − y‖² + ½e^φ‖θ‖²), to be maximised."""
        return -(
            0.5 * (self.X @ theta - self.y).square().sum() + 0.5 * phi.exp() * theta.square().sum()
        )

    def outer_objective(self, theta: torch.Tensor) -> torch.Tensor:
        """J(θ) = −F = −½‖Cθ − d‖², to be maximised."""
        return -0.5 * (self.C @ theta - self.d).square().sum()

    def solution(self, phi: torch.Tensor) -> torch.Tensor:
        """θ* = (XᵀX + e^φ I)⁻¹ Xᵀy."""
        hessian = self.X.T @ self.X + phi.exp() * torch.eye(self.dim, dtype=DTYPE)
        return torch.linalg.solve(hessian, self.X.T @ self.y)

    def closed_form_gradient(self, phi: torch.Tensor) -> torch.Tensor:
        """dJ/dφ = −dF/dφ = [Cᵀ(Cθ* − d)]ᵀ H⁻¹ (λθ*), H = XᵀX + λI (style.md)."""
        theta = self.solution(phi)
        hessian = self.X.T @ self.X + phi.exp() * torch.eye(self.dim, dtype=DTYPE)
        return (self.C.T @ (self.C @ theta - self.d)) @ torch.linalg.solve(
            hessian, phi.exp() * theta
        )

    def gradient_descent_solution(self, phi: torch.Tensor, steps: int) -> torch.Tensor:
        """θ after N steps of gradient ascent on L from 0 with step 1/λ_max (an imperfect inner solver)."""
        hessian = self.X.T @ self.X + phi.exp() * torch.eye(self.dim, dtype=DTYPE)
        step_size = 1.0 / float(torch.linalg.eigvalsh(hessian)[-1])
        theta = torch.zeros(self.dim, dtype=DTYPE)
        for _ in range(steps):
            theta = theta - step_size * (hessian @ theta - self.X.T @ self.y)
        return theta

    def implicit(
        self,
        phi_value: float,
        solve: LinearSolver,
        *,
        theta: torch.Tensor | None = None,
        use_positive_hessian: bool = False,
    ) -> ImplicitGradient:
        phi = torch.tensor(phi_value, dtype=DTYPE, requires_grad=True)
        point = (
            (self.solution(phi.detach()) if theta is None else theta).clone().requires_grad_(True)
        )
        inner_gradients = gradient_with_graph(self.inner_objective(point, phi), [point])
        outer_gradient = torch.autograd.grad(self.outer_objective(point), point)[0]
        matvec = (hessian_matvec if use_positive_hessian else negated_hessian_matvec)(
            inner_gradients, [point]
        )
        return implicit_gradient(
            outer_gradient=outer_gradient,
            matvec=matvec,
            mixed_vjp=hessian_phi_theta_vjp(inner_gradients, [phi]),
            solve=solve,
        )

    def finite_difference(self, phi_value: float) -> float:
        def total(phi: torch.Tensor) -> float:
            return float(self.outer_objective(self.solution(phi[0])))

        return float(central_difference(total, torch.tensor([phi_value], dtype=DTYPE))[0])


@pytest.mark.parametrize("phi_value", [-1.0, 0.3, 1.5])
@pytest.mark.parametrize("solver", ["exact", "cg"])
def test_ridge_implicit_gradient_matches_finite_differences(phi_value: float, solver: str) -> None:
    problem = Ridge()
    solve = make_linear_solver(solver, iterations=problem.dim, damping=0.0, tolerance=1e-14)  # type: ignore[arg-type]
    result = problem.implicit(phi_value, solve)
    implicit = float(result.phi_gradients[0])
    torch.testing.assert_close(implicit, problem.finite_difference(phi_value), rtol=1e-6, atol=0.0)
    torch.testing.assert_close(
        implicit,
        float(problem.closed_form_gradient(torch.tensor(phi_value, dtype=DTYPE))),
        rtol=1e-10,
        atol=0.0,
    )
    assert result.stats["relative_residual"] < 1e-10
    assert result.stats["negative_curvature"] == 0.0


def test_ridge_cg_with_fewer_iterations_than_dimension_is_inexact() -> None:
    problem = Ridge()
    exact = float(problem.implicit(0.3, make_linear_solver("exact", damping=0.0)).phi_gradients[0])
    truncated = problem.implicit(
        0.3, make_linear_solver("cg", iterations=2, damping=0.0, tolerance=0.0)
    )
    assert truncated.solve.iterations == 2
    assert truncated.stats["relative_residual"] > 1e-6
    assert abs(float(truncated.phi_gradients[0]) - exact) > 1e-8 * abs(exact)


def test_ridge_error_shrinks_as_the_inner_solve_improves() -> None:
    """The implicit gradient at an imperfect θ_N is biased; the bias vanishes as θ_N → θ* (paper Sec. 4.3)."""
    problem = Ridge()
    reference = problem.finite_difference(0.3)
    solve = make_linear_solver("exact", damping=0.0)
    errors = []
    for steps in (2, 8, 32, 128, 512):
        theta = problem.gradient_descent_solution(torch.tensor(0.3, dtype=DTYPE), steps)
        errors.append(
            abs(float(problem.implicit(0.3, solve, theta=theta).phi_gradients[0]) - reference)
        )
    assert all(later < earlier for earlier, later in itertools.pairwise(errors)), errors
    assert errors[-1] < 1e-6 * abs(reference) < errors[0]


class _RidgeSolution(torch.autograd.Function):
    """θ*(φ) in closed form forward, the implicit gradient (exact solve) backward: vᵀ dθ*/dφ = vᵀ A⁻¹ B."""

    problem = Ridge()

    @staticmethod
    def forward(ctx: torch.autograd.function.FunctionCtx, phi: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(phi)
        return _RidgeSolution.problem.solution(phi.detach())

    @staticmethod
    def backward(
        ctx: torch.autograd.function.FunctionCtx, grad_output: torch.Tensor
    ) -> torch.Tensor:
        (phi,) = ctx.saved_tensors  # type: ignore[attr-defined]
        problem = _RidgeSolution.problem
        with torch.enable_grad():
            phi_leaf = phi.detach().requires_grad_(True)
            theta = problem.solution(phi_leaf.detach()).requires_grad_(True)
            inner_gradients = gradient_with_graph(problem.inner_objective(theta, phi_leaf), [theta])
            result = implicit_gradient(
                outer_gradient=grad_output.reshape(-1),
                matvec=negated_hessian_matvec(inner_gradients, [theta]),
                mixed_vjp=hessian_phi_theta_vjp(inner_gradients, [phi_leaf]),
                solve=make_linear_solver("exact", damping=0.0),
                compare_with_identity=False,
            )
        return result.phi_gradients[0]


def test_ridge_implicit_function_passes_gradcheck() -> None:
    phi = torch.tensor(0.4, dtype=DTYPE, requires_grad=True)
    assert torch.autograd.gradcheck(_RidgeSolution.apply, (phi,), eps=1e-6, atol=1e-8, rtol=1e-6)

    def outer(phi_: torch.Tensor) -> torch.Tensor:
        return _RidgeSolution.problem.outer_objective(_RidgeSolution.apply(phi_))

    assert torch.autograd.gradcheck(outer, (phi,), eps=1e-6, atol=1e-8, rtol=1e-6)


# ---------------------------------------------------------------------------------------------------------------
# (b) Entropy-regularised bandit: θ*_a = (r_φ(a) − r_φ(K)) / τ,  J(φ) = π*(φ)ᵀ r_p
# ---------------------------------------------------------------------------------------------------------------


class Bandit:
    """K arms, logits (θ, 0), r_φ(a) = r_p(a) + w r_h(a) + b_a, inner π·r_φ + τH(π), outer π·r_p."""

    def __init__(self, *, arms: int = 4, tau: float = 0.7, seed: int = 1) -> None:
        generator = torch.Generator().manual_seed(seed)
        self.arms = arms
        self.tau = tau
        self.primary = torch.randn(arms, generator=generator, dtype=DTYPE)
        self.helper = torch.randn(arms, generator=generator, dtype=DTYPE)
        self.weight = torch.tensor(0.5, dtype=DTYPE)
        self.bias = 0.3 * torch.randn(arms, generator=generator, dtype=DTYPE)

    def log_policy(self, theta: torch.Tensor) -> torch.Tensor:
        return torch.log_softmax(torch.cat([theta, theta.new_zeros(1)]), dim=0)

    def shaped_reward(self, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        return self.primary + weight * self.helper + bias

    def inner_objective(
        self, theta: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor
    ) -> torch.Tensor:
        log_pi = self.log_policy(theta)
        pi = log_pi.exp()
        return pi @ self.shaped_reward(weight, bias) - self.tau * (pi @ log_pi)

    def outer_objective(self, theta: torch.Tensor) -> torch.Tensor:
        return self.log_policy(theta).exp() @ self.primary

    def solution(self, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        reward = self.shaped_reward(weight, bias)
        return (reward[:-1] - reward[-1]) / self.tau

    def analytic_gradient(self) -> torch.Tensor:
        """[dJ/dw, dJ/db_1..b_K] by the chain rule through the closed-form θ*."""
        theta = self.solution(self.weight, self.bias)
        pi = self.log_policy(theta).exp()
        policy_gradient = (pi * (self.primary - pi @ self.primary))[:-1]
        d_weight = policy_gradient @ (self.helper[:-1] - self.helper[-1]) / self.tau
        d_bias = torch.cat([policy_gradient, -policy_gradient.sum().reshape(1)]) / self.tau
        return torch.cat([d_weight.reshape(1), d_bias])

    def finite_difference(self) -> torch.Tensor:
        def total(phi: torch.Tensor) -> float:
            return float(self.outer_objective(self.solution(phi[0], phi[1:])))

        return central_difference(total, torch.cat([self.weight.reshape(1), self.bias]))

    def implicit(
        self, solve: LinearSolver, *, operator: str = "negated_hessian"
    ) -> ImplicitGradient:
        weight = self.weight.clone().requires_grad_(True)
        bias = self.bias.clone().requires_grad_(True)
        theta = self.solution(self.weight, self.bias).requires_grad_(True)
        inner_gradients = gradient_with_graph(self.inner_objective(theta, weight, bias), [theta])
        outer_gradient = torch.autograd.grad(self.outer_objective(theta), theta)[0]
        if operator == "negated_hessian":
            matvec = negated_hessian_matvec(inner_gradients, [theta])
        elif operator == "hessian":
            matvec = hessian_matvec(inner_gradients, [theta])
        else:
            # At θ*, −H = τF exactly (L = τ log Z − τ KL(π‖π*)): the Fisher operator with η = 1/τ is A.
            def mean_kl() -> torch.Tensor:
                log_pi = self.log_policy(theta)
                fixed = log_pi.detach()
                return (fixed.exp() * (fixed - log_pi)).sum()

            matvec = fisher_matvec(mean_kl, [theta], eta=1.0 / self.tau)
        return implicit_gradient(
            outer_gradient=outer_gradient,
            matvec=matvec,
            mixed_vjp=hessian_phi_theta_vjp(inner_gradients, [weight, bias]),
            solve=solve,
        )


@pytest.mark.parametrize(
    ("solver", "operator"),
    [("exact", "negated_hessian"), ("cg", "negated_hessian"), ("cg", "fisher")],
)
def test_bandit_implicit_gradient_matches_analytic_and_finite_differences(
    solver: str, operator: str
) -> None:
    bandit = Bandit()
    solve = make_linear_solver(solver, iterations=bandit.arms - 1, damping=0.0, tolerance=1e-14)  # type: ignore[arg-type]
    implicit = flatten_tensors(bandit.implicit(solve, operator=operator).phi_gradients)
    torch.testing.assert_close(implicit, bandit.analytic_gradient(), rtol=1e-6, atol=1e-12)
    torch.testing.assert_close(implicit, bandit.finite_difference(), rtol=1e-6, atol=1e-10)


def test_bandit_positive_hessian_gives_exactly_the_negated_gradient() -> None:
    """Sign-error guard: A = +H_θ instead of −H_θ flips every component."""
    bandit = Bandit()
    solve = make_linear_solver("exact", damping=0.0)
    right = flatten_tensors(bandit.implicit(solve).phi_gradients)
    wrong = flatten_tensors(bandit.implicit(solve, operator="hessian").phi_gradients)
    torch.testing.assert_close(wrong, -right, rtol=1e-12, atol=1e-14)
    assert bandit.implicit(solve, operator="hessian").solve.negative_curvature


@pytest.mark.parametrize("solver", ["neumann", "identity"])
def test_bandit_cheap_solvers_agree_in_sign_for_the_helper_weight(solver: str) -> None:
    bandit = Bandit()
    exact = bandit.analytic_gradient()
    result = bandit.implicit(make_linear_solver(solver))  # type: ignore[arg-type]
    cheap = flatten_tensors(result.phi_gradients)
    assert torch.sign(cheap[0]) == torch.sign(exact[0]) != 0
    assert cosine_similarity(cheap, exact) > 0.0
    # BARFI's α = 1e-3, K = 5 is the identity direction up to O(α): the warning of docs/method.md §10.
    assert result.stats["cosine_to_identity"] == pytest.approx(1.0, abs=1e-2)


def test_bandit_neumann_with_many_terms_converges_to_the_exact_gradient() -> None:
    bandit = Bandit()
    theta = bandit.solution(bandit.weight, bandit.bias).requires_grad_(True)
    inner_gradients = gradient_with_graph(
        bandit.inner_objective(theta, bandit.weight, bandit.bias), [theta]
    )
    largest = float(
        torch.linalg.eigvalsh(
            materialise_matrix(
                negated_hessian_matvec(inner_gradients, [theta]), bandit.arms - 1, dtype=DTYPE
            )
        )[-1]
    )
    solve = make_linear_solver(
        "neumann", neumann_alpha=1.0 / largest, neumann_terms=2000, damping=0.0
    )
    result = bandit.implicit(solve)
    torch.testing.assert_close(
        flatten_tensors(result.phi_gradients), bandit.analytic_gradient(), rtol=1e-6, atol=1e-12
    )
    assert result.stats["relative_residual"] < 1e-8


# ---------------------------------------------------------------------------------------------------------------
# Solvers and operators on explicit matrices
# ---------------------------------------------------------------------------------------------------------------


def _matvec_of(matrix: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    return lambda vector: matrix @ vector


def _spd_matrix(dim: int, *, seed: int = 3) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    factor = torch.randn(dim, dim, generator=generator, dtype=DTYPE)
    return factor @ factor.T + 0.5 * torch.eye(dim, dtype=DTYPE)


def test_conjugate_gradient_solves_a_damped_spd_system_in_dim_iterations() -> None:
    matrix = _spd_matrix(6)
    b = torch.linspace(-1.0, 2.0, 6, dtype=DTYPE)
    result = conjugate_gradient(_matvec_of(matrix), b, iterations=6, damping=0.25, tolerance=1e-14)
    expected = torch.linalg.solve(matrix + 0.25 * torch.eye(6, dtype=DTYPE), b)
    torch.testing.assert_close(result.solution, expected, rtol=1e-9, atol=1e-12)
    assert not result.negative_curvature
    true_residual = float(
        torch.linalg.vector_norm(b - (matrix + 0.25 * torch.eye(6, dtype=DTYPE)) @ result.solution)
    )
    assert result.residual_norm == pytest.approx(true_residual, abs=1e-10)


def test_conjugate_gradient_stops_early_at_tolerance() -> None:
    b = torch.tensor([1.0, -2.0, 0.5], dtype=DTYPE)
    result = conjugate_gradient(
        _matvec_of(3.0 * torch.eye(3, dtype=DTYPE)), b, iterations=10, damping=0.0
    )
    assert result.iterations == 1
    torch.testing.assert_close(result.solution, b / 3.0)


def test_conjugate_gradient_returns_b_at_negative_curvature_on_the_first_step() -> None:
    matrix = torch.diag(torch.tensor([-1.0, 1.0], dtype=DTYPE))
    b = torch.tensor([1.0, 0.0], dtype=DTYPE)
    result = conjugate_gradient(_matvec_of(matrix), b, iterations=5, damping=0.0)
    assert result.negative_curvature
    assert result.iterations == 0
    torch.testing.assert_close(result.solution, b)


def test_conjugate_gradient_returns_the_current_iterate_at_later_negative_curvature() -> None:
    """A = diag(2, −1), b = (1, 1): p₀ᵀAp₀ = 1 > 0, u₁ = 2b, then p₁ = (6, 12) has p₁ᵀAp₁ = −72."""
    matrix = torch.diag(torch.tensor([2.0, -1.0], dtype=DTYPE))
    b = torch.tensor([1.0, 1.0], dtype=DTYPE)
    result = conjugate_gradient(_matvec_of(matrix), b, iterations=5, damping=0.0)
    assert result.negative_curvature
    assert result.iterations == 1
    torch.testing.assert_close(result.solution, torch.tensor([2.0, 2.0], dtype=DTYPE))
    assert result.residual_norm == pytest.approx(math.sqrt(18.0))


def test_damping_removes_the_negative_curvature() -> None:
    matrix = torch.diag(torch.tensor([2.0, -1.0], dtype=DTYPE))
    b = torch.tensor([1.0, 1.0], dtype=DTYPE)
    result = conjugate_gradient(_matvec_of(matrix), b, iterations=2, damping=1.5, tolerance=1e-14)
    assert not result.negative_curvature
    torch.testing.assert_close(result.solution, torch.tensor([1 / 3.5, 1 / 0.5], dtype=DTYPE))


def test_exact_solve_flags_an_indefinite_matrix() -> None:
    matrix = torch.diag(torch.tensor([2.0, -1.0], dtype=DTYPE))
    result = exact_solve(_matvec_of(matrix), torch.tensor([1.0, 1.0], dtype=DTYPE))
    assert result.negative_curvature
    torch.testing.assert_close(result.solution, torch.tensor([0.5, -1.0], dtype=DTYPE))


def test_neumann_series_equals_its_explicit_sum_and_exact_residual() -> None:
    matrix = _spd_matrix(4)
    b = torch.tensor([0.3, -1.0, 2.0, 0.1], dtype=DTYPE)
    alpha, terms, damping = 0.05, 7, 0.2
    damped = matrix + damping * torch.eye(4, dtype=DTYPE)
    step = torch.eye(4, dtype=DTYPE) - alpha * damped
    expected = alpha * sum(torch.linalg.matrix_power(step, j) @ b for j in range(terms + 1))
    result = neumann_series(_matvec_of(matrix), b, alpha=alpha, terms=terms, damping=damping)
    torch.testing.assert_close(result.solution, expected)
    assert result.residual_norm == pytest.approx(
        float(torch.linalg.vector_norm(b - damped @ result.solution))
    )
    assert result.iterations == terms


def test_neumann_series_reports_negative_curvature() -> None:
    matrix = torch.diag(torch.tensor([-1.0, -1.0], dtype=DTYPE))
    result = neumann_series(
        _matvec_of(matrix), torch.tensor([1.0, 2.0], dtype=DTYPE), alpha=0.1, terms=3
    )
    assert result.negative_curvature


def test_identity_solve_is_a_scaled_copy_and_ignores_the_matrix() -> None:
    b = torch.tensor([1.0, -3.0], dtype=DTYPE)
    result = identity_solve(b, alpha=0.5)
    torch.testing.assert_close(result.solution, 0.5 * b)
    assert math.isnan(result.residual_norm)
    solver = make_linear_solver("identity", identity_alpha=2.0)
    torch.testing.assert_close(
        solver(lambda _v: pytest.fail("identity must not call matvec"), b).solution, 2.0 * b
    )


def test_make_linear_solver_rejects_unknown_names() -> None:
    with pytest.raises(ValueError, match="unknown solver"):
        make_linear_solver("lbfgs")  # type: ignore[arg-type]


def test_hessian_vector_product_matches_the_dense_hessian_over_several_tensors() -> None:
    generator = torch.Generator().manual_seed(5)
    weight = torch.randn(2, 3, generator=generator, dtype=DTYPE, requires_grad=True)
    bias = torch.randn(2, generator=generator, dtype=DTYPE, requires_grad=True)
    unused = torch.randn(4, generator=generator, dtype=DTYPE, requires_grad=True)
    inputs = torch.randn(3, generator=generator, dtype=DTYPE)

    def objective(flat: torch.Tensor) -> torch.Tensor:
        w, b, _ = unflatten_vector(flat, [weight, bias, unused])
        return torch.tanh(w @ inputs + b).pow(3).sum() + (w * w).sum() * b.sum()

    flat = flatten_tensors([weight, bias, unused]).detach()
    dense = torch.autograd.functional.hessian(objective, flat)
    gradients = gradient_with_graph(
        objective(flatten_tensors([weight, bias, unused])), [weight, bias, unused]
    )
    vector = torch.randn(flat.numel(), generator=generator, dtype=DTYPE)
    torch.testing.assert_close(
        hessian_vector_product(gradients, [weight, bias, unused], vector), dense @ vector
    )
    # Several products from one first-order graph (it is retained).
    torch.testing.assert_close(
        materialise_matrix(
            hessian_matvec(gradients, [weight, bias, unused]), flat.numel(), dtype=DTYPE
        ),
        dense,
    )


def test_fisher_matvec_equals_the_categorical_fisher_matrix() -> None:
    """F = diag(π) − ππᵀ on the free logits; the KL's Hessian at π_fixed = π_θ."""
    logits = torch.tensor([0.3, -1.2, 0.8], dtype=DTYPE, requires_grad=True)

    def mean_kl() -> torch.Tensor:
        log_pi = torch.log_softmax(logits, dim=0)
        fixed = log_pi.detach()
        return (fixed.exp() * (fixed - log_pi)).sum()

    pi = torch.softmax(logits.detach(), dim=0)
    expected = torch.diag(pi) - torch.outer(pi, pi)
    matvec = fisher_matvec(mean_kl, [logits], eta=0.5, damping=0.1)
    torch.testing.assert_close(
        materialise_matrix(matvec, 3, dtype=DTYPE), expected / 0.5 + 0.1 * torch.eye(3, dtype=DTYPE)
    )


def test_flatten_and_unflatten_round_trip() -> None:
    tensors = [torch.arange(6.0).reshape(2, 3), torch.tensor(7.0), torch.ones(2)]
    flat = flatten_tensors(tensors)
    assert flat.shape == (9,)
    for original, restored in zip(tensors, unflatten_vector(flat, tensors), strict=True):
        torch.testing.assert_close(restored, original)
    with pytest.raises(ValueError, match="does not match"):
        unflatten_vector(torch.zeros(8), tensors)


def test_cosine_similarity_on_tensors_and_lists() -> None:
    assert cosine_similarity(torch.tensor([1.0, 0.0]), torch.tensor([2.0, 0.0])) == pytest.approx(
        1.0
    )
    assert cosine_similarity(
        [torch.tensor([1.0]), torch.tensor([0.0])], torch.tensor([0.0, 3.0])
    ) == pytest.approx(0.0)
    assert cosine_similarity(torch.tensor([1.0, 1.0]), torch.tensor([-1.0, -1.0])) == pytest.approx(
        -1.0
    )
    assert cosine_similarity(torch.zeros(2), torch.ones(2)) == 0.0


def test_implicit_gradient_adds_direct_terms_and_reports_stats() -> None:
    bandit = Bandit()
    solve = make_linear_solver("exact", damping=0.0)
    plain = bandit.implicit(solve)
    weight = bandit.weight.clone().requires_grad_(True)
    bias = bandit.bias.clone().requires_grad_(True)
    theta = bandit.solution(bandit.weight, bandit.bias).requires_grad_(True)
    inner_gradients = gradient_with_graph(bandit.inner_objective(theta, weight, bias), [theta])
    direct = [torch.tensor(0.25, dtype=DTYPE), torch.full((bandit.arms,), -1.0, dtype=DTYPE)]
    with_direct = implicit_gradient(
        outer_gradient=torch.autograd.grad(bandit.outer_objective(theta), theta)[0],
        matvec=negated_hessian_matvec(inner_gradients, [theta]),
        mixed_vjp=hessian_phi_theta_vjp(inner_gradients, [weight, bias]),
        solve=solve,
        direct_gradients=direct,
    )
    for got, base, extra in zip(
        with_direct.phi_gradients, plain.phi_gradients, direct, strict=True
    ):
        torch.testing.assert_close(got, base + extra)
    assert with_direct.stats["cosine_to_identity"] == pytest.approx(
        plain.stats["cosine_to_identity"]
    )
    expected_keys = {
        "u_norm",
        "residual_norm",
        "relative_residual",
        "iterations",
        "negative_curvature",
        "meta_gradient_norm",
        "outer_gradient_norm",
        "cosine_to_identity",
    }
    assert set(plain.stats) == expected_keys
    assert all(math.isfinite(value) for value in plain.stats.values())
