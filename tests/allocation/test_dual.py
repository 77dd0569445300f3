"""The structured solver of (146) (workbench.allocation.dual) against qpOASES, IPOPT and BVLS.

References: (146) solved by CasADi conic qpOASES / IPOPT (SaturatedAllocator); the least
residual of an infeasible (146) by scipy's BVLS (lsq_linear), an active-set method independent of
both; the lexicographic best effort by BVLS's p* = B u_bvls followed by qpOASES on (146) with
ν := p*.  KKT of (146): Wu − Bᵀλ − μ = 0 with μ ≥ 0 at a lower bound, μ ≤ 0 at an upper bound,
μ = 0 elsewhere, and Bu = ν (or Bu = p* for the best effort).
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog, lsq_linear

from tests.core import reference as ref
from workbench.allocation import (AllocationSolver, AllocationStatus, DualOptions, FullStepTest, Loop, SaturatedAllocator,
                                  dual_allocation, pseudo_inverse, warm_size)
from workbench.allocation import api as _api
from workbench.allocation import dual as _dual
from workbench.allocation.dual import dual_function, least_residual_check
from workbench.allocation.dual.linalg import face_solve_function
from workbench.errors import InputError


def allocate(*args, jit=False, **kwargs):
    """:func:`workbench.allocation.allocate`, interpreted unless a test asks: its default compiles
    each new shape (k, N, options, weights) once, and the 19 kernels of this file would add as
    many builds to the fast tier.  The compiled default is tested against the interpreter, on one
    shared build, in test_allocate_jit.py (the two round alike)."""
    return _api.allocate(*args, jit=jit, **kwargs)


def swarm_B(rng, M, n=2):
    """B of (139) from the closed forms (134), (136), (138) at a random state."""
    p = {k: rng.uniform(0.5, 2.0, M) for k in ["m", "h", "b", "omega_bar", "omega_tilde", "alpha"]}
    x, v = rng.normal(scale=3.0, size=(n, M)), rng.normal(scale=3.0, size=(n, M))
    return np.vstack([ref.B_c(p, n), ref.B_T(v, p)[None], ref.B_J(x, p)[None]])


def least_linf(B, nu):
    """u_lp = min ‖u‖∞ s.t. Bu = ν as the 2N-row primal LP (min t, −t ≤ u ≤ t), sparse, HiGHS: an
    independent formulation of what workbench.allocation.linf solves in its k-row scaled form
    (checked against each other below)."""
    k, N = B.shape
    eye, one = sp.eye(N, format="csr"), sp.csr_matrix(np.ones((N, 1)))
    A_ub = sp.vstack([sp.hstack([eye, -one]), sp.hstack([-eye, -one])]).tocsr()
    A_eq = sp.hstack([sp.csr_matrix(B), sp.csr_matrix((k, 1))]).tocsr()
    res = linprog(np.r_[np.zeros(N), 1.0], A_ub=A_ub, b_ub=np.zeros(2 * N), A_eq=A_eq, b_eq=nu,
                  bounds=[(None, None)] * N + [(0, None)], method="highs")
    assert res.status == 0, res.message
    return float(res.x[-1])


def instance(seed, M=6, frac=0.5):
    """A swarm-like instance; frac in (0, 1) puts U between u_lp and ‖pinv‖∞ (box active, feasible)."""
    rng = np.random.default_rng(seed)
    B = swarm_B(rng, M)
    nu = rng.normal(size=4) * np.array([5.0, 5.0, 20.0, 20.0])
    lo, hi = least_linf(B, nu), np.abs(B.T @ np.linalg.solve(B @ B.T, nu)).max()  # (145), W = I
    return B, nu, lo + frac * (hi - lo), lo


def kkt_residual(B, target, u, lam, lower, upper, w):
    """Relative KKT residual of min ½uᵀWu s.t. Bu = target, lower ≤ u ≤ upper."""
    mu = w * u - B.T @ lam
    tol = 1e-9 * max(1.0, np.abs(upper[np.isfinite(upper)]).max(initial=1.0))
    at_lo, at_up = u <= lower + tol, u >= upper - tol
    free = ~(at_lo | at_up)
    stat = np.r_[np.abs(mu[free]), np.maximum(0, -mu[at_lo & ~at_up]), np.maximum(0, mu[at_up & ~at_lo])]
    scale = 1.0 + np.abs(w * u).max()
    primal = np.linalg.norm(B @ u - target) / (1.0 + np.linalg.norm(target))
    box = max(0.0, (lower - u).max(), (u - upper).max())
    return max(stat.max(initial=0.0) / scale, primal, box)


def face_box(B, nu, u, lower, upper, x_least):
    """The least-residual face's box: components of u at a bound whose gradient gⱼ = bⱼᵀ(ν − B x)
    at the least residual (x_least, BVLS's) is nonzero (|gⱼ| > 1e-10·‖r‖·‖bⱼ‖) are fixed there."""
    r = nu - B @ x_least
    g = B.T @ r
    tol = 1e-9 * max(1.0, np.abs(upper[np.isfinite(upper)]).max(initial=1.0))
    at = (u <= lower + tol) | (u >= upper - tol)
    fixed = at & (np.abs(g) > 1e-10 * np.linalg.norm(r) * np.linalg.norm(B, axis=0))
    return np.where(fixed, u, lower), np.where(fixed, u, upper)


def best_effort_kkt(B, nu, r, lower, upper, x_least):
    """KKT residual of the best effort's least-energy stage: on the whole box, or (when stage C ran
    on the least-residual face, whose multipliers certify that problem) on the face's box."""
    on_box = kkt_residual(B, B @ r.u, r.u, r.multipliers, lower, upper, np.ones(B.shape[1]))
    lo_f, up_f = face_box(B, nu, r.u, lower, upper, x_least)
    return min(on_box, kkt_residual(B, B @ r.u, r.u, r.multipliers, lo_f, up_f, np.ones(B.shape[1])))


def lexicographic(B, nu, lower, upper):
    """Independent best effort: BVLS least residual p*, then qpOASES on (146) with ν = p*; also
    BVLS's minimiser."""
    ls = lsq_linear(B, nu, bounds=(lower, upper), method="bvls", tol=1e-15)
    p = B @ ls.x
    r = SaturatedAllocator(np.eye(B.shape[1]), B.shape[0]).allocate(B, p, lower, upper)
    assert r.feasible
    return r.u, p, float(np.linalg.norm(B @ ls.x - nu)), ls.x


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("frac", [0.2, 0.5, 0.9])
def test_feasible_agrees_with_qpoases_and_kkt(seed, frac):
    B, nu, U, _ = instance(seed, frac=frac)
    N = B.shape[1]
    r = allocate(B, nu, -U, U)
    q = allocate(B, nu, -U, U, method="qpoases")
    assert r.status == "optimal" and r.status is AllocationStatus.OPTIMAL and q.status == "optimal"
    np.testing.assert_allclose(r.u, q.u, atol=1e-9)
    assert np.all(np.abs(r.u) <= U)
    assert kkt_residual(B, nu, r.u, r.multipliers, -U * np.ones(N), U * np.ones(N), np.ones(N)) <= 1e-9


@pytest.mark.parametrize("seed", range(3))
def test_feasible_agrees_with_ipopt(seed):
    """IPOPT is an interior-point method (tol 1e-12): agreement to 1e-6."""
    B, nu, U, _ = instance(seed)
    r = allocate(B, nu, -U, U)
    q = allocate(B, nu, -U, U, method="ipopt")
    assert q.solver is AllocationSolver.IPOPT
    np.testing.assert_allclose(r.u, q.u, atol=1e-6)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("frac", [0.5, 0.9])
def test_infeasible_is_the_best_effort(seed, frac):
    """U below u_lp: least residual = BVLS's to 1e-9 relative; u = the lexicographic reference;
    the multipliers certify the least energy (on the box, or on the least-residual face when
    stage C ran there: seed 4 at 0.9, where stage C on the box does not converge).

    u is compared with the BVLS + qpOASES reference to 1e-6 (the dual's stage B ends its proximal
    passes at ε = 1e-8·g, whose rounding is ~1e-16‖r‖/ε) and with SaturatedAllocator.best_effort
    to 1e-4 (that fallback regularises its least-squares QP by 1e-10·W, an error of the same
    order in the free components).
    """
    B, nu, _, lo = instance(100 + seed)
    U = frac * lo
    N = B.shape[1]
    lower, upper = -U * np.ones(N), U * np.ones(N)
    r = allocate(B, nu, lower, upper)
    u_lex, p, res, x_least = lexicographic(B, nu, lower, upper)
    assert r.residual == pytest.approx(res, rel=1e-9)
    assert r.status == "best_effort"
    np.testing.assert_allclose(r.u, u_lex, atol=1e-6)
    sat = SaturatedAllocator(np.eye(N), 4).best_effort(B, nu, lower, upper)
    np.testing.assert_allclose(r.u, sat.u, atol=1e-4)
    assert best_effort_kkt(B, nu, r, lower, upper, x_least) <= 1e-9
    assert np.linalg.norm(B @ r.u - p) <= 1e-6 * (1 + np.linalg.norm(p))


def _bvls_residual(B, nu, U):
    best = lsq_linear(B, nu, bounds=(-U, U), method="bvls", tol=1e-15, max_iter=100000)
    return np.linalg.norm(B @ best.x - nu)


#: infeasible swarm instances at M = 60 to 1 200 (U = frac·u_lp), among them the four where the
#: proximal passes alone stopped short of the least residual (M = 600 at 0.95 and 0.995: 3.6e-8 to
#: 3.9e-4 relative above it) and near-feasible ones that need many polish steps (0.999, 0.998)
LARGER_N = [(60, 501, 0.995), (60, 502, 0.95), (600, 501, 0.7), (600, 501, 0.95), (600, 502, 0.995),
            (600, 500, 0.95), (600, 500, 0.995), (600, 503, 0.995), (600, 705, 0.999), (1200, 803, 0.998)]


@pytest.mark.parametrize("M, seed, frac", LARGER_N)
def test_infeasible_least_residual_at_larger_N(M, seed, frac):
    """The best effort's residual is the least one (BVLS, scipy) to 1e-9 relative at M = 60 to
    1 200, as at M = 6 above, and certified (``best_effort``): allocate's extra proximal passes and
    the polish (``NUMERIC_OPTIONS.residual_extra_weights``, ``residual_polish_steps``) reach it.
    Without them the residual was 1.36× BVLS's on the first instance and 1.05× on the third;
    with the passes alone, 3.9e-4 above it on the seventh, and 5.4e-3 on the ninth with 12 polish
    steps instead of 40 (it needs 19)."""
    B, nu, _, lo = instance(seed, M=M)
    U = frac * lo
    r = allocate(B, nu, -U, U)
    assert r.status == "best_effort"
    assert r.residual <= _bvls_residual(B, nu, U) * (1 + 1e-9)


@pytest.mark.parametrize("M, seed, frac", [(600, 500, 0.995), (600, 705, 0.999), (60, 502, 0.95)])
def test_best_effort_status_is_verified(M, seed, frac):
    """``best_effort`` is reported only for a certified least residual.  With the polish cut short
    (``residual_polish_steps`` = 1, or 0: the passes alone, checked on u by the api) the first two
    stop above BVLS's residual, and the status is ``max_iterations``; whenever it says
    ``best_effort`` the residual is BVLS's to 1e-9 relative (the third instance, where the passes
    alone already reach it)."""
    B, nu, _, lo = instance(seed, M=M)
    U = frac * lo
    least = _bvls_residual(B, nu, U)
    for steps in (0, 1):
        r = allocate(B, nu, -U, U, options=dataclasses.replace(_api.NUMERIC_OPTIONS, residual_polish_steps=steps))
        if r.residual > least * (1 + 1e-9):
            assert r.status == "max_iterations"
        else:
            assert r.status == "best_effort"
        if seed != 502:
            assert r.status == "max_iterations", steps


@pytest.mark.parametrize("M, seed, frac", [(200, 500, 0.3), (200, 503, 0.995)])
def test_least_energy_on_the_least_residual_face(M, seed, frac):
    """Stage C on the whole box does not converge here (p̂ = B u_B lies on the boundary of the box's
    image, where the dual of (146) has no maximiser: 30 iterations, not converged; shown without
    the polish, which also moves u_B), so stage C runs again on the least-residual face (``dual.best_effort.least_residual_face``): it converges, the status is
    ``best_effort``, its multipliers certify the least energy on the face (KKT ≤ 1e-9), and u has no
    more energy than the BVLS + qpOASES lexicographic reference's."""
    B, nu, _, lo = instance(seed, M=M)
    U = frac * lo
    N = B.shape[1]
    lower, upper = -U * np.ones(N), U * np.ones(N)
    plain = _dual.dual_allocation(B, nu, lower, upper, np.ones(1), np.zeros(8),
                                  dataclasses.replace(_api.NUMERIC_OPTIONS, residual_polish_steps=0), _dual.Loop.NUMPY)
    assert not plain.converged  # (stage C on the box)
    r = allocate(B, nu, lower, upper)
    assert r.status == "best_effort"
    x_least = lsq_linear(B, nu, bounds=(lower, upper), method="bvls", tol=1e-15, max_iter=100000).x
    assert r.residual <= np.linalg.norm(B @ x_least - nu) * (1 + 1e-9)
    lo_f, up_f = face_box(B, nu, r.u, lower, upper, x_least)
    assert kkt_residual(B, B @ r.u, r.u, r.multipliers, lo_f, up_f, np.ones(N)) <= 1e-9
    p = B @ x_least
    ref = SaturatedAllocator(np.eye(N), 4).allocate(B, p, lower, upper)
    assert r.u @ r.u <= ref.u @ ref.u * (1 + 1e-9)


def test_face_solve_is_the_least_squares_step_on_graded_and_rank_deficient_faces():
    """dual.linalg.face_solve: y with G y = P r (P the orthogonal projection onto range G), G = S Gs S the
    face's Gram matrix on the original rows, by Jacobi rotations -- against numpy's SVD
    least-squares on the face's columns, for rows of norms 1e-3 to 1e3 (as the swarm's: 0.05 to
    195) and faces of 1 to 6 columns (rank 1 to 4, k = 4).  Gs is the unit-row matrix, as the
    solver forms it; the answers agree in Bᵀy to 1e-9 of its size."""
    rng = np.random.default_rng(7)
    fn = face_solve_function(4)
    for trial in range(40):
        cols = 1 + trial % 6
        norms = 10.0 ** rng.uniform(-3, 3, size=4)
        A = rng.normal(size=(4, cols)) * norms[:, None]  # the face's columns, original rows
        if trial % 5 == 4 and cols >= 2:
            A[:, -1] = A[:, 0] * 0.5  # a dependent column
        r = rng.normal(size=4) * norms
        Gs = (A / norms[:, None]) @ (A / norms[:, None]).T
        y = np.asarray(fn(Gs, norms, r)).ravel()
        step = np.linalg.lstsq(A, r, rcond=1e-13)[0]  # least-norm least squares on the face
        assert np.linalg.norm(A.T @ y - step) <= 1e-9 * max(1.0, np.linalg.norm(step)), trial
        proj = A @ step
        assert np.linalg.norm(A @ (A.T @ y) - proj) <= 1e-9 * np.linalg.norm(r), trial


@pytest.mark.parametrize("M", [6, 30])
def test_extra_passes_never_raise_the_residual(M):
    """An extra proximal pass is kept only if it lowers the residual: on random B (rows of similar
    norm), where the default passes are already exact and the extra ones' rounding (ε down to
    1e-12) had raised the residual by up to 4e-6 relative before that safeguard, the best effort
    with them is never worse than without them."""
    no_extra = dataclasses.replace(_api.NUMERIC_OPTIONS, residual_extra_weights=())
    rng = np.random.default_rng(100 + M)
    N = 2 * M
    checked = 0
    for _ in range(12):
        B, nu = rng.normal(size=(4, N)), rng.normal(size=4) * 5
        hi = np.abs(np.linalg.pinv(B) @ nu).max() * rng.uniform(0.2, 0.5)
        with_extra, without = allocate(B, nu, -hi, hi), allocate(B, nu, -hi, hi, options=no_extra)
        if without.status != "optimal":
            checked += 1
            assert with_extra.residual <= without.residual * (1 + 1e-12)
    assert checked >= 5


def test_least_residual_check():
    """least_residual_check accepts BVLS's minimiser and rejects it with one free component moved, or
    with a bound component pulled off the bound against its gradient's sign."""
    B, nu, _, lo = instance(500, M=60)
    U = 0.7 * lo
    x = lsq_linear(B, nu, bounds=(-U, U), method="bvls", tol=1e-15, max_iter=100000).x
    assert least_residual_check(B, nu, x, -U, U)
    free = np.flatnonzero(np.abs(np.abs(x) - U) > 1e-6 * U)
    bound = np.flatnonzero(np.abs(np.abs(x) - U) <= 1e-12 * U)
    assert free.size and bound.size
    moved = x.copy()
    moved[free[0]] += 1e-3 * U
    assert not least_residual_check(B, nu, moved, -U, U)
    pulled = x.copy()
    pulled[bound[0]] -= np.sign(x[bound[0]]) * 1e-3 * U
    assert not least_residual_check(B, nu, pulled, -U, U)


@pytest.mark.parametrize("case", ["B_T = 0", "B_J = 0", "duplicated row", "duplicated row, inconsistent"])
def test_rank_deficient(case):
    B, nu, U, lo = instance(7)
    N = B.shape[1]
    if case == "B_T = 0":
        B[2] = 0.0
    elif case == "B_J = 0":
        B[3] = 0.0
    else:
        B[3] = B[2]
        nu[3] = nu[2] if case == "duplicated row" else nu[2] + 3.0
    lower, upper = -U * np.ones(N), U * np.ones(N)
    r = allocate(B, nu, lower, upper)
    u_lex, p, res, _ = lexicographic(B, nu, lower, upper)
    assert np.all(np.isfinite(r.u))
    assert r.residual == pytest.approx(res, rel=1e-9, abs=1e-10)
    np.testing.assert_allclose(r.u, u_lex, atol=1e-6)
    expected = "optimal" if case == "duplicated row" else "best_effort"
    assert r.status == expected


def test_section_2_2_examples():
    B = np.array([[1.0, 2.0]])
    np.testing.assert_allclose(allocate(B, [5.0], [-6, -2], [6, 2]).u, [1.0, 2.0], atol=1e-12)
    r = allocate(B, [5.0], [-2, -1], [2, 1.5])
    np.testing.assert_allclose(r.u, [2.0, 1.5], atol=1e-12)
    r = allocate(B, [5.0], -1.0, 1.0)
    assert r.status == "best_effort" and r.residual == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(r.u, [1.0, 1.0], atol=1e-12)
    r = allocate(np.array([[1.0, 1.0, 0.0]]), [10.0], -1.0, 1.0)  # least energy among least residual
    np.testing.assert_allclose(r.u, [1.0, 1.0, 0.0], atol=1e-9)


def test_warm_start_changes_no_answer():
    B, nu, U, lo = instance(3)
    cold = allocate(B, nu, -U, U)
    rng = np.random.default_rng(0)
    for warm in [cold.warm_start, rng.normal(scale=10, size=warm_size(4)), allocate(B, nu, -0.5 * lo, 0.5 * lo).warm_start]:
        hot = allocate(B, nu, -U, U, warm_start=warm)
        np.testing.assert_allclose(hot.u, cold.u, atol=1e-10)
    assert allocate(B, nu, -U, U, warm_start=cold.warm_start).iterations <= 1
    bad = allocate(B, nu, -0.5 * lo, 0.5 * lo)
    for warm in [cold.warm_start, bad.warm_start]:
        np.testing.assert_allclose(allocate(B, nu, -0.5 * lo, 0.5 * lo, warm_start=warm).u, bad.u, atol=1e-8)


def test_infinite_bounds_give_145():
    B, nu, _, _ = instance(4)
    r = allocate(B, nu, -np.inf, np.inf)
    np.testing.assert_allclose(r.u, pseudo_inverse(B, nu), atol=1e-10)
    w = np.linspace(0.5, 2.0, B.shape[1])
    r = allocate(B, nu, -np.inf, np.inf, weights=w)
    np.testing.assert_allclose(r.u, pseudo_inverse(B, nu, np.diag(w)), atol=1e-10)


def test_weights_and_general_W_falls_back_to_qpoases():
    B, nu, U, _ = instance(5)
    N = B.shape[1]
    w = np.linspace(0.5, 2.0, N)
    r = allocate(B, nu, -U, U, weights=w)
    q = allocate(B, nu, -U, U, weights=np.diag(w), method="qpoases")
    np.testing.assert_allclose(r.u, q.u, atol=1e-9)
    W = np.diag(w) + 0.1 * np.ones((N, N))
    g = allocate(B, nu, -U, U, weights=W)
    assert g.solver is AllocationSolver.QPOASES


def test_bad_input_is_input_error():
    B, nu, U, _ = instance(0)
    for kwargs in [{"method": "snopt"}, {"lower": 1.0, "upper": -1.0}, {"warm_start": np.zeros(3)},
                   {"weights": -np.ones(12)}]:
        args = {"lower": -U, "upper": U, **kwargs}
        with pytest.raises(InputError):
            allocate(B, nu, **args)
    with pytest.raises(InputError):
        DualOptions(max_iterations=0)


def _symbolic(sym, k, N, options):
    B = sym.sym("B", k, N)
    nu, lo, up, wi, warm = sym.sym("nu", k), sym.sym("lo", N), sym.sym("up", N), sym.sym("wi", N), sym.sym("w", warm_size(k))
    r = dual_allocation(B, nu, lo, up, wi, warm, options)
    return ca.Function("f", [B, nu, lo, up, wi, warm], [r.u, r.iterations, r.feasible])


SMALL = DualOptions(max_iterations=8, residual_iterations=6)


@pytest.mark.slow  # the dual solver built three ways (SX, MX, DM)
def test_sx_mx_dm_agree():
    B, nu, _, lo = instance(9)
    N = B.shape[1]
    for U in [1.2 * lo, 0.7 * lo]:
        args = [B, nu, -U * np.ones(N), U * np.ones(N), np.ones(N), np.zeros(8)]
        sx = _symbolic(ca.SX, 4, N, SMALL)(*args)
        mx = _symbolic(ca.MX, 4, N, SMALL)(*args)
        dm = dual_allocation(*[ca.DM(a) for a in args], SMALL)
        np.testing.assert_allclose(np.asarray(sx[0]).ravel(), np.asarray(mx[0]).ravel(), atol=1e-12)
        np.testing.assert_allclose(np.asarray(sx[0]).ravel(), np.asarray(dm.u).ravel(), atol=1e-12)
        assert float(sx[1]) == float(mx[1]) == float(dm.iterations)


@pytest.mark.slow  # a mapped, expanded Function build (~3 s)
def test_symbolic_in_mapped_expanded_function_equals_numeric_api():
    B0, nu0, U, lo = instance(11)
    N = B0.shape[1]
    f = _symbolic(ca.MX, 4, N, SMALL).expand()
    fm = f.map(3)
    Bs = [instance(11 + j)[0] for j in range(3)]
    nus = [instance(11 + j)[1] for j in range(3)]
    Us = [1.5 * lo, 0.9 * lo, 0.5 * lo]
    out = fm(ca.horzcat(*[ca.DM(b) for b in Bs]), np.column_stack(nus), np.column_stack([-u * np.ones(N) for u in Us]),
             np.column_stack([u * np.ones(N) for u in Us]), np.ones((N, 3)), np.zeros((8, 3)))
    for j in range(3):
        r = allocate(Bs[j], nus[j], -Us[j], Us[j], options=SMALL)
        np.testing.assert_allclose(np.asarray(out[0])[:, j], r.u, atol=1e-12)


@pytest.mark.parametrize("M", [6, 60, 300])
def test_least_linf_helper_matches_library_u_lp(M):
    """The library's k-row scaled LP (max s s.t. Bv = sν, |v| ≤ 1, u_lp = 1/s) = the 2N-row primal."""
    from workbench.allocation.linf import linf_allocation
    B, nu, _, lo = instance(1, M=M)
    r = linf_allocation(B, nu)
    assert lo == pytest.approx(r.value, rel=1e-9)
    assert np.linalg.norm(B @ r.u - nu) <= 1e-9 * (1 + np.linalg.norm(nu))


# --- the backends of one algorithm (workbench.allocation.dual.Loop) --------------------------------


def _cases():
    """Feasible with an active box, infeasible (best effort) and rank-deficient (zero row with a demand)."""
    B, nu, U, lo = instance(21)
    Bz = B.copy()
    Bz[2] = 0.0
    return [(B, nu, U), (B, nu, 0.6 * lo), (Bz, nu, U)]


def _backend_outputs(args, opts) -> dict:
    """{Loop: (u, iterations, converged, feasible)} of the three backends on the same arguments
    (B, ν, l, ū, w⁻¹, warm)."""
    k, N = args[0].shape
    outs = {}
    for loop in (Loop.UNROLLED, Loop.LOOPED):
        r = dual_function(k, N, opts, loop)(*args)
        outs[loop] = (np.asarray(r[0]).ravel(), float(r[3]), float(r[4]), float(r[5]))
    r = dual_allocation(*args, opts, Loop.NUMPY)
    outs[Loop.NUMPY] = (r.u, float(r.iterations), float(r.converged), float(r.feasible))
    return outs


@pytest.mark.slow  # six builds of the unrolled and looped solvers
@pytest.mark.parametrize("test", list(FullStepTest))
@pytest.mark.parametrize("case", range(3))
def test_unrolled_looped_numpy_agree(case, test):
    """The same iteration (dual.newton.newton_step) and stages in the three backends, with either evaluation of
    the full step's test: same u to rounding and the same iteration count (LOOPED and NUMPY
    skip/stop where UNROLLED freezes); the two tests give the same u to rounding."""
    B, nu, U = _cases()[case]
    k, N = B.shape
    args = [B, nu, -U * np.ones(N), U * np.ones(N), np.ones(N), np.zeros(warm_size(k))]
    opts = dataclasses.replace(SMALL, full_step_test=test)
    outs = {loop: (u, its, feas) for loop, (u, its, _, feas) in _backend_outputs(args, opts).items()}
    ref = outs[Loop.UNROLLED]
    for loop, (u, its, feas) in outs.items():
        np.testing.assert_allclose(u, ref[0], atol=1e-10, err_msg=str(loop))
        assert its == ref[1] and feas == ref[2], loop
    assert ref[2] == (case == 0)  # only the first case meets (146)
    other = dual_allocation(*args, dataclasses.replace(SMALL, full_step_test=FullStepTest.DIRECTIONAL), Loop.NUMPY)
    np.testing.assert_allclose(other.u, ref[0], atol=1e-10)


@pytest.mark.slow  # three instances at N of several hundred, every backend and the polish
@pytest.mark.parametrize("M, seed, frac", [(6, 507, 0.7), (6, 517, 0.995), (10, 514, 0.995)])
def test_backends_agree_with_the_polish(M, seed, frac):
    """With the extra passes and the polish (six steps here; ``loops.Looped.repeat``, ``loops.Numeric.repeat``
    and ``loops.Unrolled.repeat``) the three backends give the same u to 1e-9, the same iteration count
    and the same certificate, on instances where the polish makes steps (1 to 3: the iteration
    count exceeds the one without it)."""
    B, nu, _, lo = instance(seed, M=M)
    k, N = B.shape
    args = [B, nu, -frac * lo * np.ones(N), frac * lo * np.ones(N), np.ones(N), np.zeros(warm_size(k))]
    opts = dataclasses.replace(_api.NUMERIC_OPTIONS, residual_polish_steps=6)
    outs = {loop: (u, its, conv) for loop, (u, its, conv, _) in _backend_outputs(args, opts).items()}
    without = dual_allocation(*args, dataclasses.replace(opts, residual_polish_steps=0), Loop.NUMPY)
    assert outs[Loop.NUMPY][1] > without.iterations  # the polish made steps
    ref = outs[Loop.NUMPY]
    assert ref[2] == 1.0
    for loop, (u, its, conv) in outs.items():
        np.testing.assert_allclose(u, ref[0], atol=1e-9, err_msg=str(loop))
        assert (its, conv) == ref[1:], loop


def test_sx_and_mx_iterations_agree_bit_for_bit():
    """``DualOptions.sx_iteration_max`` only chooses how the LOOPED iteration is built (SX scalar
    instructions or MX vector operations): at N = 40 both give the same u and warm start, bit for
    bit, feasible, infeasible and rank-deficient (allocate's default builds MX there)."""
    B, nu, U, lo = instance(60, M=20)
    Bz = B.copy()
    Bz[2] = 0.0
    for args in [(B, nu, -U, U), (B, nu, -0.6 * lo, 0.6 * lo), (Bz, nu, -U, U)]:
        sx, mx = (allocate(*args, options=dataclasses.replace(_api.NUMERIC_OPTIONS, sx_iteration_max=m))
                  for m in (200, 0))
        assert sx.status == mx.status and sx.iterations == mx.iterations
        assert np.array_equal(sx.u, mx.u) and np.array_equal(sx.warm_start, mx.warm_start)
    with pytest.raises(InputError) as err:
        DualOptions(sx_iteration_max=-1)
    assert err.value.key == "options.sx_iteration_max"


@pytest.mark.parametrize("key, value", [("residual_weights", ()), ("residual_weights", ("x",)), ("residual_weights", 5),
                                        ("residual_extra_weights", (1e-9, -1.0)), ("residual_extra_weights", "abc"),
                                        ("residual_extra_weights", None), ("residual_extra_weights", (float("nan"),))])
def test_residual_weights_are_validated(key, value):
    """Bad proximal weights are an InputError naming the option (not a ValueError from float())."""
    with pytest.raises(InputError) as err:
        DualOptions(**{key: value})
    assert err.value.key == f"options.{key}"
    assert DualOptions(residual_extra_weights=[1e-9]).residual_extra_weights == (1e-9,)


@pytest.mark.parametrize("value", [-1, 2.5, True, "3", None])
def test_polish_steps_are_validated(value):
    """``residual_polish_steps`` must be an integer ≥ 0: anything else is an InputError naming it."""
    with pytest.raises(InputError) as err:
        DualOptions(residual_polish_steps=value)
    assert err.value.key == "options.residual_polish_steps"
    assert DualOptions(residual_polish_steps=0).residual_polish_steps == 0


def test_full_step_test_is_validated():
    assert DualOptions(full_step_test="evaluated").full_step_test is FullStepTest.EVALUATED
    with pytest.raises(InputError) as err:
        DualOptions(full_step_test="secant")
    assert err.value.key == "options.full_step_test"


@pytest.mark.parametrize("case", range(3))
def test_allocate_numpy_path_equals_kernel_path(case, monkeypatch):
    """allocate's numpy path (large N) gives the kernel path's answer (forced on a small instance).

    Feasible: u to 1e-10 and the same iterations.  Best effort: the residual to 1e-9 relative and u
    to 1e-6 of max|u| -- the accuracy of stage B's last proximal pass (ε = 1e-8·g, rounding
    ~1e-16‖r‖/ε, docs/allocation.md), where rounding also moves the iteration count by one or two.
    """
    B, nu, U = _cases()[case]
    kernel = allocate(B, nu, -U, U)
    monkeypatch.setattr(_api, "NUMPY_MIN_VARIABLES", 1)
    numeric = allocate(B, nu, -U, U)
    assert numeric.status == kernel.status
    assert numeric.residual == pytest.approx(kernel.residual, rel=1e-9, abs=1e-12)
    if kernel.status == "optimal":
        np.testing.assert_allclose(numeric.u, kernel.u, atol=1e-10)
        assert numeric.iterations == kernel.iterations
    else:
        np.testing.assert_allclose(numeric.u, kernel.u, atol=1e-6 * np.abs(kernel.u).max())
    hot = allocate(B, nu, -U, U, warm_start=numeric.warm_start)
    np.testing.assert_allclose(hot.u, numeric.u, atol=1e-6 * np.abs(kernel.u).max())


@pytest.mark.parametrize("case", range(3))
def test_numpy_path_weighted_per_component_bounds(case, monkeypatch):
    """Diagonal W ≠ I and per-component bounds on the numpy path (its Gram matrices and products
    use W⁻¹ and the bound set, dual.ops.NumpyOps): the kernel path's answer, KKT ≤ 1e-9 when feasible.
    u to 1e-8 of max|u| when (146) is met; for the best effort to 1e-5, the rounding of the extra
    proximal passes (ε down to 1e-12·g: ~1e-16‖r‖/ε, docs/allocation.md), which differs between
    the backends."""
    B, nu, U = _cases()[case]
    N = B.shape[1]
    rng = np.random.default_rng(3 + case)
    w, lo, hi = rng.uniform(0.5, 2.0, N), -U * rng.uniform(0.8, 1.2, N), U * rng.uniform(0.8, 1.2, N)
    kernel = allocate(B, nu, lo, hi, weights=w)
    monkeypatch.setattr(_api, "NUMPY_MIN_VARIABLES", 1)
    numeric = allocate(B, nu, lo, hi, weights=w)
    assert numeric.status == kernel.status
    tol = 1e-8 if kernel.status == "optimal" else 1e-5
    np.testing.assert_allclose(numeric.u, kernel.u, atol=tol * np.abs(kernel.u).max())
    if kernel.status == "optimal":
        assert kkt_residual(B, nu, numeric.u, numeric.multipliers, lo, hi, w) <= 1e-9


def test_numpy_path_interleaved_calls_are_independent(monkeypatch):
    """The numpy path reuses the bound set of its last iterate (dual.options.BoundMemo): two instances solved
    alternately, and from other threads, give exactly the answers of solving each alone."""
    from concurrent.futures import ThreadPoolExecutor

    monkeypatch.setattr(_api, "NUMPY_MIN_VARIABLES", 1)
    runs = [(B, nu, U) for B, nu, U in _cases()[:2]]
    alone = [allocate(B, nu, -U, U).u for B, nu, U in runs]
    for _ in range(2):
        for (B, nu, U), u in zip(runs, alone):
            assert np.array_equal(allocate(B, nu, -U, U).u, u)
    with ThreadPoolExecutor(2) as pool:
        outs = list(pool.map(lambda i: allocate(*runs[i % 2][:2], -runs[i % 2][2], runs[i % 2][2]).u, range(8)))
    for i, u in enumerate(outs):
        assert np.array_equal(u, alone[i % 2])


def test_large_instance_numpy_path_agrees_with_daqp_and_kkt():
    """N = 3000 (numpy path): u as DAQP's (its own API, an active-set method) to 1e-7, KKT ≤ 1e-9;
    U halfway between u_lp (one LP, linf_allocation) and the pseudo-inverse's max|u|."""
    import daqp

    from workbench.allocation.linf import u_lp

    rng = np.random.default_rng(5)
    B = swarm_B(rng, 1500)
    nu = rng.normal(size=4) * np.array([5.0, 5.0, 20.0, 20.0])
    k, N = B.shape
    assert N >= _api.NUMPY_MIN_VARIABLES
    lo, hi = u_lp(B, nu), np.abs(B.T @ np.linalg.solve(B @ B.T, nu)).max()
    U = 0.5 * (lo + hi)
    r = allocate(B, nu, -U, U)
    sense = np.r_[np.zeros(N), np.full(k, 5)].astype(np.int32)
    x, _, flag, _ = daqp.solve(np.eye(N), np.zeros(N), B, np.r_[np.full(N, U), nu], np.r_[np.full(N, -U), nu], sense)
    assert flag == 1 and r.status == "optimal"
    np.testing.assert_allclose(r.u, np.asarray(x), atol=1e-7)
    assert (np.abs(r.u) >= U * (1 - 1e-12)).sum() > 0  # the box is active
    assert kkt_residual(B, nu, r.u, r.multipliers, -U * np.ones(N), U * np.ones(N), np.ones(N)) <= 1e-9


@pytest.mark.parametrize("backend", ["looped", "numpy"])
def test_bad_numbers_through_the_kernel_check(backend, monkeypatch):
    """The kernel's own validity flag (LOOPED), or the residual's finiteness after the solve
    (NUMPY: no pass over B before it), leads to the same InputErrors as the Python checks."""
    from workbench.allocation import api as _api

    if backend == "numpy":
        monkeypatch.setattr(_api, "NUMPY_MIN_VARIABLES", 1)
    B, nu, U, _ = instance(0)
    N = B.shape[1]
    Bn, Bi = B.copy(), B.copy()
    Bn[1, 3], Bi[2, 5] = np.nan, -np.inf
    lo_nan = np.full(N, -U)
    lo_nan[4] = np.nan
    for args, key in [((Bn, nu, -U, U), "B"), ((Bi, nu, -U, U), "B"), ((B, nu * np.inf, -U, U), "v"),
                      ((B, nu, np.nan, U), "lower"), ((B, nu, lo_nan, U), "lower"), ((B, nu, U, -U), "lower"),
                      ((B, nu, np.full(N, U), U - 1.0), "lower")]:
        with pytest.raises(InputError) as err:
            allocate(*args)
        assert err.value.key == key
