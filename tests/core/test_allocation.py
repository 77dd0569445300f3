"""Allocation: Section 2.2 worked example, pseudo-inverse (145), saturated (146) and best effort."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize

from workbench.allocation import SaturatedAllocator, pseudo_inverse
from workbench.config.settings import QPSolver

B_EXAMPLE = np.array([[1.0, 2.0]])


@pytest.fixture(scope="module", params=[QPSolver.QPOASES, QPSolver.IPOPT], ids=["qpoases", "ipopt"])
def solver(request):
    return request.param


def test_section_2_2_many_solutions(solver):
    """-6 ≤ u1 ≤ 6, -2 ≤ u2 ≤ 2: many solutions; (146) picks the least-energy one, [1, 2]."""
    alloc = SaturatedAllocator(np.eye(2), 1, solver)
    r = alloc.allocate(B_EXAMPLE, [5.0], np.array([-6.0, -2.0]), np.array([6.0, 2.0]))
    assert r.feasible
    np.testing.assert_allclose(r.u, [1.0, 2.0], atol=1e-6)
    np.testing.assert_allclose(pseudo_inverse(B_EXAMPLE, [5.0]), [1.0, 2.0], atol=1e-9)


def test_section_2_2_exactly_one_solution(solver):
    """-2 ≤ u1 ≤ 2, -1 ≤ u2 ≤ 1.5: the only solution is [2, 1.5]."""
    alloc = SaturatedAllocator(np.eye(2), 1, solver)
    r = alloc.allocate(B_EXAMPLE, [5.0], np.array([-2.0, -1.0]), np.array([2.0, 1.5]))
    assert r.feasible
    np.testing.assert_allclose(r.u, [2.0, 1.5], atol=1e-6)
    assert r.residual < 1e-6
    assert r.active_bounds == 2


def test_section_2_2_no_solution(solver):
    """-1 ≤ u ≤ 1: no solution; the best effort is [1, 1] with residual 2, and no exception."""
    alloc = SaturatedAllocator(np.eye(2), 1, solver)
    r = alloc.allocate(B_EXAMPLE, [5.0], -1.0, 1.0)
    assert not r.feasible
    np.testing.assert_allclose(r.u, [1.0, 1.0], atol=1e-6)
    assert r.residual == pytest.approx(2.0, abs=1e-6)


def _random_problem(rng, k=4, N=12):
    B = rng.normal(size=(k, N)) * rng.uniform(0.1, 10, size=(k, 1))
    return B


@pytest.mark.parametrize("seed", range(5))
def test_pseudo_inverse_meets_Bu_eq_v_and_is_145(seed):
    rng = np.random.default_rng(seed)
    B = _random_problem(rng)
    nu = rng.normal(scale=10, size=4)
    d = rng.uniform(0.5, 3, size=12)
    W = np.diag(d)
    u = pseudo_inverse(B, nu, W)
    assert np.linalg.norm(B @ u - nu) <= 1e-9 * max(1, np.linalg.norm(nu))
    Wi = np.linalg.inv(W)
    u145 = Wi @ B.T @ np.linalg.solve(B @ Wi @ B.T, nu)
    np.testing.assert_allclose(u, u145, rtol=1e-8, atol=1e-10)


def test_pseudo_inverse_rank_deficient_is_finite():
    """B_T = 0 (equal velocities) and B_J = 0 (all at the centre) must not give NaN."""
    rng = np.random.default_rng(3)
    B = _random_problem(rng)
    B[2] = 0.0
    B[3] = 0.0
    nu = rng.normal(size=4)
    u = pseudo_inverse(B, nu)
    assert np.all(np.isfinite(u))
    np.testing.assert_allclose(B[:2] @ u, nu[:2], atol=1e-9)
    alloc = SaturatedAllocator(np.eye(12), 4)
    r = alloc.allocate(B, nu, -0.01, 0.01)
    assert np.all(np.isfinite(r.u)) and np.isfinite(r.residual)


@pytest.mark.parametrize("seed", range(6))
def test_saturated_keeps_bounds_and_meets_v_when_feasible(solver, seed):
    rng = np.random.default_rng(100 + seed)
    B = _random_problem(rng)
    U = 2.0
    u_true = rng.uniform(-U, U, size=12)
    nu = B @ u_true  # feasible by construction
    alloc = SaturatedAllocator(np.eye(12), 4, solver)
    r = alloc.allocate(B, nu, -U, U)
    assert r.feasible
    assert np.all(np.abs(r.u) <= U)  # exactly, no tolerance
    assert np.linalg.norm(B @ r.u - nu) <= 1e-6 * max(1, np.linalg.norm(nu))
    # and it is the least-energy such u: compare with an independent SLSQP solve
    ref = minimize(lambda u: 0.5 * u @ u, u_true, jac=lambda u: u, method="SLSQP", bounds=[(-U, U)] * 12,
                   constraints=[{"type": "eq", "fun": lambda u: B @ u - nu, "jac": lambda u: B}],
                   options={"ftol": 1e-14, "maxiter": 500})
    assert 0.5 * r.u @ r.u <= 0.5 * ref.x @ ref.x + 1e-6


@pytest.mark.parametrize("seed", range(6))
def test_infeasible_residual_equals_independent_least_squares(solver, seed):
    """Best effort = least ‖Bu − ν‖ over the box: compare with scipy's BVLS (lsq_linear)."""
    rng = np.random.default_rng(200 + seed)
    B = _random_problem(rng)
    nu = rng.normal(scale=30, size=4)
    U = 0.5
    alloc = SaturatedAllocator(np.eye(12), 4, solver)
    r = alloc.allocate(B, nu, -U, U)
    ref = lsq_linear(B, nu, bounds=(-U, U), method="bvls", tol=1e-13)
    ref_res = np.linalg.norm(B @ ref.x - nu)
    assert not r.feasible
    assert np.all(np.abs(r.u) <= U)
    assert r.residual == pytest.approx(ref_res, rel=1e-6, abs=1e-8)


def test_best_effort_takes_least_energy_among_least_residual():
    """B = [1 1 0]: the third input does not act; residual-optimal u have any u3, least energy u3 = 0."""
    alloc = SaturatedAllocator(np.eye(3), 1)
    r = alloc.allocate(np.array([[1.0, 1.0, 0.0]]), [10.0], -1.0, 1.0)
    np.testing.assert_allclose(r.u, [1.0, 1.0, 0.0], atol=1e-7)
    assert r.residual == pytest.approx(8.0, abs=1e-7)


def test_qpoases_prints_nothing(capfd):
    alloc = SaturatedAllocator(np.eye(2), 1)
    alloc.allocate(B_EXAMPLE, [5.0], -1.0, 1.0)
    out, _ = capfd.readouterr()
    assert out == ""
