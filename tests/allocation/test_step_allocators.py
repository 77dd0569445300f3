"""The closed-loop step's dual solver (``dual.step_allocators``) meets what (146) asks -- on any machine.

This replaces a recording compared bit for bit (``data/step_allocators.npz``, removed): BLAS
kernels and ``-march=native`` code round differently on other processors (it failed on an AMD EPYC
by 7.3e-12), so a recording tested the machine, not the code.  The same cases are now checked
against what their numbers must satisfy:

- the three step Functions' outputs ``(u, warm, iterations, converged)`` on the recording's random
  instances (M = 6: N = 12, SX iteration; M = 150: N = 300, MX iteration above ``SX_BODY_MAX``;
  six boxes from 0.2 to 0.95 of the pseudo-inverse's max|u|, the smaller ones infeasible; cold
  and random warm starts), stage A alone (``short``, 4 iterations) and the full solver (``full``,
  best effort included), and the engine's chain (``full`` from ``short``'s warm start when stage A
  did not converge, ``Dual.solve`` in simulation/strategies.py):

  * u is in the box and is the dual's primal point u(λ) = clip(W⁻¹Bₛᵀλ, l, ū) at the returned
    (scaled) multipliers λ = warm[:k] (module docstring of :mod:`workbench.allocation.dual`);
  * ``converged`` is honest: a non-converged stage A has not met ν; a converged answer is
    feasible exactly when BVLS (``scipy.optimize.lsq_linear(method="bvls")``, an independent
    active-set method) finds a zero least residual;
  * feasible: the KKT conditions of (146) with the multipliers λ/‖bᵢ‖ (relative residual ≤ 1e-9)
    and qpOASES's u (``SaturatedAllocator``, the reference path) to the bound of
    :func:`kkt_distance` -- the distance two points meeting the KKT conditions to 1e-9 can have,
    given the conditioning of the free columns;
  * infeasible: the least residual is BVLS's (1e-9 relative), the least-energy stage meets its KKT
    conditions (``best_effort_kkt``, on the box or on the least-residual face), and u is the
    lexicographic BVLS + qpOASES reference's to :func:`best_effort_distance`.

- the closed loop ``thesis-3.4`` over 2 s at U = 15 (the dual solver inside the step; the box
  binds and 100 steps are best efforts): every step's u checked against qpOASES (feasible steps)
  or BVLS (best-effort steps) on that step's own B and ν, and (slow) the run against the
  reference path (qpOASES stepping in Python, as ``tests/core/test_engine.py`` compares it at
  U = 20 and 25, where (146) stays feasible).

Bit-for-bit comparisons stay where both sides run in the same test on the same machine:
``tests/core/test_lanes.py`` (the lane kernels against the scalar step and the UNROLLED stage A
against the LOOPED one).
"""

from functools import lru_cache
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from tests.allocation.test_dual import best_effort_kkt, kkt_residual, lexicographic
from tests.core.test_engine import _loop
from workbench.allocation import SaturatedAllocator
from workbench.allocation.dual import step_allocators, warm_size

#: the step's feasibility tolerance (``options.feasibility_tolerance``), stage A's and the full
#: solver's iteration limits, as the recording used them
TOL, SHORT, FULL = 1e-8, 4, 20
#: the KKT conditions are met to this relative residual (test_dual.kkt_residual's scale)
KKT = 1e-9
#: a least residual is BVLS's to this relative: ‖r‖ is stationary at the minimiser (gradient zero
#: on the free components, pointing out of the box at the bound ones), so an error δu in u moves
#: it by O(‖Bδu‖²/‖r‖) only -- 1e-9 leaves six orders of magnitude above rounding
LEAST_RESIDUAL = 1e-9


@lru_cache(maxsize=None)
def instances(M: int) -> tuple:
    """The recording's six instances at M (N = 2M, k = 4), drawn in its order from
    ``default_rng(M)``: (B, ν, U, warm) with the box ±U = (0.2 + 0.15·trial)·max|pinv(B)ν| and
    a zero (even trials) or random warm start."""
    N, k = 2 * M, 4
    rng = np.random.default_rng(M)
    out = []
    for trial in range(6):
        B, nu = rng.normal(size=(k, N)), rng.normal(size=k) * 5
        hi = np.abs(np.linalg.pinv(B) @ nu).max() * (0.2 + 0.15 * trial)
        warm = np.zeros(warm_size(k)) if trial % 2 == 0 else rng.normal(size=warm_size(k)) * 0.1
        out.append((B, nu, hi, warm))
    return tuple(out)


def _free_sigma(B, u, lower, upper) -> float:
    """σ_min of the columns of B whose u is strictly inside the box (inf if there are none)."""
    span = max(1.0, np.abs(upper).max())
    free = (u > lower + 1e-9 * span) & (u < upper - 1e-9 * span)
    if not free.any():
        return np.inf
    return float(np.linalg.svd(B[:, free], compute_uv=False).min())


