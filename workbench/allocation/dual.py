"""A structured solver of the saturated allocation (146): semismooth Newton on its dual.

(146):  min ½ uᵀWu  s.t.  Bu = ν,  l ≤ u ≤ ū,   W = diag(w), w > 0,

with k = n + 2 rows of B and N = n·M columns.  The algorithm is written once, against a small
namespace of operations (CasADi's own for SX, MX and DM; the same names on numpy arrays), and
instantiated by :class:`Loop`: UNROLLED expressions (any CasADi type), LOOPED Functions (the
closed-loop step and the numeric entry point :func:`~workbench.allocation.allocate` for small N;
converged iterations skipped) and NUMPY (``allocate`` for large N).

Method
------
Rows of B are scaled to unit norm first (as :mod:`~workbench.allocation.pseudo_inverse` does; a
row of norm ≤ ``ROW_TOLERANCE`` becomes zero and its demand is dropped: no u can move it; NUMPY
keeps B and applies the scale around each product, :class:`_NumpyOps`).  For
multipliers λ ∈ R^k of Bu = ν the Lagrangian separates per component, and

.. math::

    u(λ) = \\mathrm{clip}(c + W^{-1}B^Tλ,\\ l,\\ ū),\\qquad
    q(λ) = \\sum_i \\big[\\tfrac12 w_i (u_i - c_i)^2 - (B^Tλ)_i u_i\\big] + λ^Tν - \\tfrac{ε}{2}‖λ‖^2

is the concave dual function (c = 0, ε = 0 for (146) itself; c, ε ≠ 0 for the proximal stage
below).  Its gradient is −F(λ) with F(λ) = B u(λ) − ν + ελ, and a generalised Hessian is
−(B D W⁻¹ Bᵀ + εI), D = diag(1 if l_i < (c + W⁻¹Bᵀλ)_i < ū_i).  Each Newton iteration solves the
k × k system (B D W⁻¹Bᵀ + (ε + δ)I) d = −F with a Levenberg–Marquardt regularisation
δ = g·(δ₀ + ρ‖F‖/(1 + ‖ν‖)) (g = max w⁻¹ is the scale of the unit-row Gram matrix), then takes
the full step when it passes a strong Wolfe curvature test, else the root of ψ'(t) = d/dt q(λ + t d)
by bisection (:func:`_line_search`); with Bᵀλ and Bᵀd known, each trial costs O(N).  Once
‖F‖ ≤ tol·(1 + ‖ν‖) the iterate no longer changes (frozen with ``if_else`` when UNROLLED, the
iteration skipped or the loop left otherwise), so every backend gives the result of an early exit
and ``iterations`` counts the iterations made before convergence.

Infeasible (146) and the best effort
------------------------------------
When ν is not in {Bu : l ≤ u ≤ ū} the dual is unbounded and the Newton iteration on (146) cannot
converge.  The answer is then the best effort of :class:`~workbench.allocation.SaturatedAllocator`:
least residual ‖Bu − ν‖, then least energy among those (lexicographic).  Three stages, the
result selected (UNROLLED evaluates all three, branch-free; LOOPED and NUMPY run B and C only
when A does not meet (146)):

A. (146) with ν, warm-started from the previous λ.  Converged ⇒ this is the answer.
B. The least residual point p* = Bu* (unique, although u* is not), by proximal-point passes
   u_{j+1} = argmin_{l≤u≤ū} ½‖Bu − ν‖² + (ε/2)‖u − u_j‖²_W, u_0 = 0, each solved by the same
   dual Newton (its Jacobian B D W⁻¹Bᵀ + εI is never singular).  ε = ``residual_weights[j]``·g is
   moderate on purpose: the multipliers of a pass are ≈ −r/ε (r the residual), and u is computed
   from Bᵀλ, so a tiny ε (a single Tikhonov solve) would lose ‖r‖·1e-16/ε of absolute accuracy
   in the free components of u (1e-6 at ε = 1e-10); the passes instead contract the error of p
   by ε/(ε + σ²) each (σ a singular value of the free columns of B).  ``residual_extra_weights``
   adds passes with smaller ε, each made only while u_B fails the least-residual conditions
   (:func:`least_residual_met`) and kept only if it lowers the residual (``allocate``'s and the
   closed-loop step's), for larger N and at the edge of feasibility, where rows of very different norms
   make the default eight passes stop short (``docs/allocation.md``).  ``residual_polish_steps``
   then finishes u_B by active-set steps (bounded-variable least squares, :func:`_polish_step`),
   made while the conditions fail; with them stage B has converged when u_B meets them.
C. (146) with ν replaced by p̂ = B u_B (feasible by construction: u_B is in the box), warm-started
   from the previous λ: the least-energy u among those with the least residual.  With the polish,
   C's u is kept only if it keeps u_B's residual (``STAGE_C_RESIDUAL``); otherwise, or if C did
   not converge, C is solved again on the least-residual face (:func:`_least_residual_face`:
   on the whole box p̂ lies on the boundary of its image, where the dual has no maximiser).

``feasible`` is then decided on the original rows: ‖Bu − ν‖ ≤ feasibility_tolerance·max(1, ‖ν‖)
(as ``SaturatedAllocator``).  A zero row with a nonzero demand gives an unmet row and
``feasible = False`` even though stage A converges on the remaining rows (whose answer is then
the best effort).

Warm start
----------
A vector of :func:`warm_size` (k) = 2k numbers, [λ, μ]: λ the (scaled) multipliers of (146)
(stage A's when it converged, else stage C's), μ the multipliers of the last proximal pass
(left unchanged when stage A converged).  Zeros are a valid cold start (the first Newton step
from λ = 0 is the pseudo-inverse (145) when 0 is inside the box).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg.blas import dgemm as _dgemm
from scipy.linalg.lapack import dposv as _dposv

from workbench.errors import InputError

#: rows of B with a norm at most this are treated as zero (as in pseudo_inverse)
ROW_TOLERANCE = 1e-12
#: rounding of F relative to g·‖λ‖ (u is computed from Bᵀλ): part of the convergence test
_ROUNDING = 1e-14
#: numbers of warm-start blocks of k values: λ of (146), μ of the proximal passes
WARM_BLOCKS = 2
#: default of ``DualOptions.sx_iteration_max``: up to this many variables the LOOPED iteration is
#: an SX Function (scalar instructions), above it MX (vector operations: graph size independent of
#: N).  The closed-loop step's (its lane kernels vectorise the SX iteration, ``engine._lane_kernel``)
SX_BODY_MAX = 200
#: the extra proximal passes of stage B (``DualOptions.residual_extra_weights``) of ``allocate`` and
#: of the closed-loop step: made only while the least-residual conditions fail, kept only if they
#: lower the residual (docs/allocation.md)
EXTRA_RESIDUAL_WEIGHTS = (1e-9, 1e-10, 1e-11, 1e-12)
#: the active-set steps that finish stage B (``DualOptions.residual_polish_steps``) of ``allocate``
#: and of the closed-loop step: made only while the least-residual conditions fail
POLISH_STEPS = 40
#: the least-residual conditions, relative: |(Bᵀr)ⱼ| ≤ this·‖r‖·‖bⱼ‖ (:func:`least_residual_met`)
LEAST_RESIDUAL_TOLERANCE = 1e-8
#: a polish step is kept unless it raises ‖r‖² by more than this·‖r‖·‖ν‖ (its rounding)
_POLISH_ROUNDING = 1e-14
#: stage C's u (on the whole box) is kept only if its ‖r‖² is within this relative of stage B's
STAGE_C_RESIDUAL = 2e-10
#: a gradient component counts as nonzero on stage C's face above this, relative as
#: LEAST_RESIDUAL_TOLERANCE (:func:`_least_residual_face`): the least residual's degenerate
#: components (at a bound with gⱼ ≈ 0, common in swarms) stay free; 1e-8 left two of 80 survey
#: instances at M = 600 unconverged, 1e-10 to 1e-12 none (docs/allocation.md)
FACE_TOLERANCE = 1e-10


def warm_size(k: int) -> int:
    """Length of the warm-start vector of :func:`dual_allocation` for a B with k rows."""
    return WARM_BLOCKS * int(k)


class FullStepTest(str, Enum):
    """How the curvature test of the full step, |ψ'(1)| ≤ 0.1 ψ'(0), evaluates ψ'(1) = −dᵀF(λ + d)
    (the same test either way; the two roundings can decide a borderline step differently).

    - ``DIRECTIONAL``: dᵀtarget − gᵀu(1) − εdᵀ(λ + d) from g = Bᵀd and s = Bᵀλ (a pass over N
      for g, one for u(1)); the accepted step is then evaluated at λ + d.  The closed-loop step's
      (:func:`step_allocators`: its steps stay bit for bit what they were).
    - ``EVALUATED``: from the full step's own evaluation F(λ + d), which is kept when the test
      passes: an accepted step costs the direction and one evaluation.  The numeric entry point's.
    """

    DIRECTIONAL = "directional"
    EVALUATED = "evaluated"


@dataclass(frozen=True)
class DualOptions:
    """Settings of :func:`dual_allocation` (iteration counts are the most made; UNROLLED makes them all).

    Attributes
    ----------
    max_iterations : int
        Newton iterations of stage A ((146) with ν) and of stage C ((146) with p̂).
    residual_passes : int
        Proximal passes of stage B (least residual).
    residual_iterations : int
        Newton iterations per proximal pass.
    tolerance : float
        Convergence: ‖F‖ ≤ tolerance·(1 + ‖ν‖) on the unit-row problem.
    feasibility_tolerance : float
        (146) counts as met when ‖Bu − ν‖ ≤ feasibility_tolerance·max(1, ‖ν‖).
    regularisation : float
        δ₀, the least Levenberg–Marquardt term relative to the Gram scale.
    lm_factor : float
        ρ, the term of δ proportional to ‖F‖/(1 + ‖ν‖).
    residual_weights : tuple of float
        ε of the proximal passes of stage B, relative to the Gram scale (one pass each).
    line_search_bisections : int
        Bisections of the line search (on a log scale between min_step and max_step).
    min_step, max_step : float
        Range of the line search.
    best_effort : bool
        Build stages B and C (the best effort of an infeasible (146)).  False: stage A alone,
        whose u is returned (clipped, not converged) when (146) is infeasible.
    full_step_test : FullStepTest
        How the full step's curvature test is evaluated (:class:`FullStepTest`).
    sx_iteration_max : int
        LOOPED: the iteration Function is SX up to this many variables N, MX above (the same
        operations: the answers agree bit for bit in the tests; the speed differs, see
        ``docs/allocation.md``).
    residual_extra_weights : tuple of float
        Further proximal passes of stage B after ``residual_weights``, each made only while the
        least-residual conditions (:func:`least_residual_met`) fail, and kept only if it lowers
        the residual (relative to the Gram scale, as ``residual_weights``).  Empty by default;
        ``allocate`` (``api.NUMERIC_OPTIONS``) and the closed-loop step (:func:`step_allocators`)
        use :data:`EXTRA_RESIDUAL_WEIGHTS` (``docs/allocation.md``).
    residual_polish_steps : int
        At most this many active-set steps (:func:`_polish_step`) finish stage B after its passes,
        each made only while the least-residual conditions fail and kept only if it lowers the
        residual.  0 by default; ``allocate`` and the closed-loop step use :data:`POLISH_STEPS`.
    """

    max_iterations: int = 20
    residual_iterations: int = 12
    tolerance: float = 1e-12
    feasibility_tolerance: float = 1e-8
    regularisation: float = 1e-12
    lm_factor: float = 1e-3
    residual_weights: tuple[float, ...] = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
    line_search_bisections: int = 8
    min_step: float = 2.0**-30
    max_step: float = 4.0
    best_effort: bool = True
    full_step_test: FullStepTest = FullStepTest.DIRECTIONAL
    sx_iteration_max: int = SX_BODY_MAX
    residual_extra_weights: tuple[float, ...] = ()
    residual_polish_steps: int = 0

    def __post_init__(self):
        try:
            object.__setattr__(self, "full_step_test", FullStepTest(self.full_step_test))
        except ValueError:
            choices = ", ".join(m.value for m in FullStepTest)
            raise InputError("options.full_step_test",
                             f"must be one of {choices}, got {self.full_step_test!r}") from None
        for name, least in (("max_iterations", 1), ("residual_iterations", 1), ("line_search_bisections", 1),
                            ("sx_iteration_max", 0), ("residual_polish_steps", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise InputError(f"options.{name}", f"must be an integer >= {least}, got {value!r}")
        for name in ("tolerance", "feasibility_tolerance", "regularisation", "min_step", "max_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise InputError(f"options.{name}", f"must be a number > 0, got {value!r}")
        if not self.min_step < 1 < self.max_step:
            raise InputError("options.min_step", "need min_step < 1 < max_step")
        if not (0 <= self.lm_factor):
            raise InputError("options.lm_factor", f"must be >= 0, got {self.lm_factor!r}")
        for name, may_be_empty in (("residual_weights", False), ("residual_extra_weights", True)):
            value = getattr(self, name)
            try:
                weights = tuple(float(e) for e in value)
            except (TypeError, ValueError):
                weights = None
            if weights is None or not (weights or may_be_empty) or any(not (e > 0) for e in weights):
                what = "numbers" if may_be_empty else "one or more numbers"
                raise InputError(f"options.{name}", f"must be {what} > 0, got {value!r}")
            object.__setattr__(self, name, weights)


@dataclass(frozen=True)
class DualAllocation:
    """The solution of (146) (or its best effort) as expressions of the inputs' type.

    Attributes
    ----------
    u : (N, 1)
        The allocation, inside the box exactly.
    warm : (warm_size(k), 1)
        Warm start for the next call.
    multipliers : (k, 1)
        λ of Bu = ν (unscaled): stationarity Wu − Bᵀλ − μ = 0 with μ the bound multipliers.
        In the best-effort case, the multipliers of Bu = p̂ (stage C; when C ran on the
        least-residual face, those of that problem, whose fixed components' μ have either sign).
    iterations : scalar
        Newton iterations made before convergence (A alone, or A + B + C).
    converged : scalar (0/1)
        Whether the stage that gave u converged.
    feasible : scalar (0/1)
        ‖Bu − ν‖ ≤ feasibility_tolerance·max(1, ‖ν‖).
    residual : scalar
        ‖Bu − ν‖₂ with the original (unscaled) B and ν.
    active_bounds : scalar
        Components at a bound (within 1e-7 of max(1, largest finite |bound|)).
    """

    u: Any
    warm: Any
    multipliers: Any
    iterations: Any
    converged: Any
    feasible: Any
    residual: Any
    active_bounds: Any


class _CasadiOps:
    """The operations of the algorithm on CasADi types (SX, MX, DM): CasADi's own."""

    mtimes, fmax, fmin, if_else, norm_2, dot = ca.mtimes, ca.fmax, ca.fmin, ca.if_else, ca.norm_2, ca.dot
    mmin, mmax, sqrt, fabs, diag = ca.mmin, ca.mmax, ca.sqrt, ca.fabs, ca.diag
    vertcat, logic_or, logic_and, logic_not, vec = ca.vertcat, ca.logic_or, ca.logic_and, ca.logic_not, ca.vec

    @staticmethod
    def zeros(n):
        return ca.DM.zeros(n, 1)

    @staticmethod
    def spd_solve(J, b, k: int):
        if isinstance(J, ca.MX):  # the same scalar operations as one SX call: one MX instruction, not ~90
            return _spd_solve_function(k)(J, b)
        return spd_solve(J, b, k)

    @staticmethod
    def clip(z, lower, upper):
        return ca.fmin(ca.fmax(z, lower), upper)

    @staticmethod
    def times(data, x):
        """B x (the unit-row B of ``data``)."""
        return ca.mtimes(data.B, x)

    @staticmethod
    def times_t(data, x):
        """Bᵀ x (the unit-row B of ``data``)."""
        return ca.mtimes(data.Bt, x)

    @staticmethod
    def column_norms(data, n2):
        """‖bⱼ‖ of the original B, from the unit-row B and the squared row norms n2."""
        return ca.sqrt(ca.mtimes((data.B * data.B).T, n2))

    @staticmethod
    def bound_span(lower, upper):
        """max(1, largest finite |bound|): the scale of the active-bound test."""
        finite_lo = ca.if_else(lower > -math.inf, ca.fabs(lower), 0.0)
        finite_up = ca.if_else(upper < math.inf, ca.fabs(upper), 0.0)
        return ca.fmax(1.0, ca.fmax(ca.mmax(finite_lo), ca.mmax(finite_up)))

    @staticmethod
    def gram(data, z):
        """B D W⁻¹ Bᵀ, D = diag(l < z < ū)."""
        return _CasadiOps.gram_masked(data, (z > data.lower) * (z < data.upper))

    @staticmethod
    def gram_masked(data, mask):
        """B D W⁻¹ Bᵀ, D = diag(mask)."""
        return ca.mtimes(data.B, data.Bt * ca.repmat(mask * data.w_inv, 1, data.B.size1()))

    @staticmethod
    def face_solve(G, norms, r, k: int):
        """:func:`_face_solve` (one SX call on MX)."""
        if isinstance(G, ca.MX):
            return _face_solve_function(k)(G, norms, r)
        return _face_solve(G, norms, r, k)

    @staticmethod
    def clipped_product(data, lam, z, plain: bool):
        """B clip(z, l, ū)."""
        return ca.mtimes(data.B, _clip(z, data.lower, data.upper))

    @staticmethod
    def scaled(s, w_inv):
        """s ⊙ w⁻¹ (a baked unit W⁻¹ is simplified away by CasADi itself)."""
        return s * w_inv

    @staticmethod
    def shape(x):
        return x.size1(), x.size2()

    @staticmethod
    def count(mask):
        return ca.sum1(mask)


#: vectors up to this size are "small" for :meth:`_NumpyOps.dot` (k-vectors; N-vectors are larger)
_SMALL = 64


class _NumpyOps:
    """The same operations on numpy arrays (vectors 1-D), named as CasADi's: the algorithm below is
    written once against either (:attr:`Loop.NUMPY`).

    The unit-row B is implicit here: ``data.B`` is the caller's matrix and the unit-row one is
    diag(``data.row_scale``) B (:func:`_numpy_unit_rows`), applied to the k-vectors and k × k
    matrices around each product -- no scaled copy of B, one memory pass less per call."""

    fmax, fmin, sqrt, fabs, diag = np.maximum, np.minimum, np.sqrt, np.abs, np.diag
    logic_or, logic_and, logic_not = np.logical_or, np.logical_and, np.logical_not
    mmin, mmax, zeros = np.min, np.max, np.zeros

    @staticmethod
    def mtimes(a, b):
        return a @ b

    @staticmethod
    def spd_solve(J, b, k: int):
        """Cholesky solve by LAPACK dposv (1 µs at k = 4; the entry-by-entry Cholesky on Python floats
        took 15-35 µs); if J is not numerically SPD, that Cholesky, whose NaN the caller sees."""
        _, x, info = _dposv(J, b)
        return x if info == 0 else spd_solve(_Rows(J.tolist()), b.tolist(), k, math.sqrt, np.array)

    @staticmethod
    def if_else(c, a, b):
        return (a if c else b) if np.ndim(c) == 0 else np.where(c, a, b)

    @staticmethod
    def norm_2(x):  # only ever of k-vectors (F, λ, ν): BLAS at that size is one call, unthreaded
        return math.sqrt(float(np.dot(x, x)))

    @staticmethod
    def dot(a, b):
        """aᵀb: BLAS ddot for k-vectors (one call); over N ``einsum``, not ddot (threaded OpenBLAS
        level-1 calls stall on a busy machine)."""
        return float(np.dot(a, b)) if a.size <= _SMALL else float(np.einsum("i,i->", a, b))

    @staticmethod
    def times(data, x):
        """B x of the unit-row B: diag(row_scale) (B x)."""
        return data.row_scale * (data.B @ x)

    @staticmethod
    def times_t(data, x):
        """Bᵀ x of the unit-row B: Bᵀ (row_scale ⊙ x)."""
        return data.Bt @ (data.row_scale * x)

    @staticmethod
    def column_norms(data, n2):
        """‖bⱼ‖ of the original B (``data.B`` is the original here; n2 unused)."""
        return np.sqrt(np.einsum("ij,ij->j", data.B, data.B))

    @staticmethod
    def bound_span(lower, upper):
        """max(1, largest finite |bound|) (bounds of 1 or N entries)."""
        span = 1.0
        for x, finite in ((lower, lower > -math.inf), (upper, upper < math.inf)):
            if x.size == 1:  # a uniform bound (allocate's scalars): a Python float, not a reduction
                span = max(span, abs(float(x[0]))) if finite[0] else span
            elif finite.any():
                span = max(span, float(np.max(np.abs(x[finite]))))
        return span

    @staticmethod
    def gram(data, z):
        """B D W⁻¹ Bᵀ, D = diag(l < z < ū): the all-free Gram matrix ``data.gram0`` less the columns
        at a bound when they are the fewer (the usual case once the box is active: a few k × k
        updates instead of a pass over B), else formed directly."""
        B, w_inv = data.B, data.w_inv
        bound = _bound(data, z)
        outer = np.multiply.outer(data.row_scale, data.row_scale)
        if data.gram0 is not None and 2 * bound.size <= z.size:
            Bb = B[:, bound]
            return data.gram0 - ((Bb if _unit(w_inv) else Bb * w_inv[bound]) @ Bb.T) * outer
        return _NumpyOps.gram_masked(data, (z > data.lower) * (z < data.upper), outer)

    @staticmethod
    def gram_masked(data, mask, outer=None):
        """B D W⁻¹ Bᵀ, D = diag(mask), formed directly (``outer``: row_scale ⊗ row_scale, if known)."""
        outer = np.multiply.outer(data.row_scale, data.row_scale) if outer is None else outer
        return _gemm_t(data.B * (mask if _unit(data.w_inv) else mask * data.w_inv), data.B) * outer

    @staticmethod
    def face_solve(G, norms, r, k: int):
        """:func:`_face_solve` by its SX Function, evaluated on numbers (the same operations)."""
        return np.asarray(_face_solve_function(k)(G, norms, r)).reshape(-1)

    @staticmethod
    def clipped_product(data, lam, z, plain: bool):
        """B clip(z, l, ū).  With z = W⁻¹Bᵀλ (``plain``: no proximal centre) it is
        B W⁻¹Bᵀλ − B_b (z_b − clip(z_b)) over the components b at a bound: ``data.gram0`` λ and a
        product with the few bound columns (when they are the fewer) instead of the clip and a
        matrix-vector product over all N."""
        if plain and data.gram0 is not None:
            bound = _bound(data, z)
            if 2 * bound.size <= z.size:
                zb = z[bound]
                excess = zb - np.clip(zb, _at(data.lower, bound), _at(data.upper, bound))
                return data.gram0 @ lam - data.row_scale * (data.B[:, bound] @ excess)
        return data.row_scale * (data.B @ np.clip(z, data.lower, data.upper))

    @staticmethod
    def scaled(s, w_inv):
        """s ⊙ w⁻¹, s itself when W = I (a pass over N saved)."""
        return s if _unit(w_inv) else s * w_inv

    @staticmethod
    def clip(z, lower, upper):  # one pass
        return np.clip(z, lower, upper)

    @staticmethod
    def vertcat(*xs):
        return np.concatenate([np.reshape(x, -1) for x in xs])

    @staticmethod
    def vec(x):
        return np.reshape(x, -1)

    @staticmethod
    def shape(x):
        return x.shape

    @staticmethod
    def count(mask):
        return np.count_nonzero(mask)


def _gemm_t(X, Y):
    """X Yᵀ for (k, N) C-ordered X, Y by BLAS dgemm on their (N, k) Fortran-ordered transposes:
    no copy, and not numpy's ``B @ B.T`` syrk path (5× slower here at N = 12 000)."""
    return _dgemm(1.0, X.T, Y.T, trans_a=True)


def _at(x, index):
    """x[index] for a vector of N entries, x itself for one entry (broadcast)."""
    return x if x.size == 1 else x[index]


#: (z, l, ū, indices of the components of z at a bound: z ≤ l or z ≥ ū) of the last z asked
#: about: with W = I, z is s itself (:meth:`_NumpyOps.scaled`), and the evaluation at λ and the
#: next direction's Gram matrix ask for the same set -- found once.  One tuple, read and replaced
#: whole (atomic under the GIL: concurrent calls at worst miss it); it holds its arrays, so an
#: identity test cannot match a new array
_LAST_BOUND: list = [(None, None, None, None)]


def _bound(data, z):
    """Indices of the components of z at a bound (numpy), reused for the same arrays."""
    last = _LAST_BOUND[0]
    if last[0] is z and last[1] is data.lower and last[2] is data.upper:
        return last[3]
    bound = np.flatnonzero((z <= data.lower) | (z >= data.upper))
    _LAST_BOUND[0] = (z, data.lower, data.upper, bound)
    return bound


def _unit(w_inv) -> bool:
    """W⁻¹ = I given as one number (numpy: allocate's uniform weights are broadcast)."""
    return w_inv.size == 1 and w_inv[0] == 1.0


@dataclass(frozen=True)
class _Data:
    """The unit-row problem shared by the stages."""

    B: Any  # (k, N), rows of unit norm (or zero); numpy: the caller's B (see row_scale)
    Bt: Any  # its transpose, formed once
    lower: Any
    upper: Any
    w_inv: Any
    gscale: Any  # max w⁻¹: scale of the unit-row Gram matrix
    k: int
    ops: Any = _CasadiOps  # _CasadiOps or _NumpyOps
    gram0: Any = None  # numpy: the unit-row B W⁻¹ Bᵀ with every column free (see _NumpyOps.gram)
    row_scale: Any = None  # numpy: (k,), the unit-row B is diag(row_scale) B (see _NumpyOps)


def _numpy_unit_rows(B, nu, w_inv):
    """:func:`_unit_rows` on numpy without the scaled copy of B: (ν scaled, the row scale, the
    squared row norms, gram0 = the unit-row B W⁻¹ Bᵀ).  B W⁻¹ Bᵀ is formed once per call by BLAS
    gemm (:func:`_gemm_t`); with W = I its diagonal gives the row norms (no pass of its own; with
    W ≠ I, B Bᵀ is formed for them and B W⁻¹ Bᵀ after it)."""
    G = _gemm_t(B, B)
    norms2 = np.diag(G).copy()
    scale = _row_scale(norms2, _NumpyOps)
    if not _unit(w_inv):
        G = _gemm_t(B * w_inv, B)
    return nu * scale, scale, norms2, G * np.multiply.outer(scale, scale)


def _clip(z, lower, upper, o=_CasadiOps):
    return o.clip(z, lower, upper)


def _evaluate(data: _Data, target, lam, options: DualOptions, eps=None, centre=None):
    """At λ: s = Bᵀλ, F(λ) = B u(λ) − target + ε⊙λ and the convergence test (u(λ) = clip(z),
    z = c + W⁻¹s, formed by the caller that needs it: :meth:`_CasadiOps.clipped_product`)."""
    o = data.ops
    s = o.times_t(data, lam)
    z = o.scaled(s, data.w_inv) if centre is None else centre + o.scaled(s, data.w_inv)
    F = o.clipped_product(data, lam, z, centre is None) - target
    F = F if eps is None else F + eps * lam
    tol = options.tolerance * (1.0 + o.norm_2(target)) + _ROUNDING * data.gscale * o.norm_2(lam)
    return s, F, o.norm_2(F) <= tol


def _newton_step(data: _Data, target, lam, s, F, options: DualOptions, eps=None, centre=None,
                 short_circuit: bool = False):
    """One semismooth Newton step on F(λ) = B u(λ) − target + ε⊙λ from (λ, s = Bᵀλ, F(λ)):
    returns (λ⁺, s⁺, F⁺, converged at λ⁺).  The one iteration of every backend (:class:`Loop`):
    :func:`_direction`; the full step's curvature test (:func:`_full_step`); then the full step
    (:func:`_kept`) or the line search along d (:func:`_searched`).

    ``eps`` is None for (146) or a (k, 1) vector (the proximal passes, whose least curvature
    ``mmin(eps)`` also scales the Levenberg–Marquardt term: there the multipliers are ≈ −r/ε and a
    δ ≫ ε would shrink every step to δ/ε of what is needed).

    ``short_circuit``: the line search is not evaluated when the full step passes (numpy: an
    ``if``); otherwise both are evaluated and the result selected (branch-free, UNROLLED).  LOOPED
    composes the same pieces as Functions (:meth:`_Looped._split_step`).
    """
    o = data.ops
    d = _direction(data, target, s, F, options, eps, centre)
    accept, aux = _full_step(data, target, lam, s, d, F, options, eps, centre)
    if short_circuit and o is _NumpyOps:
        if accept:
            return _kept(data, target, lam, d, aux, options, eps, centre)
        return _searched(data, target, lam, s, d, aux, options, eps, centre)
    if options.full_step_test is FullStepTest.DIRECTIONAL:  # one evaluation, at the selected step
        eps_v = 0.0 if eps is None else eps
        t = o.if_else(accept, 1.0, _line_search(aux, d, s, lam, target, eps_v, centre, data, options))
        return _finish(data, target, lam, d, t, options, eps, centre)
    kept = _kept(data, target, lam, d, aux, options, eps, centre)
    searched = _searched(data, target, lam, s, d, aux, options, eps, centre)
    return tuple(o.if_else(accept, x, y) for x, y in zip(kept, searched))


def _direction(data: _Data, target, s, F, options: DualOptions, eps=None, centre=None):
    """The Newton direction d of (B D W⁻¹Bᵀ + (ε + δ)I) d = −F."""
    o = data.ops
    w_inv = data.w_inv
    scale = 1.0 + o.norm_2(target)
    curvature = data.gscale if eps is None else o.mmin(eps)
    eps_v = 0.0 if eps is None else eps
    z = o.scaled(s, w_inv) if centre is None else centre + o.scaled(s, w_inv)
    nF = o.norm_2(F)
    delta = data.gscale * options.regularisation + curvature * options.lm_factor * nF / scale
    J = o.gram(data, z) + o.diag(eps_v + delta + o.zeros(data.k))
    return o.spd_solve(J, -F, data.k)


def _full_step(data: _Data, target, lam, s, d, F, options: DualOptions, eps=None, centre=None):
    """The strong Wolfe curvature test of the full step, |ψ'(1)| ≤ 0.1 ψ'(0) with
    ψ'(t) = −dᵀF(λ + t d) (:func:`_line_search`), and what the continuations need (``aux``).

    :class:`FullStepTest` says how ψ'(1) is computed: ``DIRECTIONAL`` from g = Bᵀd and s (aux = g,
    which the line search reuses); ``EVALUATED`` from the full step's own evaluation F(λ + d)
    (aux = (λ + d, s, F, converged) there, which :func:`_kept` returns as they are: an accepted
    step then costs one pass over N less than :func:`_finish` after the directional test).
    """
    o = data.ops
    if options.full_step_test is FullStepTest.EVALUATED:
        s1, F1, done1 = _evaluate(data, target, lam + d, options, eps, centre)
        return o.fabs(o.dot(d, F1)) <= 0.1 * (-o.dot(d, F)), (lam + d, s1, F1, done1)
    g = o.times_t(data, d)
    eps_v = 0.0 if eps is None else eps
    td, a, b = _line_terms(d, lam, target, eps_v, o)
    values = [g, s, td, a, b, data.lower, data.upper, data.w_inv] + ([] if centre is None else [centre])
    return o.fabs(_dpsi(1.0, values, o)) <= 0.1 * (-o.dot(d, F)), g


def _kept(data: _Data, target, lam, d, aux, options: DualOptions, eps=None, centre=None):
    """The full step λ + d and (s, F, converged) there."""
    if options.full_step_test is FullStepTest.EVALUATED:
        return tuple(aux)
    return _finish(data, target, lam, d, 1.0, options, eps, centre)


def _searched(data: _Data, target, lam, s, d, aux, options: DualOptions, eps=None, centre=None):
    """When the full step fails its test: the step t of :func:`_line_search` along d, then
    :func:`_finish`."""
    g = aux if options.full_step_test is FullStepTest.DIRECTIONAL else data.ops.times_t(data, d)
    eps_v = 0.0 if eps is None else eps
    t = _line_search(g, d, s, lam, target, eps_v, centre, data, options)
    return _finish(data, target, lam, d, t, options, eps, centre)


def _finish(data: _Data, target, lam, d, t, options: DualOptions, eps=None, centre=None):
    """λ⁺ = λ + t d and (s, F, converged) there."""
    lam_next = lam + t * d
    s_next, F_next, done = _evaluate(data, target, lam_next, options, eps, centre)
    return lam_next, s_next, F_next, done


class Loop(str, Enum):
    """How the Newton iterations of :func:`dual_allocation` enter the graph (the same iteration,
    :func:`_newton_step`, and the same stages either way; the answers agree to rounding).

    - ``UNROLLED``: every iteration inlined, frozen with ``if_else`` once converged.  Plain
      expressions: works on SX, MX and DM and can be ``expand()``ed and ``map``ped, but the graph
      grows with the iteration count and (on SX) with N, and every iteration is always computed.
    - ``LOOPED``: one iteration is a Function (SX pieces up to ``options.sx_iteration_max`` variables,
      else MX; the line search behind a short-circuit ``if_else``); the iterations are nested
      ``Function.if_else`` calls (:meth:`_Looped.chain`), so that once converged the remaining ones
      are skipped in one test, and stages B and C are skipped when stage A meets (146).  MX only; the graph size does not depend on N or on
      the iteration counts' cost, so it compiles in seconds (:func:`dual_function` with JIT).
    - ``NUMPY``: the same functions on numpy arrays (the products through BLAS), a Python loop that
      stops at convergence, the bisection run only when the full step fails, and stages B and C
      only when stage A does not meet (146).  For large N, where per-element speed decides.
    """

    UNROLLED = "unrolled"
    LOOPED = "looped"
    NUMPY = "numpy"


class _Unrolled:
    """Every iteration inlined (:attr:`Loop.UNROLLED`)."""

    def newton(self, data: _Data, target, lam, n: int, options: DualOptions, eps=None, centre=None):
        """n frozen-after-convergence iterations: (λ, u(λ), iterations before convergence, converged)."""
        o = data.ops
        s, F, done = _evaluate(data, target, lam, options, eps, centre)
        count = 0
        for _ in range(n):
            lam1, s1, F1, done1 = _newton_step(data, target, lam, s, F, options, eps, centre)
            lam, s, F = o.if_else(done, lam, lam1), o.if_else(done, s, s1), o.if_else(done, F, F1)
            count = count + (1 - done)
            done = o.logic_or(done, done1)
        z = s * data.w_inv if centre is None else centre + s * data.w_inv
        return lam, _clip(z, data.lower, data.upper, o), count, done

    def unless(self, skip, block, *args):
        """``block(*args)``, always evaluated (the caller selects its result with ``if_else``)."""
        return block(*args)

    def repeat(self, block, n: int, done, state: tuple, params: tuple) -> tuple:
        """Up to n ``block(*state, *params) -> (*state, done)``, the state frozen once done."""
        o = _CasadiOps
        for _ in range(n):
            *new, done_next = block(*state, *params)
            state = tuple(o.if_else(done, a, b) for a, b in zip(state, new))
            done = o.logic_or(done, done_next)
        return state


class _Numeric:
    """Numbers in Python, stopping at convergence (:attr:`Loop.NUMPY`)."""

    def __init__(self, k: int, N: int):
        self.k, self.N = k, N

    def newton(self, data: _Data, target, lam, n: int, options: DualOptions, eps=None, centre=None):
        """At most n iterations: (λ, u(λ), iterations made, converged)."""
        s, F, done = _evaluate(data, target, lam, options, eps, centre)
        count = 0
        while count < n and not done:
            lam, s, F, done = _newton_step(data, target, lam, s, F, options, eps, centre, short_circuit=True)
            count += 1
        z = _NumpyOps.scaled(s, data.w_inv) if centre is None else centre + _NumpyOps.scaled(s, data.w_inv)
        return lam, _clip(z, data.lower, data.upper, _NumpyOps), count, bool(done)

    def unless(self, skip, block, *args):
        """``block(*args)`` unless ``skip`` (zeros then, as :meth:`_Looped.unless`)."""
        if skip:
            return np.zeros(self.N), np.zeros(self.k), np.zeros(self.k), 0, True
        return block(*args)

    def repeat(self, block, n: int, done, state: tuple, params: tuple) -> tuple:
        """Up to n ``block(*state, *params) -> (*state, done)``, stopping once done."""
        for _ in range(n):
            if done:
                break
            *state, done = block(*state, *params)
        return tuple(state)


def _signature(args) -> tuple:
    """The shapes and sparsities of MX arguments: with the block, what a built Function is cached by."""
    return tuple((a.size1(), a.size2(), a.sparsity().hash()) for a in args)


class _Looped:
    """One iteration Function, called per iteration and skipped once converged (:attr:`Loop.LOOPED`).

    ``w_inv`` given (a DM) is baked into the iteration Functions (the closed-loop step, whose
    weights are fixed); None makes it an input.
    """

    def __init__(self, k: int, N: int, options: DualOptions, w_inv=None):
        self.k, self.N, self.options, self.w_inv = k, N, options, w_inv
        self._steps, self._chains, self._unless = {}, {}, {}

    def chain(self, proximal: bool, n: int) -> ca.Function:
        """``(done, acc, B, Bᵀ, target, lo, hi[, w⁻¹][, centre, ε]) -> acc``, acc = [λ; s; F; count;
        done]: up to n Newton steps, each made unless ``done`` -- as nested Functions, iteration j
        calling iteration j + 1 (``Function.if_else``), so that once converged the rest is skipped
        in one test instead of n tests and copies of acc (the same steps and the same numbers)."""
        if (proximal, n) not in self._chains:
            step = self._step(proximal)
            mx = [ca.MX.sym(f"in{j}", step.sparsity_in(j)) for j in range(step.n_in())]
            keep = ca.Function(step.name() + "_done", mx, [mx[0]])
            rest = None
            for j in range(n, 0, -1):  # built from the last iteration back
                acc = step(*mx)
                out = acc if rest is None else rest(acc[-1], acc, *mx[1:])
                run = ca.Function(f"{step.name()}_{j}", mx, [out])
                rest = ca.Function.if_else(f"{step.name()}_{j}_unless_done", keep, run)
            self._chains[(proximal, n)] = rest
        return self._chains[(proximal, n)]

    def _step(self, proximal: bool) -> ca.Function:
        """``(acc, B, Bᵀ, target, lo, hi[, w⁻¹][, centre, ε]) -> acc``: one Newton step."""
        if proximal in self._steps:
            return self._steps[proximal]
        k, N = self.k, self.N
        S = ca.SX if N <= self.options.sx_iteration_max else ca.MX
        acc = S.sym("acc", 2 * k + N + 2)
        B, Bt, target = S.sym("B", k, N), S.sym("Bt", N, k), S.sym("target", k)
        lo, hi = S.sym("lo", N), S.sym("hi", N)
        ins = [acc, B, Bt, target, lo, hi]
        if self.w_inv is None:
            w_inv = S.sym("w_inv", N)
            ins.append(w_inv)
            gscale = ca.mmax(w_inv)
        else:
            w_inv = self.w_inv
            gscale = float(ca.mmax(w_inv))
        centre = eps = None
        if proximal:
            centre, eps = S.sym("centre", N), S.sym("eps", k)
            ins += [centre, eps]
        # SX reads B alone (Bᵀ is the same numbers: a second input would only add loads); MX takes
        # the transpose formed once outside the iterations
        data = _Data(B, B.T if S is ca.SX else Bt, lo, hi, w_inv, gscale, k)
        lam, s, F, count = acc[:k], acc[k : k + N], acc[k + N : 2 * k + N], acc[2 * k + N]
        name = "dual_prox_iteration" if proximal else "dual_iteration"
        self._steps[proximal] = self._split_step(S, name, ins, data, target, lam, s, F, count, eps, centre)
        return self._steps[proximal]

    def _split_step(self, S, name, ins, data: _Data, target, lam, s, F, count, eps, centre) -> ca.Function:
        """:func:`_newton_step` as an MX Function of pieces built from ``S`` (SX: cheap scalar
        instructions; MX: vector operations), so that the line search is skipped when the full
        step passes: the direction and the test (:func:`_direction`, :func:`_full_step`), then
        ``Function.if_else``: :func:`_kept` or :func:`_searched`, from the same inputs."""
        k, N, opts = self.k, self.N, self.options
        d = _direction(data, target, s, F, opts, eps, centre)
        accept, aux = _full_step(data, target, lam, s, d, F, opts, eps, centre)
        aux = ca.vertcat(*aux) if isinstance(aux, tuple) else aux
        pre = ca.Function(name + "_direction", ins, [d, aux, accept])
        d_in, aux_in = S.sym("d", k), S.sym("aux", aux.sparsity())
        if opts.full_step_test is FullStepTest.EVALUATED:
            aux_t = (aux_in[:k], aux_in[k : k + N], aux_in[k + N : 2 * k + N], aux_in[2 * k + N])
        else:
            aux_t = aux_in
        branches = []
        for label, (lam1, s1, F1, done1) in [
                ("_full_step", _kept(data, target, lam, d_in, aux_t, opts, eps, centre)),
                ("_line_search", _searched(data, target, lam, s, d_in, aux_t, opts, eps, centre))]:
            branches.append(ca.Function(name + label, ins + [d_in, aux_in],
                                        [ca.vertcat(lam1, s1, F1, count + 1, done1)]))
        choose = ca.Function.if_else(name + "_step", *branches)
        mx = [ca.MX.sym(f"in{j}", i.sparsity()) for j, i in enumerate(ins)]
        dM, auxM, acceptM = pre(*mx)
        return ca.Function(name, mx, [choose(acceptM, *mx, dM, auxM)])

    def newton(self, data: _Data, target, lam, n: int, options: DualOptions, eps=None, centre=None):
        """n iterations, each skipped once converged: (λ, u(λ), iterations before convergence, converged)."""
        k, N = self.k, self.N
        s, F, done = _evaluate(data, target, lam, options, eps, centre)
        acc = ca.vertcat(lam, s, F, 0, done)
        params = [data.B, data.Bt, target, data.lower, data.upper]
        params += [data.w_inv] if self.w_inv is None else []
        params += [] if eps is None else [centre, eps]
        acc = self.chain(eps is not None, n)(acc[-1], acc, *params)
        lam, s = acc[:k], acc[k : k + N]
        z = s * data.w_inv if centre is None else centre + s * data.w_inv
        return lam, _clip(z, data.lower, data.upper), acc[2 * k + N], acc[-1]

    def repeat(self, block, n: int, done, state: tuple, params: tuple) -> tuple:
        """Up to n ``block(*state, *params) -> (*state, done)``, skipped once done: n calls of one
        ``Function.if_else`` of the block (the graph and a JIT's C code hold the block once; a
        skipped call copies the state)."""
        args = (*state, *params)
        key = ("repeat", block, _signature(args))
        if key not in self._unless:
            syms = [ca.MX.sym(f"a{i}", a.sparsity()) for i, a in enumerate(args)]
            step = ca.Function(block.__name__, syms, [ca.MX(x) for x in block(*syms)])
            keep = ca.Function(block.__name__ + "_done", syms, syms[: len(state)] + [ca.MX(1)])
            self._unless[key] = ca.Function.if_else(block.__name__ + "_unless_done", keep, step)
        f = self._unless[key]
        for _ in range(n):
            *state, done = f(done, *state, *params)
        return tuple(state)

    def unless(self, skip, block, *args):
        """``block(*args)`` as a Function, not evaluated when ``skip`` holds (zeros then).  One
        Function per block (and argument shapes), called again by later calls: the polish's 40
        steps are 40 calls of one Function, not 40 copies of it (in a JIT's C code too)."""
        key = (block, _signature(args))
        if key not in self._unless:
            syms = [ca.MX.sym(f"a{i}", a.sparsity()) for i, a in enumerate(args)]
            outs = [ca.MX(o) for o in block(*syms)]
            name = getattr(block, "__name__", "block")
            run = ca.Function(name, syms, outs)
            zeros = ca.Function(name + "_skipped", syms, [ca.MX.zeros(o.sparsity()) for o in outs])
            self._unless[key] = ca.Function.if_else(name + "_unless", zeros, run)
        return self._unless[key](skip, *args)


class _Rows:
    """Nested lists indexed as ``J[i, j]``."""

    def __init__(self, rows):
        self.rows = rows

    def __getitem__(self, ij):
        return self.rows[ij[0]][ij[1]]


def spd_solve(J, b, k: int, sqrt=ca.sqrt, stack=lambda x: ca.vertcat(*x)):
    """Solve J x = b for a small (k × k) SPD J by a Cholesky factorisation written out entry by
    entry (identical on SX, MX and DM, and expandable: no linear-solver plugin; on floats for
    numpy): the Newton system ``(B D W⁻¹Bᵀ + (ε + δ)I) d = −F`` on the dual of (146), and the
    damped Gram system ``(B W⁻¹Bᵀ + δI) λ = ν`` of the pseudo-inverse (145)."""
    L = [[None] * k for _ in range(k)]
    for j in range(k):
        acc = J[j, j] - sum(L[j][m] * L[j][m] for m in range(j)) if j else J[j, j]
        L[j][j] = sqrt(acc)
        for i in range(j + 1, k):
            acc = J[i, j] - sum(L[i][m] * L[j][m] for m in range(j)) if j else J[i, j]
            L[i][j] = acc / L[j][j]
    y = [None] * k
    for i in range(k):
        y[i] = (b[i] - sum(L[i][m] * y[m] for m in range(i))) / L[i][i] if i else b[i] / L[i][i]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum(L[m][i] * x[m] for m in range(i + 1, k))) / L[i][i] if i < k - 1 else y[i] / L[i][i]
    return stack(x)


