"""The numeric entry point of allocation: :func:`allocate`.

``allocate(B, v, lower, upper, weights=None, method="dual")`` solves the saturated allocation
(146) (or the pseudo-inverse (145) with ``method="pinv"``) for one instant and returns an
:class:`AllocationOutcome`.  The solvers behind it are the project's only ones:

- ``dual``: :func:`workbench.allocation.dual.dual_allocation`, compiled once per (k, N, options)
  and cached;
- ``qpoases``, ``ipopt``: :class:`~workbench.allocation.SaturatedAllocator` (CasADi ``conic``);
- ``pinv``: :func:`~workbench.allocation.pseudo_inverse` (ignores the bounds: (145) is (143)).

A general (non-diagonal) SPD W with ``method="dual"`` is solved by qpOASES (the dual solver
needs a diagonal W); ``AllocationOutcome.solver`` says which solver ran.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum
from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.allocation.dual import DualOptions, dual_allocation, stage_a_function, warm_size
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
    MAX_ITERATIONS = "max_iterations"  # the iteration limit was reached before convergence

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class AllocationOutcome:
    """Result of :func:`allocate`.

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


#: above this many variables the dual Function is built from MX (vector operations)
MX_THRESHOLD = 400
#: iteration settings of the numeric entry point: more than inside a closed-loop step
NUMERIC_OPTIONS = DualOptions(max_iterations=30, residual_iterations=15)


#: Newton iterations of the first, stage-A-only call (see :func:`allocate`)
FIRST_TRY_ITERATIONS = 10


@lru_cache(maxsize=32)
def dual_function(k: int, N: int, options: DualOptions = NUMERIC_OPTIONS, jit: bool = False) -> ca.Function:
    """``dual(B, nu, lower, upper, w_inv, warm) -> (u, warm_out, multipliers, iterations, converged,
    feasible, residual)``, built once per (k, N, options, jit): SX for N ≤ MX_THRESHOLD, else MX.

    ``jit=True`` compiles it with the machine's C compiler through CasADi (seconds, once)."""
    sym = ca.SX if N <= MX_THRESHOLD else ca.MX
    B = sym.sym("B", k, N)
    nu, lo, up, wi = sym.sym("nu", k), sym.sym("lower", N), sym.sym("upper", N), sym.sym("w_inv", N)
    warm = sym.sym("warm", warm_size(k))
    r = dual_allocation(B, nu, lo, up, wi, warm, options)
    opts = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}} if jit else {}
    return ca.Function("dual_allocation", [B, nu, lo, up, wi, warm],
                       [r.u, r.warm, r.multipliers, r.iterations, r.converged, r.feasible, r.residual],
                       ["B", "nu", "lower", "upper", "w_inv", "warm"],
                       ["u", "warm_out", "multipliers", "iterations", "converged", "feasible", "residual"], opts)