def kkt_distance(B, nu, u, lower, upper) -> float:
    """Bound on max|u − u*| between two points that meet the KKT conditions of (146) with W = I
    to the relative residual :data:`KKT`.

    With W = I the objective is strongly convex with modulus 1, so a stationarity error
    KKT·(1 + max|u|) moves u by at most as much; the equality Bu = ν, met to KKT·(1 + ‖ν‖), fixes
    the free components through the free columns B_F, amplified by 1/σ_min(B_F).  Both points
    carry such an error: the bound is twice the sum (a factor 10 above it for the reference's own
    stopping rule, qpOASES's primal tolerance).  On the instances here σ_min(B_F) is 1.6 to 16.
    """
    sigma = _free_sigma(B, u, lower, upper)
    amplification = 0.0 if np.isinf(sigma) else (1.0 + np.linalg.norm(nu)) / sigma
    return 20.0 * KKT * ((1.0 + np.abs(u).max()) + amplification)


def best_effort_distance(B, nu, u, lower, upper) -> float:
    """Bound on max|u − u_ref| between the step's best effort and the lexicographic BVLS + qpOASES
    reference (``test_dual.lexicographic``).

    Both reach the least-residual image point p* = B u, which is unique; the least-energy u on the
    face is then fixed by p* through the free columns, so an error δp moves u by δp/σ_min(B_F).
    Stage B's proximal passes find p* to ≈ 1e-8·‖r‖ (their last weight ε = 1e-8·g, rounding
    ~1e-16·‖r‖/ε, docs/allocation.md) before the polish; the bound allows ten times that on p
    (measured: at most 2.1e-8 in u, against bounds of 1e-7 to 4e-6).
    """
    r = np.linalg.norm(B @ u - nu)
    sigma = _free_sigma(B, u, lower, upper)
    return 1e-7 * (1.0 + r) / (1.0 if np.isinf(sigma) else min(1.0, sigma))


def _outputs(f, B, nu, lower, upper, warm):
    u, w, it, conv = (np.asarray(x, float).ravel() for x in f(B, nu, np.zeros(B.shape[1]), lower, upper, warm))
    return u, w, float(it[0]), bool(conv[0])


def _check_primal_of_dual(B, u, w, lower, upper):
    """u = clip(W⁻¹Bₛᵀλ, l, ū) at λ = warm[:k] (W = I; Bₛ: B with unit rows), to the rounding of a
    k-term product, and inside the box."""
    k = B.shape[0]
    Bs = B / np.linalg.norm(B, axis=1)[:, None]
    s = Bs.T @ w[:k]
    assert np.all(u >= lower) and np.all(u <= upper)
    np.testing.assert_allclose(u, np.clip(s, lower, upper), rtol=0, atol=1e-12 * (1.0 + np.abs(s).max()))


def _check_answer(B, nu, lower, upper, u, w, converged):
    """A converged answer of the step's solver: (146)'s optimum or its best effort, as above."""
    assert converged
    _check_primal_of_dual(B, u, w, lower, upper)
    k, N = B.shape
    lam = w[:k] / np.linalg.norm(B, axis=1)  # the unscaled multipliers of Bu = ν (or of Bu = p̂)
    least = lsq_linear(B, nu, bounds=(lower, upper), method="bvls", tol=1e-15, max_iter=100000)
    bvls_residual = float(np.linalg.norm(B @ least.x - nu))
    residual = float(np.linalg.norm(B @ u - nu))
    met = TOL * max(1.0, np.linalg.norm(nu))
    assert (residual <= met) == (bvls_residual <= met)  # feasible exactly when BVLS says so
    if residual <= met:
        assert kkt_residual(B, nu, u, lam, lower, upper, np.ones(N)) <= KKT
        ref = SaturatedAllocator(np.eye(N), k).allocate(B, nu, lower, upper)
        assert ref.feasible
        assert np.abs(u - ref.u).max() <= kkt_distance(B, nu, u, lower, upper)
    else:
        assert residual <= bvls_residual * (1 + LEAST_RESIDUAL)
        u_lex, _, _, x_least = lexicographic(B, nu, lower, upper)
        assert best_effort_kkt(B, nu, SimpleNamespace(u=u, multipliers=lam), lower, upper, x_least) <= KKT
        assert np.abs(u - u_lex).max() <= best_effort_distance(B, nu, u, lower, upper)


@pytest.mark.parametrize("M", [6, 150])
@pytest.mark.parametrize("trial", range(6))
def test_step_allocators_meet_146_or_its_best_effort(M, trial):
    """``short``, ``full`` and the engine's chain on the recording's instance (M, trial)."""
    B, nu, U, warm = instances(M)[trial]
    N = B.shape[1]
    lower, upper = -U * np.ones(N), U * np.ones(N)
    short, full, _ = step_allocators(4, N, np.ones(N), TOL, SHORT, FULL)
    u, w, its, conv = _outputs(short, B, nu, lower, upper, warm)
    assert 0 < its <= SHORT
    _check_primal_of_dual(B, u, w, lower, upper)
    if conv:
        _check_answer(B, nu, lower, upper, u, w, conv)
    else:  # stage A stopped at its iteration limit without meeting ν: the step then runs ``full``
        assert its == SHORT and np.linalg.norm(B @ u - nu) > TOL * max(1.0, np.linalg.norm(nu))
        u2, w2, _, conv2 = _outputs(full, B, nu, lower, upper, w)
        _check_answer(B, nu, lower, upper, u2, w2, conv2)
    u, w, _, conv = _outputs(full, B, nu, lower, upper, warm)
    _check_answer(B, nu, lower, upper, u, w, conv)