@lru_cache(maxsize=8)
def _spd_solve_function(k: int) -> ca.Function:
    """:func:`spd_solve` as an SX Function ``(J, b) -> x`` (the MX iteration's k × k solve)."""
    J, b = ca.SX.sym("J", k, k), ca.SX.sym("b", k)
    return ca.Function(f"spd_solve_{k}", [J, b], [spd_solve(J, b, k)])


#: cyclic Jacobi sweeps of :func:`_face_solve` (k ≤ 6: converged to rounding in 4 to 6)
JACOBI_SWEEPS = 8
#: an eigenvalue λᵢ of the face's Gram matrix G counts as zero when λᵢ ≤ this·vᵢᵀ diag(G) vᵢ
FACE_RANK_TOLERANCE = 1e-14


def _jacobi_sweep(A, V, k: int):
    """One cyclic sweep of Jacobi rotations on the symmetric A (lists of k lists), accumulated into
    V; branch-free (a rotation whose off-diagonal entry is negligible is the identity)."""
    A = [list(row) for row in A]
    V = [list(row) for row in V]
    for p in range(k - 1):
        for q in range(p + 1, k):
            apq = A[p][q]
            skip = ca.fabs(apq) <= 1e-18 * ca.sqrt(ca.fabs(A[p][p] * A[q][q])) + 1e-300
            theta = (A[q][q] - A[p][p]) / (2.0 * ca.if_else(skip, 1.0, apq))
            t = ca.if_else(theta >= 0, 1.0, -1.0) / (ca.fabs(theta) + ca.sqrt(theta * theta + 1.0))
            t = ca.if_else(skip, 0.0, t)
            c = 1.0 / ca.sqrt(t * t + 1.0)
            sn = t * c
            for row in range(k):
                arp, arq = A[row][p], A[row][q]
                A[row][p], A[row][q] = c * arp - sn * arq, sn * arp + c * arq
            for col in range(k):
                apc, aqc = A[p][col], A[q][col]
                A[p][col], A[q][col] = c * apc - sn * aqc, sn * apc + c * aqc
            for row in range(k):
                vrp, vrq = V[row][p], V[row][q]
                V[row][p], V[row][q] = c * vrp - sn * vrq, sn * vrp + c * vrq
    return A, V


