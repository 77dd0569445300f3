"""The numeric entry point of allocation: :func:`allocate`.

``allocate(B, v, lower, upper, weights=None, method="dual")`` solves the saturated allocation
(146) (or the pseudo-inverse (145) with ``method="pinv"``) for one instant and returns an
:class:`AllocationOutcome`.  The solvers behind it are the project's only ones:

- ``dual``: :func:`workbench.allocation.dual.dual_allocation` -- below :data:`NUMPY_MIN_VARIABLES`
  columns as one LOOPED CasADi Function built once per (k, N, options, jit) and cached, compiled by
  default where a C compiler exists (:func:`compiles`), from there on on numpy (``Loop.NUMPY``);
- ``qpoases``, ``ipopt``: :class:`~workbench.allocation.SaturatedAllocator` (CasADi ``conic``);
- ``pinv``: :func:`~workbench.allocation.pseudo_inverse` (ignores the bounds: (145) is (143)).

A general (non-diagonal) SPD W with ``method="dual"`` is solved by qpOASES (the dual solver
needs a diagonal W); ``AllocationOutcome.solver`` says which solver ran.
"""

from __future__ import annotations

import math
from enum import Enum
from functools import lru_cache
from typing import NamedTuple

import casadi as ca
import numpy as np

from workbench.allocation.dual import (EXTRA_RESIDUAL_WEIGHTS, POLISH_STEPS, DualOptions, FullStepTest, Loop, dual_allocation,
                                       dual_function, least_residual_check, warm_size)
from workbench.allocation.pseudo_inverse import pseudo_inverse
from workbench.allocation.saturated import SaturatedAllocator
from workbench.config.settings import QPSolver
from workbench.errors import InputError


class AllocationSolver(str, Enum):
    """Which solver :func:`allocate` uses."""

    DUAL = "dual"  # semismooth Newton on the dual of (146), workbench.allocation.dual
    QPOASES = "qpoases"  # CasADi conic qpOASES (SaturatedAllocator)
    IPOPT = "ipopt"  # CasADi conic through IPOPT (SaturatedAllocator)
    PINV = "pinv"  # (145), bounds ignored


class AllocationStatus(str, Enum):
    """Outcome of one allocation; compares equal to its string value."""

    OPTIMAL = "optimal"  # (146) met: ‖Bu − ν‖ ≤ tol·max(1, ‖ν‖), least energy
    BEST_EFFORT = "best_effort"  # (146) infeasible: least residual, then least energy
    MAX_ITERATIONS = "max_iterations"  # not converged in the iteration limit, or a best effort not verified least-residual

    def __str__(self) -> str:
        return self.value


class AllocationOutcome(NamedTuple):
    """Result of :func:`allocate` (immutable; a named tuple: built in a third of a frozen
    dataclass's time, which counts in a 20 µs call).

    Attributes
    ----------
    u : ndarray (N,)
    residual : float
        ‖Bu − ν‖₂.
    status : AllocationStatus
    iterations : int or None
        Newton iterations of the dual solver before convergence; 0 for pinv; None for the
        conic solvers (not reported by them).
    multipliers : ndarray (k,) or None
        λ of Bu = ν (dual solver): Wu − Bᵀλ − μ = 0 with μ the bound multipliers.
    warm_start : ndarray or None
        Pass to the next call's ``warm_start`` (dual solver only).
    solver : AllocationSolver
        The solver that ran (qpOASES for a non-diagonal W with method="dual").
    """

    u: np.ndarray
    residual: float
    status: AllocationStatus
    iterations: int | None
    multipliers: np.ndarray | None
    warm_start: np.ndarray | None
    solver: AllocationSolver

    @property
    def feasible(self) -> bool:
        return self.status is AllocationStatus.OPTIMAL


#: iteration settings of the numeric entry point: more than inside a closed-loop step; the LOOPED
#: iteration MX above 24 variables (SX is faster up to N = 20, MX from N = 30 on, interpreted or
#: JIT: 12 against 18 µs JIT and 42 against 101 µs interpreted at N = 120; docs/allocation.md)
NUMERIC_OPTIONS = DualOptions(max_iterations=30, residual_iterations=15, full_step_test=FullStepTest.EVALUATED,
                              sx_iteration_max=24, residual_extra_weights=EXTRA_RESIDUAL_WEIGHTS,
                              residual_polish_steps=POLISH_STEPS)