def test_recorded_cases_cover_both_branches():
    """The instances exercise what the recording covered: stage A converging and not, feasible
    and infeasible boxes, at both sizes (a change of the drawing would otherwise thin the checks)."""
    for M in (6, 150):
        N = 2 * M
        short, full, _ = step_allocators(4, N, np.ones(N), TOL, SHORT, FULL)
        seen = set()
        for B, nu, U, warm in instances(M):
            box = (-U * np.ones(N), U * np.ones(N))
            _, _, _, conv = _outputs(short, B, nu, *box, warm)
            u, _, _, _ = _outputs(full, B, nu, *box, warm)
            seen.add((conv, bool(np.linalg.norm(B @ u - nu) <= TOL * max(1.0, np.linalg.norm(nu)))))
        assert seen == {(True, True), (False, False)}, (M, seen)


@pytest.fixture(scope="module")
def u15_window():
    """``thesis-3.4`` at U = 15 over 2 s with the dual solver inside the step (the recording's
    run), every step kept (``output_every`` = 1) with its B and ν (``record_virtual``)."""
    loop = _loop(15.0, "dual", t_final=2.0, **{"simulation.output_every": 1})
    e = loop.engine
    tr = e.run_window(e.initial_state(loop.initial_state()), 0, loop.scenario.simulation.n_steps, loop.bounds,
                      record_virtual=True)
    return loop, tr


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_closed_loop_at_U15_every_step(u15_window):
    """Every step of the U = 15 run, on its own B and ν: a feasible step's u is qpOASES's
    (``SaturatedAllocator``) to the conditioning bound :func:`kkt_distance`; a best-effort step's
    residual is BVLS's least residual to 1e-9 relative (measured: u 2.5e-9, residual 2.4e-14)."""
    loop, tr = u15_window
    e = loop.engine
    lower, upper = loop.bounds.lower, loop.bounds.upper
    assert np.all(e.w_inv == 1.0)  # W = I: kkt_distance's modulus
    sat = SaturatedAllocator(np.eye(e.N), e.k_virtual)
    best_effort = ~tr.log.feasible
    assert best_effort.sum() == 100 and (tr.log.active > 0).sum() > 100  # the box binds; (146) infeasible at times
    for i in range(len(tr.log.t)):
        B, nu, u = tr.B[i], tr.nu[i], tr.u[i]
        if best_effort[i]:
            least = lsq_linear(B, nu, bounds=(lower, upper), method="bvls", tol=1e-15, max_iter=100000)
            assert tr.log.residual[i] <= np.linalg.norm(B @ least.x - nu) * (1 + LEAST_RESIDUAL), i
        else:
            q = sat.allocate(B, nu, lower, upper)
            assert q.feasible and np.abs(u - q.u).max() <= kkt_distance(B, nu, u, lower, upper), i


@pytest.mark.slow  # two more 2 s runs, one of them the Python reference path (qpOASES per step)
def test_closed_loop_at_U15_equals_the_reference_path(u15_window):
    """The U = 15 run equals the reference path (qpOASES stepping in Python, ``SaturatedAllocator``;
    ``tests/core/test_engine.py`` compares them at U = 20 and 25, where (146) stays feasible): the
    same 100 best-effort steps, each with no more residual than the reference's, every other step
    meeting ν in both, u to 1e-4 and x to 1e-6.  Those tolerances are the reference's: its best
    effort regularises the least-residual QP by 1e-10·max(1, max|B|²)·W, which moves u by up to
    1e-4 on such instances (``test_dual.test_infeasible_is_the_best_effort``; measured here
    5e-7), and the states integrate that input error over ≤ 2 s with input gains |B_c| ≤ 5
    (measured: x 1.9e-9, u 1.1e-7).
    """
    _, tr = u15_window
    best_effort = ~tr.log.feasible
    ref = _loop(15.0, "qpoases", t_final=2.0).run()
    run = _loop(15.0, "dual", t_final=2.0).run()
    assert run.best_effort_steps == ref.best_effort_steps == best_effort.sum() == 100
    met = TOL * np.maximum(1.0, tr.log.nu_norm)  # the same steps, whichever output rate
    for r in (run, ref):
        assert np.all(r.step_residual[~best_effort] <= met[~best_effort])
    assert np.all(run.step_residual[best_effort] <= ref.step_residual[best_effort] * (1 + LEAST_RESIDUAL))
    assert np.abs(run.x - ref.x).max() <= 1e-6
    assert np.abs(run.u - ref.u).max() <= 1e-4