@lru_cache(maxsize=8)
def _jacobi_sweeps_function(k: int) -> ca.Function:
    """``JACOBI_SWEEPS`` sweeps as one SX sweep Function folded (a loop in the graph and in C)."""
    A, V = ca.SX.sym("A", k, k), ca.SX.sym("V", k, k)
    A1, V1 = _jacobi_sweep([[A[i, j] for j in range(k)] for i in range(k)],
                           [[V[i, j] for j in range(k)] for i in range(k)], k)
    sweep = ca.Function(f"jacobi_sweep_{k}", [ca.vertcat(ca.vec(A), ca.vec(V))],
                        [ca.vertcat(ca.vec(ca.blockcat(A1)), ca.vec(ca.blockcat(V1)))])
    return sweep.fold(JACOBI_SWEEPS)


def _face_solve(Gs, norms, r, k: int, sweeps=None):
    """y with G y = P r, the least-squares solution of the face's system: G = S Gs S (Gs the unit-row
    B D W⁻¹ Bᵀ of the face's columns, S = diag(``norms``), the original rows), P the orthogonal
    projection onto range(G); then Bᵀy (on the face) is the least-norm step to the face's least
    residual.  G is decomposed by cyclic Jacobi rotations (``JACOBI_SWEEPS``, branch-free): on a
    graded G (rows of B differ in norm by 10³ and more) Jacobi keeps the small eigenvalues'
    relative accuracy (Demmel & Veselić 1992), which a Cholesky of G + δI or a tridiagonal
    eigensolver does not; an eigenvalue is zero below ``FACE_RANK_TOLERANCE`` relative to the
    diagonal's weight on its eigenvector (rank-deficient faces are the usual case: a face of the
    least residual has fewer than k columns).  ``sweeps``: the folded sweeps Function (the MX and
    numeric path, :func:`_face_solve_function`), else the sweeps inlined (SX)."""
    A = [[norms[i] * Gs[i, j] * norms[j] for j in range(k)] for i in range(k)]
    diag0 = [A[i][i] for i in range(k)]
    V = [[1.0 if i == j else 0.0 for j in range(k)] for i in range(k)]
    if sweeps is None:
        for _ in range(JACOBI_SWEEPS):
            A, V = _jacobi_sweep(A, V, k)
    else:
        out = sweeps(ca.vertcat(ca.vec(ca.blockcat(A)), ca.vec(ca.blockcat(V))))
        A = [[out[i + j * k] for j in range(k)] for i in range(k)]
        V = [[out[k * k + i + j * k] for j in range(k)] for i in range(k)]
    y = [0.0] * k
    for i in range(k):
        lam = A[i][i]
        weight = sum(V[j][i] * V[j][i] * diag0[j] for j in range(k))
        keep = lam > FACE_RANK_TOLERANCE * weight
        coef = ca.if_else(keep, sum(V[j][i] * r[j] for j in range(k)) / ca.if_else(keep, lam, 1.0), 0.0)
        y = [y[j] + coef * V[j][i] for j in range(k)]
    return ca.vertcat(*y)