#: from this many variables on, :func:`allocate` runs the dual solver on numpy (``Loop.NUMPY``):
#: per-element speed (BLAS products) beats CasADi's generic loops there; below, the LOOPED
#: Function (interpreted or JIT) wins by its small per-call overhead.  Measured crossover
#: (benchmarks/bench_allocation.py, this 2-core machine): between N = 1 200 and N = 4 000
#: interpreted; compiled (the default since issue 24) near N = 4 500, but the limit stays: moving
#: it would change the numbers in between (the backends agree to rounding, not bit for bit).
NUMPY_MIN_VARIABLES = 2500


_ONE = np.ones(1)
#: a named tuple built from a tuple without its Python-level ``__new__`` (0.3-0.6 µs of a 9 µs call at M = 60)
_OUTCOME = tuple.__new__
#: (k, N, id(options), jit, unit_weights) -> (options, kernel): the per-call look-up of allocate
_KERNELS: dict = {}


def compiles(jit: bool | None) -> bool:
    """Whether :func:`allocate`'s dual kernel (the LOOPED Function, below :data:`NUMPY_MIN_VARIABLES`
    columns) runs compiled: ``jit`` itself when given (``False`` forces the interpreter); ``None``,
    the default, compiles where a C compiler exists, else runs interpreted with one
    :class:`RuntimeWarning` (:func:`~workbench.codegen.compile.warn_unavailable`, once per process).

    The same idea as the engine's ``Compile.AUTO``, where a build pays for itself: a kernel is
    built once per (k, N, options, W = I or not) -- 3-7 s with gcc -O3 on this 2-core machine, at the
    first call of that shape -- and kept in the disk cache (:func:`workbench.codegen.compile.jit`,
    ``WORKBENCH_CACHE``), so that every later call, in this process or a later one, loads it (a
    few milliseconds).  A compiled call takes a third to a half of an interpreted one at M = 6 to
    600 (``benchmarks/README.md``); a cold build costs about as much as 200 000 interpreted calls
    at M = 60 (4.5 s against 20 µs saved a call), once per shape and machine, not per process.
    The library prints nothing; to hear of a cold build, listen with
    :func:`~workbench.codegen.compile.build_notices` (the CLI's one-line notice)."""
    from workbench.codegen import compile as codegen

    if jit is not None:
        return bool(jit)
    if codegen.compiler() is None:
        codegen.warn_unavailable("no C compiler found (set CC or install gcc): allocate's dual solver runs "
                                 "interpreted, which is slower")
        return False
    return True


@lru_cache(maxsize=32)
def _kernel(k: int, N: int, options: DualOptions, jit: bool, unit_weights: bool):
    """The dual solver for :func:`allocate`: one LOOPED :func:`~workbench.allocation.dual.dual_function`
    behind ``(Bᵀ, ν, l, ū, w⁻¹, warm) -> [u; warm_out; λ; iterations; converged; feasible;
    residual; valid]``, called through the buffer interface (``FastCall``), compiled if ``jit``;
    W = I baked in when ``unit_weights``.

    B enters transposed (N × k, column-major) so that a C-ordered numpy B is passed without a copy;
    ``valid`` checks the numbers inside the call (B and ν finite, no NaN bound, l ≤ ū) so that the
    Python side only re-checks them, for the error message, when it is 0."""
    from workbench.codegen.compile import FastCall
    from workbench.codegen.compile import jit as compile_jit

    M = ca.MX
    Bt, nu, lo, up = M.sym("Bt", N, k), M.sym("nu", k), M.sym("lower", N), M.sym("upper", N)
    wi, warm = M.sym("w_inv", N), M.sym("warm", warm_size(k))
    if unit_weights:  # W = I baked in: the SX iteration drops its multiplications by W⁻¹ (wi unused)
        outs = dual_function(k, N, options, Loop.LOOPED, w_inv=np.ones(N))(Bt.T, nu, lo, up, warm)
    else:
        outs = dual_function(k, N, options, Loop.LOOPED)(Bt.T, nu, lo, up, wi, warm)
    # a sum is finite only if every term is (a finite sum that overflows only sends Python to its
    # exact checks); l <= u is false for a NaN bound
    finite = ca.fabs(ca.sum1(ca.sum2(Bt.T)) + ca.sum1(nu)) < ca.inf
    valid = finite * (ca.sum1(lo <= up) == N)
    fn = ca.Function(f"allocate_dual_{k}x{N}", [Bt, nu, lo, up, wi, warm], [ca.vertcat(*outs, valid)])
    return FastCall(compile_jit(fn) if jit else fn)