class _BufferedCall:
    """A Function called through CasADi's buffer interface: numpy arrays bound once, inputs copied
    into them per call, no DM conversion (the Python overhead of a call is ~1 µs)."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._buf, self._trigger = fn.buffer()
        self.args = [np.zeros(fn.sparsity_in(i).nnz()) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.sparsity_out(i).nnz()) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *values):
        for dst, v in zip(self.args, values):
            dst[:] = np.ravel(v, order="F")
        self._trigger()
        return [r.copy() for r in self.res]


@lru_cache(maxsize=32)
def _stage_a(k: int, N: int, options: DualOptions, jit: bool) -> _BufferedCall:
    return _BufferedCall(stage_a_function(k, N, options, jit))


@lru_cache(maxsize=32)
def _full(k: int, N: int, options: DualOptions, jit: bool) -> _BufferedCall:
    return _BufferedCall(dual_function(k, N, options, jit))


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


def _vector(name, value, N) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(N, float(arr))
    arr = arr.reshape(-1)
    if arr.size != N:
        raise InputError(name, f"has {arr.size} entries, B has {N} columns")
    return arr


def _weights(weights, N):
    """(w as a vector or None, W as a matrix)."""
    if weights is None:
        return np.ones(N), None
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
             options: DualOptions = NUMERIC_OPTIONS, jit: bool = False) -> AllocationOutcome:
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
    jit : bool
        Compile the dual solver's Functions with the C compiler (once per size; dual only).

    The dual solver is called in two steps from Python: first stage A alone (``(146)`` itself,
    ``FIRST_TRY_ITERATIONS`` Newton iterations, with early exit:
    :func:`~workbench.allocation.dual.stage_a_function`); only if that does not meet (146) the
    full solver (stages A, B, C of :mod:`~workbench.allocation.dual`) from the same warm start.
    Both give the answer of the full solver: stage A is its first stage.
    """
    solver = _solver(method)
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[None, :]
    if B.ndim != 2 or B.size == 0:
        raise InputError("B", f"must be a non-empty k x N matrix, got shape {B.shape}")
    k, N = B.shape
    nu = np.asarray(v, dtype=float).reshape(-1)
    if nu.size != k:
        raise InputError("v", f"has {nu.size} entries, B has {k} rows")
    if not np.all(np.isfinite(B)):
        raise InputError("B", "must be finite")
    if not np.all(np.isfinite(nu)):
        raise InputError("v", "must be finite")
    lo, up = _vector("lower", lower, N), _vector("upper", upper, N)
    if np.any(np.isnan(lo)) or np.any(np.isnan(up)):
        raise InputError("lower", "bounds must not be NaN")
    if np.any(lo > up):
        raise InputError("lower", f"exceeds upper at index {int(np.argmax(lo > up))}")
    w, W = _weights(weights, N)

    if solver is AllocationSolver.PINV:
        Wm = np.diag(w) if W is None else W
        u = pseudo_inverse(B, nu, Wm, np.diag(1.0 / w) if W is None else None)
        res = float(np.linalg.norm(B @ u - nu))
        ok = res <= options.feasibility_tolerance * max(1.0, float(np.linalg.norm(nu)))
        return AllocationOutcome(u, res, AllocationStatus.OPTIMAL if ok else AllocationStatus.BEST_EFFORT, 0,
                                 None, None, solver)
    if solver is AllocationSolver.DUAL and W is None:
        warm = np.zeros(warm_size(k)) if warm_start is None else np.asarray(warm_start, float).reshape(-1)
        if warm.size != warm_size(k):
            raise InputError("warm_start", f"has {warm.size} entries, expected {warm_size(k)}")
        first = replace(options, best_effort=False, max_iterations=min(FIRST_TRY_ITERATIONS, options.max_iterations))
        args = (B, nu, lo, up, 1.0 / w, warm)
        u, warm_out, lam, iters, conv, feas, res = _stage_a(k, N, first, jit)(*args)
        if not (conv[0] and feas[0]):
            u, warm_out, lam, iters, conv, feas, res = _full(k, N, options, jit)(*args)
        status = (AllocationStatus.OPTIMAL if feas[0] else
                  AllocationStatus.BEST_EFFORT if conv[0] else AllocationStatus.MAX_ITERATIONS)
        return AllocationOutcome(u, float(res[0]), status, int(iters[0]), lam, warm_out, solver)
    # the conic reference path (and the fallback for a general SPD W)
    qp = QPSolver.IPOPT if solver is AllocationSolver.IPOPT else QPSolver.QPOASES
    Wm = np.diag(w) if W is None else W
    r = _saturated(N, k, qp, np.ascontiguousarray(Wm).tobytes()).allocate(B, nu, lo, up)
    status = AllocationStatus.OPTIMAL if r.feasible else AllocationStatus.BEST_EFFORT
    return AllocationOutcome(r.u, r.residual, status, None, None, None,
                             AllocationSolver(qp.value))