@lru_cache(maxsize=8)
def _face_solve_function(k: int) -> ca.Function:
    """:func:`_face_solve` as one Function ``(Gs, norms, r) -> y`` (MX: the sweeps folded)."""
    G, norms, r = ca.MX.sym("Gs", k, k), ca.MX.sym("norms", k), ca.MX.sym("r", k)
    return ca.Function(f"face_solve_{k}", [G, norms, r], [_face_solve(G, norms, r, k, _jacobi_sweeps_function(k))])


def _polish_step(data: _Data, target, n2, col_norms, u, tolerance: float = LEAST_RESIDUAL_TOLERANCE):
    """One step of the active-set finish of stage B (after the proximal passes): a step of
    bounded-variable least squares (BVLS, Stark & Parker 1995) on min ‖Bu − ν‖ over the box, from
    u in the box.  The face is the free components of u; when the face's least-squares conditions
    hold (|gⱼ| ≤ tolerance·‖r‖·‖bⱼ‖ there, g = Bᵀr, as :func:`least_residual_met`), the bound
    component that violates its sign condition most (|gⱼ|/‖bⱼ‖) joins it; the step goes to the
    face's least residual (:func:`_face_solve`, least-norm in W), cut at the first bound reached
    (which is then set exactly).  Returns the new u (in the box)."""
    o = data.ops
    norms = o.sqrt(n2)
    r_s, g, res2 = _residual_gradient(data, target, n2, u)
    r, nr = norms * r_s, o.sqrt(res2)  # the residual on the original rows
    at_up, at_lo = u >= data.upper, u <= data.lower
    free = o.logic_not(o.logic_or(at_up, at_lo))
    face_met = o.count(free * (o.fabs(g) > tolerance * nr * col_norms)) == 0
    wrong = o.if_else(at_up, o.fmax(-g, 0.0), o.if_else(at_lo, o.fmax(g, 0.0), 0.0)) / o.fmax(col_norms, 1e-300)
    worst = o.mmax(wrong)
    enter = face_met * (worst > tolerance * nr) * (wrong >= worst)
    mask = o.logic_or(free, enter)
    y = o.face_solve(o.gram_masked(data, mask), norms, r, data.k)
    delta = mask * o.scaled(o.times_t(data, norms * y), data.w_inv)
    pos, neg = delta > 0, delta < 0
    safe = o.if_else(o.logic_or(pos, neg), delta, 1.0)
    ratio = o.if_else(pos, (data.upper - u) / safe, o.if_else(neg, (data.lower - u) / safe, math.inf))
    t = o.fmin(1.0, o.mmin(ratio))
    block = ratio <= t
    u_new = o.if_else(block * pos, data.upper, o.if_else(block * neg, data.lower, u + t * delta))
    return o.clip(u_new, data.lower, data.upper)


