"""Options and data of the dual solver of (146): its tolerances, :class:`DualOptions`, the result
:class:`DualAllocation` and the unit-row problem :class:`Problem` that the stages share.

The tolerances below are named by what they guard; how each value was chosen (the measurements)
is in ``docs/allocation.md``, section "Tolerances".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.errors import InputError

if TYPE_CHECKING:
    from workbench.allocation.dual.ops import Ops

#: a row of B whose norm is at most this is zero: its demand is dropped (no u can move it) and the
#: unit-row scale 1/‖bᵢ‖ never divides by a vanishing norm (as in pseudo_inverse)
ROW_TOLERANCE = 1e-12
#: the convergence test's allowance for rounding, ‖F‖ ≤ tolerance·(1 + ‖ν‖) + this·g·‖λ‖: u is
#: computed from Bᵀλ, so F carries an error proportional to ‖λ‖ that no iteration removes
ROUNDING = 1e-14
#: the least-residual conditions, relative: |(Bᵀr)ⱼ| ≤ this·‖r‖·‖bⱼ‖ (:func:`least_residual_met`).
#: They certify that u minimises ‖Bu − ν‖ over the box: they decide whether the extra proximal
#: passes and the polish steps are made, and they are stage B's convergence
LEAST_RESIDUAL_TOLERANCE = 1e-8
#: a polish step is kept unless it raises ‖r‖² by more than this·‖r‖·‖ν‖: the rounding of
#: r = ν − Bu, so that a step that leaves the residual unchanged up to rounding is not refused
POLISH_ROUNDING = 1e-14
#: stage C's u (on the whole box) is kept only if its ‖r‖² is within this relative of stage B's:
#: guards the least residual against a stage C whose convergence test passed by its rounding
#: term (∝ ‖λ‖) while λ grew; stage C then runs again on the least-residual face
STAGE_C_RESIDUAL = 2e-10
#: a gradient component gⱼ of ½‖Bu − ν‖² counts as nonzero above this·‖r‖·‖bⱼ‖ (the form of
#: LEAST_RESIDUAL_TOLERANCE): it decides which components of u_B at a bound are fixed in stage C's
#: face box (:func:`least_residual_face`); the degenerate ones (at a bound with gⱼ ≈ 0, common in
#: swarms) stay free
FACE_TOLERANCE = 1e-10
#: an eigenvalue λᵢ of the face's Gram matrix G counts as zero when λᵢ ≤ this·vᵢᵀ diag(G) vᵢ:
#: keeps the face solve's least-squares step (:func:`face_solve`) from dividing by rounding on the
#: rank-deficient faces that are the usual case
FACE_RANK_TOLERANCE = 1e-14

#: numbers of warm-start blocks of k values: λ of (146), μ of the proximal passes
WARM_BLOCKS = 2
#: default of ``DualOptions.sx_iteration_max``: up to this many variables the LOOPED iteration is
#: an SX Function (scalar instructions), above it MX (vector operations: graph size independent of
#: N).  The closed-loop step's (its lane kernels vectorise the SX iteration)
SX_BODY_MAX = 200
#: the extra proximal passes of stage B (``DualOptions.residual_extra_weights``) of ``allocate`` and
#: of the closed-loop step: made only while the least-residual conditions fail, kept only if they
#: lower the residual (docs/allocation.md)
EXTRA_RESIDUAL_WEIGHTS = (1e-9, 1e-10, 1e-11, 1e-12)
#: the active-set steps that finish stage B (``DualOptions.residual_polish_steps``) of ``allocate``
#: and of the closed-loop step: made only while the least-residual conditions fail
POLISH_STEPS = 40


def warm_size(k: int) -> int:
    """Length of the warm-start vector of :func:`dual_allocation` for a B with k rows."""
    return WARM_BLOCKS * int(k)


class FullStepTest(str, Enum):
    """How the curvature test of the full step, |ψ'(1)| ≤ 0.1 ψ'(0), evaluates ψ'(1) = −dᵀF(λ + d).
    The test is the same either way; the two roundings of ψ'(1) can decide a borderline step
    differently, so the choice is part of what a caller's numbers are.

    - ``DIRECTIONAL``: dᵀtarget − gᵀu(1) − εdᵀ(λ + d) from g = Bᵀd and s = Bᵀλ (a pass over N
      for g, one for u(1)); g is reused by the line search, and the selected step is evaluated
      once, at λ + t d.  The closed-loop step's (:func:`step_allocators`) and the default.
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
        At most this many active-set steps (:func:`polish_step`) finish stage B after its passes,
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


class BoundMemo:
    """The components of z at a bound (z ≤ l or z ≥ ū) of the last z asked about, on numpy.  With
    W = I, z is s = Bᵀλ itself (``NumpyOps.scaled``), and the evaluation at λ and the next
    direction's Gram matrix ask for the same set: found once.  Held by its :class:`Problem` (one
    solve's), keyed by the identity of (z, l, ū), whose arrays it holds, so that an identity test
    cannot match a new array."""

    __slots__ = ("_last",)

    def __init__(self):
        self._last = (None, None, None, None)

    def indices(self, z, lower, upper):
        """Indices of the components of z at a bound, reused for the same arrays."""
        last = self._last
        if last[0] is z and last[1] is lower and last[2] is upper:
            return last[3]
        bound = np.flatnonzero((z <= lower) | (z >= upper))
        self._last = (z, lower, upper, bound)
        return bound


@dataclass(frozen=True)
class Problem:
    """The unit-row problem shared by the stages: B with rows of unit norm (or zero), the box, W⁻¹
    and the operations that act on them (``CasadiOps`` or ``NumpyOps``)."""

    B: Any  # (k, N), rows of unit norm (or zero); numpy: the caller's B (see row_scale)
    Bt: Any  # its transpose, formed once
    lower: Any
    upper: Any
    w_inv: Any
    gscale: Any  # max w⁻¹: scale of the unit-row Gram matrix
    k: int
    ops: Ops  # CasadiOps or NumpyOps (workbench.allocation.dual.ops)
    gram0: Any = None  # numpy: the unit-row B W⁻¹ Bᵀ with every column free (see NumpyOps.gram)
    row_scale: Any = None  # numpy: (k,), the unit-row B is diag(row_scale) B (see NumpyOps)
    bounds: BoundMemo = field(default_factory=BoundMemo, compare=False, repr=False)  # numpy: NumpyOps.gram
