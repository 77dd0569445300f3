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
keeps B and applies the scale around each product, :class:`~workbench.allocation.dual.ops.NumpyOps`).  For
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
by bisection (:func:`~workbench.allocation.dual.newton.line_search`); with Bᵀλ and Bᵀd known, each trial costs O(N).  Once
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
   then finishes u_B by active-set steps (bounded-variable least squares,
   :func:`~workbench.allocation.dual.best_effort.polish_step`), made while the conditions fail;
   with them stage B has converged when u_B meets them.
C. (146) with ν replaced by p̂ = B u_B (feasible by construction: u_B is in the box), warm-started
   from the previous λ: the least-energy u among those with the least residual.  With the polish,
   C's u is kept only if it keeps u_B's residual (``STAGE_C_RESIDUAL``); otherwise, or if C did
   not converge, C is solved again on the least-residual face
   (:func:`~workbench.allocation.dual.best_effort.least_residual_face`: on the whole box p̂ lies
   on the boundary of its image, where the dual has no maximiser).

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

Modules
-------
- :mod:`~workbench.allocation.dual.options`: the tolerances, :class:`DualOptions`,
  :class:`DualAllocation`, the unit-row problem ``Problem`` the stages share;
- :mod:`~workbench.allocation.dual.ops`: the operations protocol ``Ops`` and its two
  implementations, ``CasadiOps`` (SX, MX, DM) and ``NumpyOps``;
- :mod:`~workbench.allocation.dual.linalg`: the k × k linear algebra (:func:`spd_solve`, the
  Jacobi face solve);
- :mod:`~workbench.allocation.dual.newton`: one Newton iteration and its line search;
- :mod:`~workbench.allocation.dual.loops`: :class:`Loop` and its three runners;
- :mod:`~workbench.allocation.dual.best_effort`: stages B and C, the polish, the least-residual
  conditions;
- :mod:`~workbench.allocation.dual.solver`: :func:`dual_allocation`, :func:`dual_function`;
- :mod:`~workbench.allocation.dual.step`: the closed-loop step's :func:`step_allocators` and
  :func:`step_stage_a_unrolled`.
"""

from workbench.allocation.dual.best_effort import least_residual_check, least_residual_met
from workbench.allocation.dual.linalg import spd_solve
from workbench.allocation.dual.loops import Loop
from workbench.allocation.dual.options import (EXTRA_RESIDUAL_WEIGHTS, FACE_RANK_TOLERANCE, FACE_TOLERANCE,
                                               LEAST_RESIDUAL_TOLERANCE, POLISH_ROUNDING, POLISH_STEPS, ROUNDING,
                                               ROW_TOLERANCE, STAGE_C_RESIDUAL, SX_BODY_MAX, WARM_BLOCKS,
                                               DualAllocation, DualOptions, FullStepTest, warm_size)
from workbench.allocation.dual.solver import OUTPUTS, dual_allocation, dual_function
from workbench.allocation.dual.step import step_allocators, step_stage_a_unrolled

__all__ = ["dual_allocation", "dual_function", "DualAllocation", "DualOptions", "FullStepTest", "Loop", "OUTPUTS",
           "warm_size", "step_allocators", "step_stage_a_unrolled", "least_residual_check", "least_residual_met",
           "spd_solve", "EXTRA_RESIDUAL_WEIGHTS", "POLISH_STEPS", "SX_BODY_MAX", "WARM_BLOCKS", "ROW_TOLERANCE",
           "ROUNDING", "LEAST_RESIDUAL_TOLERANCE", "POLISH_ROUNDING", "STAGE_C_RESIDUAL", "FACE_TOLERANCE",
           "FACE_RANK_TOLERANCE"]