def _line_search(g, d, s, lam, target, eps_v, centre, data: _Data, options: DualOptions):
    """Step t along d maximising ψ(t) = q(λ + t d), once the full step has failed its test.

    ψ is concave and piecewise quadratic, ψ'(t) = −dᵀF(λ + t d) = dᵀtarget − gᵀu(t) − εdᵀ(λ + t d)
    (g = Bᵀd, O(N) per evaluation).  The full step t = 1 is taken when |ψ'(1)| ≤ 0.1 ψ'(0) (a
    strong Wolfe curvature test, :func:`_full_step_passes`); otherwise the root of ψ' is bracketed
    by bisection on a logarithmic scale between ``min_step`` and ``max_step`` and interpolated
    linearly (ψ' is piecewise linear).  Landing near the maximiser (rather than backtracking from a
    step that can be many orders too long when few components are free) is what makes the
    iteration robust for the ill-conditioned proximal passes.
    """
    o = data.ops
    td, a, b = _line_terms(d, lam, target, eps_v, o)
    values = [g, s, td, a, b, data.lower, data.upper, data.w_inv] + ([] if centre is None else [centre])
    return _bisection(values, options, o)


def _line_terms(d, lam, target, eps_v, o):
    """dᵀtarget, ε dᵀλ, ε dᵀd: the affine part of ψ'."""
    return o.dot(d, target), o.dot(eps_v * d, lam), o.dot(eps_v * d, d)