@lru_cache(maxsize=8)
def _saturated(N: int, k: int, solver: QPSolver, W_bytes: bytes) -> SaturatedAllocator:
    W = np.frombuffer(W_bytes, dtype=float).reshape(N, N)
    return SaturatedAllocator(W, k, solver)


def _solver(method) -> AllocationSolver:
    if isinstance(method, AllocationSolver):
        return method
    try:
        return AllocationSolver(str(method))
    except ValueError:
        choices = ", ".join(m.value for m in AllocationSolver)
        raise InputError("method", f"unknown allocation method {method!r} (one of {choices})") from None


def _vector(name, value, N):
    """A bound or weight as an array of N entries, or of one (a scalar: broadcast by the callee); a
    Python float or int stays one (the dual kernel broadcasts it without an array)."""
    if isinstance(value, float) or (isinstance(value, int) and not isinstance(value, bool)):  # numpy's float64 too
        return float(value)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return arr.reshape(1)
    arr = arr.reshape(-1)
    if arr.size != N:
        raise InputError(name, f"has {arr.size} entries, B has {N} columns")
    return arr


def _bounds_fine(lo, up) -> bool:
    """No NaN bound and l ≤ ū (floats, or arrays of 1 or N entries)."""
    if isinstance(lo, float) and isinstance(up, float):
        return lo <= up  # False for a NaN
    lo, up = np.atleast_1d(lo), np.atleast_1d(up)
    with np.errstate(invalid="ignore", over="ignore"):
        return not (np.isnan(lo.sum()) or np.isnan(up.sum()) or np.any(lo > up))


def _check_values(B, nu, lo, up) -> None:
    """The InputErrors of bad numbers (the dual kernel checks them itself: this runs for the
    other solvers, and for the dual's message when its check fails)."""
    lo, up = np.atleast_1d(lo), np.atleast_1d(up)
    with np.errstate(invalid="ignore", over="ignore"):
        fine = np.isfinite(B.sum() + nu.sum())
    if fine and _bounds_fine(lo, up):
        return  # one pass over B (a sum is finite only if every term is; else the exact checks below)
    if not np.all(np.isfinite(B)):
        raise InputError("B", "must be finite")
    if not np.all(np.isfinite(nu)):
        raise InputError("v", "must be finite")
    if np.any(np.isnan(lo)) or np.any(np.isnan(up)):
        raise InputError("lower", "bounds must not be NaN")
    bad = np.broadcast_to(lo > up, (max(lo.size, up.size),))
    if np.any(bad):
        raise InputError("lower", f"exceeds upper at index {int(np.argmax(bad))}")


#: the least-residual conditions a best effort must meet to be reported as such when the options
#: make no polish (relative, as dual.LEAST_RESIDUAL_TOLERANCE, which the extra passes aim for)
BEST_EFFORT_TOLERANCE = 1e-7


def _dual_status(B, nu, u, lo, up, feasible, converged, options: DualOptions) -> AllocationStatus:
    """The dual solver's status: a best effort is reported as such only when it is certified
    least-residual, otherwise ``MAX_ITERATIONS``.

    With the polish (``options.residual_polish_steps``, as :data:`NUMERIC_OPTIONS`) the solver
    certifies it itself: its ``converged`` then includes stage B's u meeting the least-residual
    conditions (:func:`~workbench.allocation.dual.least_residual_met`, exact bounds, 1e-8) and
    stage C converging on that residual.  (The answer u is stage C's, whose gradient Bᵀr is that
    of p̂ only to stage C's tolerance: near feasibility, where ‖r‖ is small, its own conditions can
    fail at 1e-7 with the residual exact to 1e-11, docs/allocation.md.)  Without it, the passes'
    convergence says nothing of the least residual, and u itself is checked at
    :data:`BEST_EFFORT_TOLERANCE`."""
    if feasible:
        return AllocationStatus.OPTIMAL
    if converged and (options.residual_polish_steps
                      or least_residual_check(B, nu, u, lo, up, BEST_EFFORT_TOLERANCE)):
        return AllocationStatus.BEST_EFFORT
    return AllocationStatus.MAX_ITERATIONS