def _dpsi(t, values, o):
    """ψ'(t); ``values`` = [g, s, dᵀtarget, εdᵀλ, εdᵀd, l, ū, w⁻¹(, centre)]."""
    g, s, td, a, b, lo, up, w_inv = values[:8]
    z = o.scaled(s + t * g, w_inv)  # (a pass saved on numpy with W = I; the same expression on CasADi)
    z = z if len(values) == 8 else values[8] + z
    return td - o.dot(g, _clip(z, lo, up, o)) - a - t * b


def _bisection(values, options: DualOptions, o):
    """The root of ψ' bracketed on a log scale in [min_step, max_step], interpolated linearly."""
    t_lo, t_hi = options.min_step, options.max_step
    p_lo, p_hi = _dpsi(t_lo, values, o), _dpsi(t_hi, values, o)
    tl, th, pl, ph = t_lo, t_hi, p_lo, p_hi
    for _ in range(options.line_search_bisections):
        tm = o.sqrt(tl * th)
        pm = _dpsi(tm, values, o)
        up_ = pm >= 0
        tl, pl = o.if_else(up_, tm, tl), o.if_else(up_, pm, pl)
        th, ph = o.if_else(up_, th, tm), o.if_else(up_, ph, pm)
    t_int = tl + (th - tl) * pl / o.fmax(pl - ph, 1e-300)
    return o.if_else(p_hi >= 0, t_hi, o.if_else(p_lo < 0, t_lo, t_int))


def _unit_rows(B, nu):
    """(B and ν with rows scaled to unit norm, the scale, the squared row norms): CasADi
    (numpy: :func:`_numpy_unit_rows`)."""
    norms2 = ca.sum2(B * B)
    scale = _row_scale(norms2)
    return B * ca.repmat(scale, 1, B.size2()), nu * scale, scale, norms2


def _row_scale(norms2, o=_CasadiOps):
    """1/‖b_i‖, 0 for a row of norm ≤ ROW_TOLERANCE (its demand dropped)."""
    norms = o.sqrt(norms2)
    return o.if_else(norms > ROW_TOLERANCE, 1.0 / o.fmax(norms, ROW_TOLERANCE), 0.0)


def dual_allocation(B, nu, lower, upper, w_inv, warm, options: DualOptions = DualOptions(),
                    loop: Loop = Loop.UNROLLED) -> DualAllocation:
    """Solve (146) with W = diag(1 / w_inv), or give its best effort; CasADi expressions.

    Parameters
    ----------
    B : (k, N) SX, MX or DM (numpy arrays with ``loop=Loop.NUMPY``)
    nu : (k, 1)
    lower, upper : (N, 1)
        Bounds l, ū (may be ±inf; l ≤ ū).
    w_inv : (N, 1)
        Diagonal of W⁻¹ (positive); a DM is baked into the LOOPED iteration Functions.
    warm : (warm_size(k), 1)
        ``DualAllocation.warm`` of the previous call, or zeros.
    options : DualOptions
    loop : Loop
        UNROLLED (any CasADi type), LOOPED (MX inputs) or NUMPY (arrays); see :class:`Loop`.

    Returns
    -------
    DualAllocation
        Expressions of the inputs' type (DM in, DM out).
    """
    loop = Loop(loop)
    o = _NumpyOps if loop is Loop.NUMPY else _CasadiOps
    if o is _NumpyOps:
        B, nu, lower, upper, w_inv, warm = (np.asarray(x, float) for x in (B, nu, lower, upper, w_inv, warm))
        nu, warm = nu.reshape(-1), warm.reshape(-1)
        # bounds and weights stay of size 1 when uniform: numpy broadcasts them (fewer memory passes)
        lower, upper, w_inv = (np.reshape(x, -1) for x in (lower, upper, w_inv))
    k, N = o.shape(B)
    n_warm = warm.size if o is _NumpyOps else warm.numel()
    if n_warm != warm_size(k):
        raise ValueError(f"warm has {n_warm} entries, warm_size({k}) = {warm_size(k)}")
    if loop is Loop.LOOPED:
        runner = _Looped(k, N, options, w_inv if isinstance(w_inv, ca.DM) else None)
    elif loop is Loop.NUMPY:
        runner = _Numeric(k, N)
    else:
        runner = _Unrolled()
    w_inv = o.vec(w_inv)
    lower, upper = o.vec(lower), o.vec(upper)
    if o is _NumpyOps:  # B itself, its rows scaled implicitly (_NumpyOps)
        Bs, (nus, scale, norms2, gram0) = B, _numpy_unit_rows(B, nu, w_inv)
        row_scale = scale
    else:
        (Bs, nus, scale, norms2), gram0, row_scale = _unit_rows(B, nu), None, None
    data = _Data(Bs, Bs.T, lower, upper, w_inv, o.mmax(w_inv), k, o, gram0, row_scale)
    lam0, mu0 = warm[:k], warm[k : 2 * k]

    # A: (146) itself
    lam_a, u_a, it_a, conv_a = runner.newton(data, nus, lam0, options.max_iterations, options)
    if not options.best_effort:
        return _result(B, nu, lower, upper, u_a, lam_a, o.vertcat(lam_a, mu0), it_a, conv_a, scale, options, o)
    # B: least residual ‖Bu − ν‖ (original rows: weight 1/‖b_i‖² on the unit rows) by proximal
    # passes of decreasing ε; y = ε⊙μ ≈ −r is what carries over between passes and calls
    baked = isinstance(w_inv, (ca.DM, np.ndarray))

    def stage_data(Bs, lower, upper, *w):
        """The unit-row problem of the best effort's stages (from their Function's inputs in LOOPED)."""
        wi = w_inv if baked else w[0]
        return _Data(Bs, Bs.T, lower, upper, wi, o.mmax(wi), k, o, gram0, row_scale)

    def proximal_pass(Bs, nus, lower, upper, lam, centre, eps, *w):
        """One extra proximal pass of stage B from ``centre`` (a Function of its own in LOOPED)."""
        return runner.newton(stage_data(Bs, lower, upper, *w), nus, lam, options.residual_iterations, options, eps,
                             centre)

    def polish(u, res, it, met, Bs, nus, lower, upper, n2, cn, nu_norm, *w):
        """One active-set step of stage B and its acceptance (``runner.repeat``'s block): the new
        (u, ‖r‖², iterations, conditions met) and whether the steps end."""
        dp = stage_data(Bs, lower, upper, *w)
        u_p = _polish_step(dp, nus, n2, cn, u)
        _, g_p, res_p = _residual_gradient(dp, nus, n2, u_p)
        better = res_p <= res + _POLISH_ROUNDING * o.sqrt(res) * nu_norm
        met_p = _conditions_met(dp, g_p, res_p, cn, u_p)
        return (o.if_else(better, u_p, u), o.if_else(better, res_p, res), it + 1, o.if_else(better, met_p, met),
                o.logic_or(o.logic_not(better), met_p))

    def on_face(Bs, nus, p_hat, lower, upper, u, n2, cn, lam, *w):
        """Stage C on the face of the least residual u (:func:`_least_residual_face`; a Function
        of its own in LOOPED)."""
        face = _least_residual_face(stage_data(Bs, lower, upper, *w), nus, n2, cn, u)
        return runner.newton(stage_data(Bs, *face, *w), p_hat, lam, options.max_iterations, options)

    def best_effort(Bs, nus, lower, upper, norms2, scale, lam0, mu0, *w):
        n2 = norms2 * (scale > 0)
        omega = o.if_else(scale > 0, o.mmax(n2) / o.fmax(n2, 1e-300), 1.0)
        d = stage_data(Bs, lower, upper, *w)
        centre = o.zeros(N)
        y, it_b, conv_b = mu0, 0, 1
        for weight in options.residual_weights:
            eps = weight * d.gscale * omega
            mu, u_b, it_pass, conv_b = runner.newton(d, nus, y / eps, options.residual_iterations, options, eps,
                                                     centre)
            centre = u_b
            y = eps * mu
            it_b = it_b + it_pass
        if options.residual_extra_weights:
            cn, res_b = o.column_norms(d, n2), _residual2(d, nus, n2, u_b)
        stop = False
        for weight in options.residual_extra_weights:
            # a pass only while u_b is not the least residual; kept only if it lowers the residual
            # (its rounding, ~1e-16‖r‖/ε, can otherwise undo an answer already exact), else the last
            stop = o.logic_or(stop, least_residual_met(d, nus, n2, cn, u_b))
            if o is _NumpyOps and stop:
                break
            eps = weight * d.gscale * omega
            mu, u_e, it_pass, conv_e = runner.unless(stop, proximal_pass, Bs, nus, lower, upper, y / eps, u_b, eps,
                                                     *w)
            res_e = _residual2(d, nus, n2, u_e)
            better = o.if_else(stop, 0, res_e < res_b)
            u_b, y, conv_b = o.if_else(better, u_e, u_b), o.if_else(better, eps * mu, y), o.if_else(better, conv_e, conv_b)
            res_b = o.if_else(better, res_e, res_b)
            it_b = it_b + o.if_else(stop, 0, it_pass)
            stop = o.logic_or(stop, o.if_else(better, 0, 1))
        if options.residual_polish_steps:
            # the active-set finish: steps while u_b is not the least residual, each kept unless
            # it raises the residual by more than its rounding (near feasibility ‖r‖ ≪ ‖ν‖, and
            # r = ν − Bu carries ~1e-16‖ν‖: a refinement on the same face can come out 1e-13
            # higher relative); a step not kept ends them.  conv_b: u_b meets the conditions
            if not options.residual_extra_weights:
                cn, res_b = o.column_norms(d, n2), _residual2(d, nus, n2, u_b)
            met = least_residual_met(d, nus, n2, cn, u_b)
            nu_norm = o.sqrt(o.dot(n2 * nus, nus))
            u_b, res_b, it_b, conv_b = runner.repeat(polish, options.residual_polish_steps, met,
                                                     (u_b, res_b, it_b, met),
                                                     (Bs, nus, lower, upper, n2, cn, nu_norm, *w))
        p_hat = o.times(d, u_b)
        # C: least energy among the least-residual inputs
        lam_c, u_c, it_c, conv_c = runner.newton(d, p_hat, lam0, options.max_iterations, options)
        if options.residual_polish_steps:
            # kept only if it keeps the least residual: with p̂ on the boundary of the box's image the
            # dual has no maximiser, λ grows, and the test's rounding term (∝ ‖λ‖) can pass a u
            # whose residual is 1e-8 above u_b's (a vertex of the least residual, at U = 5 in
            # thesis-3.4); then stage C again, on u_b's face, where it is exact
            conv_c = o.logic_and(conv_c, _residual2(d, nus, n2, u_c) <= res_b * (1.0 + STAGE_C_RESIDUAL))
        if options.residual_polish_steps and not (o is _NumpyOps and conv_c):
            # not converged (p̂ on the boundary: the dual has no maximiser), again on u_b's face,
            # from λ = 0: λ0 is the previous call's, which on the boundary grows without bound
            # (1.4e8 at U = 5 in thesis-3.4, where the face stage then took 20 iterations, not 3)
            lam_f, u_f, it_f, conv_f = runner.unless(conv_c, on_face, Bs, nus, p_hat, lower, upper, u_b, n2, cn, o.zeros(k), *w)
            lam_c, u_c = o.if_else(conv_c, lam_c, lam_f), o.if_else(conv_c, u_c, u_f)
            it_c, conv_c = it_c + o.if_else(conv_c, 0, it_f), o.logic_or(conv_c, conv_f)
        # if C did not converge, B's least-residual u (right residual, not the least energy)
        return o.if_else(conv_c, u_c, u_b), lam_c, y, it_b + it_c, conv_b * conv_c

    u_bc, lam_c, y, it_bc, conv_bc = runner.unless(conv_a, best_effort, Bs, nus, lower, upper, norms2, scale, lam0,
                                                   mu0, *([] if baked else [w_inv]))
    u = o.if_else(conv_a, u_a, u_bc)
    lam = o.if_else(conv_a, lam_a, lam_c)
    warm_out = o.vertcat(lam, o.if_else(conv_a, mu0, y))
    iterations = o.if_else(conv_a, it_a, it_a + it_bc)
    converged = o.if_else(conv_a, 1, conv_bc)
    return _result(B, nu, lower, upper, u, lam, warm_out, iterations, converged, scale, options, o)


def _residual_gradient(data: _Data, target, n2, u):
    """(r_s, g, ‖r‖²) at u: r_s = target − B u on the unit rows (r = ‖bᵢ‖ r_s on the original
    ones), g = Bᵀr (original B, from the unit-row one and the squared row norms n2) and ‖r‖²."""
    o = data.ops
    r_s = target - o.times(data, u)
    return r_s, o.times_t(data, n2 * r_s), o.dot(n2 * r_s, r_s)


def least_residual_met(data: _Data, target, n2, col_norms, u, tolerance: float = LEAST_RESIDUAL_TOLERANCE):
    """Whether u (in the box) minimises ‖Bu − ν‖ over it, on the original rows: with r = ν − Bu and
    g = Bᵀr, gⱼ ≥ 0 where uⱼ is at its upper bound, gⱼ ≤ 0 at its lower one and gⱼ = 0 between,
    each to ``tolerance``·‖r‖·‖bⱼ‖ (at a bound: within 1e-9 of the largest finite |bound|).
    ``data`` holds the unit-row B, ``target`` the unit-row ν, n2 the squared row norms (0 for a
    dropped row), ``col_norms`` the original columns' norms (``ops.column_norms``).  Scalar 0/1
    (CasADi) or bool (numpy)."""
    _, g, res2 = _residual_gradient(data, target, n2, u)
    return _conditions_met(data, g, res2, col_norms, u, tolerance)


def _conditions_met(data: _Data, g, res2, col_norms, u, tolerance: float = LEAST_RESIDUAL_TOLERANCE):
    """:func:`least_residual_met` from g = Bᵀr and ‖r‖² at u (:func:`_residual_gradient`)."""
    o = data.ops
    limit = tolerance * o.sqrt(res2) * col_norms
    near = 1e-9 * o.bound_span(data.lower, data.upper)
    at_up, at_lo = u >= data.upper - near, u <= data.lower + near
    wrong = o.if_else(at_up * at_lo, 0 * g, o.if_else(at_up, g < -limit, o.if_else(at_lo, g > limit, o.fabs(g) > limit)))
    return o.count(wrong) == 0