def _weights(weights, N):
    """(w as a vector or None, W as a matrix)."""
    if weights is None:
        return np.ones(1), None
    W = np.asarray(weights, dtype=float)
    if W.ndim <= 1:
        w = _vector("weights", W, N)
        if not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise InputError("weights", "must be finite and > 0")
        return w, None
    if W.shape != (N, N):
        raise InputError("weights", f"must be a vector of {N} or an {N}x{N} matrix, got shape {W.shape}")
    if not np.all(np.isfinite(W)) or not np.allclose(W, W.T, rtol=1e-12, atol=0):
        raise InputError("weights", "must be a finite symmetric matrix")
    off = W - np.diag(np.diag(W))
    if not off.any():
        return _weights(np.diag(W), N)[0], None
    try:
        np.linalg.cholesky(W)
    except np.linalg.LinAlgError:
        raise InputError("weights", "must be positive definite") from None
    return None, W


def allocate(B, v, lower, upper, weights=None, method="dual", warm_start=None,
             options: DualOptions = NUMERIC_OPTIONS, jit: bool | None = None) -> AllocationOutcome:
    """Solve the saturated allocation (146) for one instant.

    Parameters
    ----------
    B : array (k, N)
        Control effectiveness (141).
    v : array (k,)
        Virtual inputs ν (142).
    lower, upper : float or array (N,)
        Bounds u_min, u_max of (146); ±inf allowed; lower ≤ upper.
    weights : None, array (N,) or array (N, N)
        W of (144): None is I, a vector its diagonal, a matrix SPD.
    method : {"dual", "qpoases", "ipopt", "pinv"} or AllocationSolver
    warm_start : ndarray, optional
        ``AllocationOutcome.warm_start`` of a previous call (dual only; ignored otherwise).
    options : DualOptions
        Iteration settings of the dual solver.
    jit : bool or None
        Whether the dual solver's Function is compiled with the C compiler (:func:`compiles`):
        None (the default) where a compiler exists -- the first call of a shape builds it, a few
        seconds, and every later call, in any process, loads it from the disk cache --, else
        interpreted with one warning; True compiles (interpreted with the warning if there is no
        compiler); False forces the interpreter.  Dual only, below :data:`NUMPY_MIN_VARIABLES`
        columns: the numpy path has nothing to compile.

    The dual solver runs stage A, then -- only when (146) is not met -- stages B and C, stopping
    each at convergence.  Below :data:`NUMPY_MIN_VARIABLES` columns it is one LOOPED Function
    (:class:`~workbench.allocation.dual.Loop`), built once per (k, N, options, compiled) and
    cached; compiled (the default where a C compiler exists, :func:`compiles`) it is built once
    per shape into the disk cache (:func:`workbench.codegen.compile.jit`, ``WORKBENCH_CACHE``).
    The compiled and interpreted kernels round alike (no fast-math, no FMA contraction).  From
    :data:`NUMPY_MIN_VARIABLES` columns on it runs on numpy (``Loop.NUMPY``; ``jit`` is then
    ignored).  See ``docs/allocation.md`` for which backend runs when.
    """
    solver = AllocationSolver.DUAL if method == "dual" else _solver(method)  # a str enum: both spellings
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[None, :]
    if B.ndim != 2 or B.size == 0:
        raise InputError("B", f"must be a non-empty k x N matrix, got shape {B.shape}")
    k, N = B.shape
    nu = np.asarray(v, dtype=float).reshape(-1)
    if nu.size != k:
        raise InputError("v", f"has {nu.size} entries, B has {k} rows")
    lo, up = _vector("lower", lower, N), _vector("upper", upper, N)
    w, W = (_ONE, None) if weights is None else _weights(weights, N)
    if solver is AllocationSolver.DUAL and W is None:
        if warm_start is None:
            warm = None
        else:
            warm = np.asarray(warm_start, float).reshape(-1)
            if warm.size != warm_size(k):
                raise InputError("warm_start", f"has {warm.size} entries, expected {warm_size(k)}")
        if N >= NUMPY_MIN_VARIABLES:
            return _dual_numpy(B, nu, lo, up, w, warm, options)
        return _dual_kernel(B, nu, lo, up, None if weights is None else w, warm, options, jit)
    _check_values(B, nu, lo, up)
    lo, up = np.broadcast_to(lo, (N,)).astype(float), np.broadcast_to(up, (N,)).astype(float)
    w = np.broadcast_to(w, (N,))
    return (_pinv if solver is AllocationSolver.PINV else _conic)(solver, B, nu, lo, up, w, W, options)


def _dual_numpy(B, nu, lo, up, w, warm, options: DualOptions) -> AllocationOutcome:
    """The dual solver on numpy (``Loop.NUMPY``, from :data:`NUMPY_MIN_VARIABLES` columns);
    ``warm`` None is a cold start."""
    k = B.shape[0]
    if not _bounds_fine(lo, up):
        _check_values(B, nu, lo, up)
    lo, up = np.atleast_1d(lo), np.atleast_1d(up)
    with np.errstate(invalid="ignore", over="ignore"):  # bad numbers: the InputError below says which
        r = dual_allocation(B, nu, lo, up, 1.0 / w, (np.zeros(warm_size(k)) if warm is None else warm), options,
                            Loop.NUMPY)
    if not math.isfinite(r.residual):  # ‖Bu − ν‖ on the original B is NaN or inf if B or ν is not finite
        _check_values(B, nu, lo, up)  # (a pass over B saved on good input; the message otherwise)
    status = _dual_status(B, nu, r.u, lo, up, r.feasible, r.converged, options)
    return AllocationOutcome(r.u, float(r.residual), status, int(r.iterations), r.multipliers, r.warm,
                             AllocationSolver.DUAL)


def _dual_kernel(B, nu, lo, up, w, warm, options: DualOptions, jit: bool | None) -> AllocationOutcome:
    """The dual solver as its cached LOOPED Function (:func:`_kernel`, below
    :data:`NUMPY_MIN_VARIABLES` columns); ``w`` None is W = I (baked in), ``warm`` None a cold start,
    ``jit`` as :func:`compiles` reads it (decided once per key: the look-up is the per-call cost)."""
    k, N = B.shape
    key = (k, N, id(options), jit, w is None)
    kernel = _KERNELS.get(key)
    if kernel is None or kernel[0] is not options:  # (options by identity: hashing it costs µs)
        if len(_KERNELS) > 64:
            _KERNELS.clear()
        kernel = _KERNELS[key] = (options, _kernel(k, N, options, compiles(jit), w is None))
    out = kernel[1](B.T, nu, lo, up, 1.0 if w is None else 1.0 / w, 0.0 if warm is None else warm)[0].reshape(-1)
    j = N + 3 * k
    iterations, converged, feasible, residual, valid = out[j:].tolist()
    if not valid:
        _check_values(B, nu, lo, up)
    u = out[:N]
    status = AllocationStatus.OPTIMAL if feasible else _dual_status(B, nu, u, lo, up, feasible, converged, options)
    return _OUTCOME(AllocationOutcome, (u, residual, status, int(iterations), out[N + 2 * k : j], out[N : N + 2 * k],
                                        AllocationSolver.DUAL))


def _pinv(solver, B, nu, lo, up, w, W, options: DualOptions) -> AllocationOutcome:
    """The pseudo-inverse (145), bounds ignored (``method="pinv"``)."""
    u = pseudo_inverse(B, nu, W, 1.0 / w if W is None else None)  # vector weights: W⁻¹ as its diagonal
    res = float(np.linalg.norm(B @ u - nu))
    ok = res <= options.feasibility_tolerance * max(1.0, float(np.linalg.norm(nu)))
    return AllocationOutcome(u, res, AllocationStatus.OPTIMAL if ok else AllocationStatus.BEST_EFFORT, 0,
                             None, None, solver)


def _conic(solver, B, nu, lo, up, w, W, options: DualOptions) -> AllocationOutcome:
    """The conic reference path, qpOASES or IPOPT (also the dual's fallback for a general SPD W)."""
    qp = QPSolver.IPOPT if solver is AllocationSolver.IPOPT else QPSolver.QPOASES
    Wm = np.diag(w) if W is None else W
    r = _saturated(B.shape[1], B.shape[0], qp, np.ascontiguousarray(Wm).tobytes()).allocate(B, nu, lo, up)
    status = AllocationStatus.OPTIMAL if r.feasible else AllocationStatus.BEST_EFFORT
    return AllocationOutcome(r.u, r.residual, status, None, None, None, AllocationSolver(qp.value))