def _least_residual_face(data: _Data, target, n2, col_norms, u, tolerance: float = FACE_TOLERANCE):
    """The box of stage C after the polish: (l', ū') = (uⱼ, uⱼ) for the components of u at a bound
    whose gradient gⱼ of ½‖Bu − ν‖² is nonzero (|gⱼ| > tolerance·‖r‖·‖bⱼ‖, the form of
    :func:`least_residual_met`'s conditions, stricter: at the least residual r is unique, and so is
    g, so every least-residual u has them there), the box elsewhere.  On the whole box the target p̂ = B u_B
    lies on its boundary, where the dual of (146) has no maximiser (λ grows along r without
    bound) and stage C cannot converge; on this face it can."""
    o = data.ops
    _, g, res2 = _residual_gradient(data, target, n2, u)
    fixed = (o.fabs(g) > tolerance * o.sqrt(res2) * col_norms) * o.logic_or(u >= data.upper, u <= data.lower)
    return o.if_else(fixed, u, data.lower), o.if_else(fixed, u, data.upper)


def _residual2(data: _Data, target, n2, u):
    """‖Bu − ν‖² on the original rows, from the unit-row B and ν (n2: squared row norms)."""
    r_s = target - data.ops.times(data, u)
    return data.ops.dot(n2 * r_s, r_s)


def least_residual_check(B, nu, u, lower, upper, tolerance: float = LEAST_RESIDUAL_TOLERANCE) -> bool:
    """:func:`least_residual_met` for numpy arrays and the original B (``allocate``'s status)."""
    B = np.asarray(B, float)
    k = B.shape[0]
    lower, upper = (np.atleast_1d(np.asarray(x, float)) for x in (lower, upper))
    data = _Data(B, B.T, lower, upper, np.ones(1), 1.0, k, _NumpyOps, None, np.ones(k))
    return bool(least_residual_met(data, np.asarray(nu, float), np.ones(k), _NumpyOps.column_norms(data, None),
                                   np.asarray(u, float), tolerance))


def _result(B, nu, lower, upper, u, lam, warm_out, iterations, converged, scale, options, o=_CasadiOps) -> DualAllocation:
    residual = o.norm_2(o.mtimes(B, u) - nu)
    feasible = residual <= options.feasibility_tolerance * o.fmax(1.0, o.norm_2(nu))
    span = o.bound_span(lower, upper)
    active = o.count(o.logic_or(u <= lower + 1e-7 * span, u >= upper - 1e-7 * span))
    return DualAllocation(u=u, warm=warm_out, multipliers=lam * scale, iterations=iterations,
                          converged=converged, feasible=feasible, residual=residual, active_bounds=active)


#: names of the outputs of :func:`dual_function`
OUTPUTS = ("u", "warm_out", "multipliers", "iterations", "converged", "feasible", "residual")


def dual_function(k: int, N: int, options: DualOptions = DualOptions(), loop: Loop = Loop.LOOPED,
                  w_inv=None) -> ca.Function:
    """``dual(B, nu, lower, upper[, w_inv], warm) -> (u, warm_out, multipliers, iterations,
    converged, feasible, residual)``: :func:`dual_allocation` as one Function.

    ``w_inv`` None makes W⁻¹'s diagonal an input; an array bakes it in (the closed-loop step).
    LOOPED builds an MX Function, UNROLLED an SX one.
    """
    loop = Loop(loop)
    S = ca.MX if loop is Loop.LOOPED else ca.SX
    B = S.sym("B", k, N)
    nu, lo, up, warm = S.sym("nu", k), S.sym("lower", N), S.sym("upper", N), S.sym("warm", warm_size(k))
    if w_inv is None:
        wi = S.sym("w_inv", N)
        ins, names = [B, nu, lo, up, wi, warm], ["B", "nu", "lower", "upper", "w_inv", "warm"]
    else:
        wi = ca.DM(w_inv)
        ins, names = [B, nu, lo, up, warm], ["B", "nu", "lower", "upper", "warm"]
    r = dual_allocation(B, nu, lo, up, wi, warm, options, loop)
    outs = [getattr(r, "warm" if n == "warm_out" else n) for n in OUTPUTS]
    return ca.Function("dual_allocation", ins, outs, names, list(OUTPUTS))


def _stage_a_looped(k: int, N: int, w_inv: ca.DM, options: DualOptions) -> ca.Function:
    """Stage A ((146) with ν, no best effort) LOOPED, with its glue in SX: an SX prologue (unit rows,
    the first evaluation), the LOOPED iteration Functions (skipped once converged), an SX epilogue
    (u(λ), the result).  Only data moves in MX between them, so it does exactly the SX operations of
    the UNROLLED stage A -- bit for bit, at the cost of the iterations actually made (tested in
    ``tests/core/test_lanes.py``)."""
    S = ca.SX
    B, nu, lo, hi, warm = S.sym("B", k, N), S.sym("nu", k), S.sym("lo", N), S.sym("hi", N), S.sym("warm", warm_size(k))
    Bs, nus, scale, _ = _unit_rows(B, nu)
    gscale = float(ca.mmax(w_inv))
    data = _Data(Bs, Bs.T, lo, hi, w_inv, gscale, k)
    s0, F0, done0 = _evaluate(data, nus, warm[:k], options)
    prologue = ca.Function("stage_a_prologue", [B, nu, lo, hi, warm],
                           ca.cse([Bs, Bs.T, nus, ca.vertcat(warm[:k], s0, F0, 0, done0)]))
    acc = S.sym("acc", 2 * k + N + 2)
    lam, s_ = acc[:k], acc[k : k + N]
    u = _clip(s_ * w_inv, lo, hi)
    r = _result(B, nu, lo, hi, u, lam, ca.vertcat(lam, warm[k : 2 * k]), acc[2 * k + N], acc[-1], scale, options)
    epilogue = ca.Function("stage_a_epilogue", [B, nu, lo, hi, warm, acc],
                           ca.cse([r.u, r.warm, r.iterations, r.converged]))
    M = ca.MX
    Bm, num, um, lom, him, warmm = (M.sym("B", k, N), M.sym("nu", k), M.sym("u", N), M.sym("lo", N), M.sym("hi", N),
                                    M.sym("warm", warm_size(k)))
    Bsm, Btm, nusm, accm = prologue(Bm, num, lom, him, warmm)
    accm = _Looped(k, N, options, w_inv).chain(False, options.max_iterations)(accm[-1], accm, Bsm, Btm, nusm, lom, him)
    return ca.Function("dual_short", [Bm, num, um, lom, him, warmm], epilogue(Bm, num, lom, him, warmm, accm))


@lru_cache(maxsize=32)
def _step_allocators(k: int, N: int, w_inv_key: bytes, tol: float, short: int, full: int):
    w_inv = ca.DM(np.frombuffer(w_inv_key, dtype=float))
    M = ca.MX
    B, nu, u_in = M.sym("B", k, N), M.sym("nu", k), M.sym("u", N)
    lo, hi, warm = M.sym("lo", N), M.sym("hi", N), M.sym("warm", warm_size(k))
    sig = [B, nu, u_in, lo, hi, warm]
    opts = DualOptions(max_iterations=full, feasibility_tolerance=tol, residual_extra_weights=EXTRA_RESIDUAL_WEIGHTS,
                       residual_polish_steps=POLISH_STEPS)
    r = dual_allocation(B, nu, lo, hi, w_inv, warm, opts, Loop.LOOPED)
    full_fn = ca.Function("dual_full", sig, [r.u, r.warm, r.iterations, r.converged])
    short_fn = _stage_a_looped(k, N, w_inv, _stage_a_options(tol, short))
    keep = ca.Function("keep", sig, [u_in, warm, 0, 1])
    return short_fn, full_fn, keep


def _stage_a_options(tol: float, iterations: int) -> DualOptions:
    return DualOptions(max_iterations=iterations, feasibility_tolerance=tol, best_effort=False)


@lru_cache(maxsize=32)
def _stage_a_unrolled(k: int, N: int, w_inv_key: bytes, tol: float, short: int) -> ca.Function:
    w_inv = ca.DM(np.frombuffer(w_inv_key, dtype=float))
    S = ca.SX
    B, nu, u_in = S.sym("B", k, N), S.sym("nu", k), S.sym("u", N)
    lo, hi, warm = S.sym("lo", N), S.sym("hi", N), S.sym("warm", warm_size(k))
    r = dual_allocation(B, nu, lo, hi, w_inv, warm, _stage_a_options(tol, short), Loop.UNROLLED)
    return ca.Function("dual_short_unrolled", [B, nu, u_in, lo, hi, warm],
                       ca.cse([r.u, r.warm, r.iterations, r.converged]))


def step_stage_a_unrolled(k: int, N: int, w_inv, tol: float, short: int) -> ca.Function:
    """Stage A of :func:`step_allocators` UNROLLED: one branch-free SX Function of the same
    signature, equal to the step's LOOPED ``short`` bit for bit (the same SX operations; the
    iterations after convergence frozen instead of skipped, the bisection selected out instead of
    skipped) -- what the lane kernels of :mod:`workbench.codegen.lanes` vectorise."""
    w = np.ascontiguousarray(np.asarray(w_inv, float).reshape(-1))
    return _stage_a_unrolled(int(k), int(N), w.tobytes(), float(tol), int(short))


def step_allocators(k: int, N: int, w_inv, tol: float, short: int, full: int):
    """The dual solver for the closed-loop step (W⁻¹ baked in): ``(short, full, keep)`` Functions of
    one signature ``(B, ν, u, lo, hi, warm) -> (u, warm, iterations, converged)``:

    * ``short``: stage A alone with ``short`` iterations, LOOPED with its glue in SX
      (:func:`_stage_a_looped`): converged iterations and full-step bisections skipped, and bit
      for bit the UNROLLED :func:`step_stage_a_unrolled` that the batch kernels vectorise;
    * ``full``: the full solver (best effort included) with ``full`` iterations, LOOPED (MX; run
      only when stage A did not meet (146));
    * ``keep``: u and warm unchanged."""
    w = np.ascontiguousarray(np.asarray(w_inv, float).reshape(-1))
    return _step_allocators(int(k), int(N), w.tobytes(), float(tol), int(short), int(full))
