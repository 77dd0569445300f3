"""A structured solver of the saturated allocation (146): semismooth Newton on its dual.

(146):  min ½ uᵀWu  s.t.  Bu = ν,  l ≤ u ≤ ū,   W = diag(w), w > 0,

with k = n + 2 rows of B and N = n·M columns.  Everything here is CasADi expressions built from
ordinary operations (``mtimes``, ``fmin``/``fmax``, ``if_else``, ``solve``), so the same code gives
SX, MX or DM results: the lead's closed-loop step puts it inside an SX step Function.

Method
------
Rows of B are scaled to unit norm first (as :mod:`~workbench.allocation.pseudo_inverse` does; a
row of norm ≤ ``ROW_TOLERANCE`` becomes zero and its demand is dropped: no u can move it).  For
multipliers λ ∈ R^k of Bu = ν the Lagrangian separates per component, and

.. math::

    u(λ) = \\mathrm{clip}(c + W^{-1}B^Tλ,\\ l,\\ ū),\\qquad
    q(λ) = \\sum_i \\big[\\tfrac12 w_i (u_i - c_i)^2 - (B^Tλ)_i u_i\\big] + λ^Tν - \\tfrac{ε}{2}‖λ‖^2

is the concave dual function (c = 0, ε = 0 for (146) itself; c, ε ≠ 0 for the proximal stage
below).  Its gradient is −F(λ) with F(λ) = B u(λ) − ν + ελ, and a generalised Hessian is
−(B D W⁻¹ Bᵀ + εI), D = diag(1 if l_i < (c + W⁻¹Bᵀλ)_i < ū_i).  Each Newton iteration solves the
k × k system (B D W⁻¹Bᵀ + (ε + δ)I) d = −F with a Levenberg–Marquardt regularisation
δ = g·(δ₀ + ρ‖F‖/(1 + ‖ν‖)) (g = max w⁻¹ is the scale of the unit-row Gram matrix), then takes
the largest step t of ``options.step_sizes`` that passes Armijo's test on q,
q(λ + t d) ≥ q(λ) + σ t dᵀ(−F) − slack (slack: 1e-12 of the magnitude of the terms of q, so that
rounding never rejects the full step near the solution).  With Bᵀλ and Bᵀd known, each candidate
costs O(N).  All iterations are unrolled (``options.max_iterations``): once ‖F‖ ≤ tol·(1 + ‖ν‖)
the iterate is frozen (selected with ``if_else``), so the result is the one an early exit would
give and ``iterations`` counts the iterations made before convergence.

Infeasible (146) and the best effort
------------------------------------
When ν is not in {Bu : l ≤ u ≤ ū} the dual is unbounded and the Newton iteration on (146) cannot
converge.  The answer is then the best effort of :class:`~workbench.allocation.SaturatedAllocator`:
least residual ‖Bu − ν‖, then least energy among those (lexicographic).  Three branch-free
stages, all always evaluated, the result selected:

A. (146) with ν, warm-started from the previous λ.  Converged ⇒ this is the answer.
B. The least residual point p* = Bu* (unique, although u* is not), by proximal-point passes
   u_{j+1} = argmin_{l≤u≤ū} ½‖Bu − ν‖² + (ε/2)‖u − u_j‖²_W, u_0 = 0, each solved by the same
   dual Newton (its Jacobian B D W⁻¹Bᵀ + εI is never singular).  ε = ``proximal_weight``·g is
   moderate on purpose: the multipliers of a pass are ≈ −r/ε (r the residual), and u is computed
   from Bᵀλ, so a tiny ε (a single Tikhonov solve) would lose ‖r‖·1e-16/ε of absolute accuracy
   in the free components of u (1e-6 at ε = 1e-10); the passes instead contract the error of p
   by ε/(ε + σ²) each (σ a singular value of the free columns of B).
C. (146) with ν replaced by p̂ = B u_B (feasible by construction: u_B is in the box), warm-started
   from the previous λ: the least-energy u among those with the least residual.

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

from dataclasses import dataclass, field
from typing import Any

import casadi as ca

from workbench.errors import InputError

#: rows of B with a norm at most this are treated as zero (as in pseudo_inverse)
ROW_TOLERANCE = 1e-12
#: numbers of warm-start blocks of k values: λ of (146), μ of the proximal passes
WARM_BLOCKS = 2


def warm_size(k: int) -> int:
    """Length of the warm-start vector of :func:`dual_allocation` for a B with k rows."""
    return WARM_BLOCKS * int(k)


def _default_steps() -> tuple[float, ...]:
    # halving near the Newton step, then wider apart: a nearly singular B D W⁻¹Bᵀ (few free
    # components) gives a step many times too long
    return (1.0, 0.5, 0.25, 0.125, 2.0**-5, 2.0**-7, 2.0**-10, 2.0**-14, 2.0**-19)


@dataclass(frozen=True)
class DualOptions:
    """Settings of :func:`dual_allocation` (all iteration counts are fixed: the graph is unrolled).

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
    proximal_weight : float
        ε of stage B relative to the Gram scale.
    step_sizes : tuple of float
        Candidate steps of the line search, largest first.
    armijo : float
        σ of Armijo's test.
    """

    max_iterations: int = 20
    residual_passes: int = 3
    residual_iterations: int = 8
    tolerance: float = 1e-12
    feasibility_tolerance: float = 1e-8
    regularisation: float = 1e-12
    lm_factor: float = 1e-3
    proximal_weight: float = 1e-6
    step_sizes: tuple[float, ...] = field(default_factory=_default_steps)
    armijo: float = 1e-4

    def __post_init__(self):
        for name in ("max_iterations", "residual_passes", "residual_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise InputError(f"options.{name}", f"must be an integer >= 1, got {value!r}")
        for name in ("tolerance", "feasibility_tolerance", "regularisation", "proximal_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise InputError(f"options.{name}", f"must be a number > 0, got {value!r}")
        if not (0 <= self.lm_factor):
            raise InputError("options.lm_factor", f"must be >= 0, got {self.lm_factor!r}")
        if not (0 < self.armijo < 0.5):
            raise InputError("options.armijo", f"must be in (0, 0.5), got {self.armijo!r}")
        steps = tuple(float(s) for s in self.step_sizes)
        if not steps or any(not (0 < s <= 1) for s in steps) or list(steps) != sorted(steps, reverse=True):
            raise InputError("options.step_sizes", "must be decreasing numbers in (0, 1]")
        object.__setattr__(self, "step_sizes", steps)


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
        In the best-effort case, the multipliers of Bu = p̂ (stage C).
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


@dataclass(frozen=True)
class _Data:
    """The unit-row problem shared by the stages."""

    B: Any  # (k, N), rows of unit norm (or zero)
    lower: Any
    upper: Any
    w_inv: Any
    w: Any
    gscale: Any  # max w⁻¹: scale of the unit-row Gram matrix
    k: int


def _clip(z, lower, upper):
    return ca.fmin(ca.fmax(z, lower), upper)


def _newton(data: _Data, target, lam, iterations: int, options: DualOptions, eps=0.0, centre=None):
    """``iterations`` frozen-after-convergence Newton steps on F(λ) = B u(λ) − target + ελ.

    The Levenberg–Marquardt term scales with the least curvature the dual is known to have: g
    (the Gram scale) for ε = 0, ε itself for the proximal passes (there the multipliers are
    ≈ −r/ε and a δ ≫ ε would shrink every step to δ/ε of what is needed).

    Returns (λ, u(λ), iterations before convergence, converged).
    """
    B, lo, up, w_inv, w = data.B, data.lower, data.upper, data.w_inv, data.w
    k = data.k
    scale = 1.0 + ca.norm_2(target)
    tol = options.tolerance * scale
    eye = ca.DM.eye(k)

    def evaluate(lam):
        s = ca.mtimes(B.T, lam)
        z = s * w_inv if centre is None else centre + s * w_inv
        u = _clip(z, lo, up)
        F = ca.mtimes(B, u) - target + eps * lam
        return s, z, u, F

    def phi_terms(s, u):
        du = u if centre is None else u - centre
        return 0.5 * w * du * du - s * u

    def q_of(s, u, lam):
        return ca.sum1(phi_terms(s, u)) + ca.dot(lam, target) - 0.5 * eps * ca.dot(lam, lam)

    count = 0
    for _ in range(iterations):
        s, z, u, F = evaluate(lam)
        nF = ca.norm_2(F)
        done = nF <= tol
        free = (z > lo) * (z < up)
        curvature = data.gscale if centre is None else eps
        delta = data.gscale * options.regularisation + curvature * options.lm_factor * nF / scale
        J = ca.mtimes(B * ca.repmat((free * w_inv).T, k, 1), B.T) + (eps + delta) * eye
        d = ca.solve(J, -F)
        g = ca.mtimes(B.T, d)
        terms = phi_terms(s, u)
        q0 = ca.sum1(terms) + ca.dot(lam, target) - 0.5 * eps * ca.dot(lam, lam)
        slack = 1e-12 * (ca.sum1(ca.fabs(terms)) + ca.fabs(ca.dot(lam, target)) + 0.5 * eps * ca.dot(lam, lam) + 1.0)
        slope = -ca.dot(d, F)
        # the largest step passing Armijo's test; if none does, the best candidate if it
        # increases q at all, else no step
        t_armijo, t_best, q_best = 0.0, 0.0, q0 + slack
        for t in reversed(options.step_sizes):
            st = s + t * g
            zt = st * w_inv if centre is None else centre + st * w_inv
            qt = q_of(st, _clip(zt, lo, up), lam + t * d)
            t_armijo = ca.if_else(qt >= q0 + options.armijo * t * slope - slack, t, t_armijo)
            better = qt > q_best
            t_best = ca.if_else(better, t, t_best)
            q_best = ca.if_else(better, qt, q_best)
        t_sel = ca.if_else(t_armijo > 0, t_armijo, t_best)
        lam = ca.if_else(done, lam, lam + t_sel * d)
        count = count + (1 - done)
    s, z, u, F = evaluate(lam)
    converged = ca.norm_2(F) <= tol
    return lam, u, count, converged


def _unit_rows(B, nu):
    k, N = B.size1(), B.size2()
    norms = ca.sqrt(ca.sum2(B * B))
    scale = ca.if_else(norms > ROW_TOLERANCE, 1.0 / ca.fmax(norms, ROW_TOLERANCE), 0.0)
    return B * ca.repmat(scale, 1, N), nu * scale, scale


def dual_allocation(B, nu, lower, upper, w_inv, warm, options: DualOptions = DualOptions()) -> DualAllocation:
    """Solve (146) with W = diag(1 / w_inv), or give its best effort; CasADi expressions.

    Parameters
    ----------
    B : (k, N) SX, MX or DM
    nu : (k, 1)
    lower, upper : (N, 1)
        Bounds l, ū (may be ±inf; l ≤ ū).
    w_inv : (N, 1)
        Diagonal of W⁻¹ (positive).
    warm : (warm_size(k), 1)
        ``DualAllocation.warm`` of the previous call, or zeros.
    options : DualOptions

    Returns
    -------
    DualAllocation
        Expressions of the inputs' type (DM in, DM out).
    """
    k, N = B.size1(), B.size2()
    if warm.numel() != warm_size(k):
        raise ValueError(f"warm has {warm.numel()} entries, warm_size({k}) = {warm_size(k)}")
    Bs, nus, scale = _unit_rows(B, nu)
    w_inv = ca.vec(w_inv)
    lower, upper = ca.vec(lower), ca.vec(upper)
    data = _Data(Bs, lower, upper, w_inv, 1.0 / w_inv, ca.mmax(w_inv), k)
    lam0, mu0 = warm[:k], warm[k : 2 * k]

    # A: (146) itself
    lam_a, u_a, it_a, conv_a = _newton(data, nus, lam0, options.max_iterations, options)
    # B: least residual by proximal passes
    eps = options.proximal_weight * data.gscale
    centre = ca.DM.zeros(N, 1)
    mu, it_b, conv_b = mu0, 0, 1
    for _ in range(options.residual_passes):
        mu, u_b, it_pass, conv_b = _newton(data, nus, mu, options.residual_iterations, options, eps, centre)
        centre = u_b
        it_b = it_b + it_pass
    p_hat = ca.mtimes(Bs, u_b)
    # C: least energy among the least-residual inputs
    lam_c, u_c, it_c, conv_c = _newton(data, p_hat, lam0, options.max_iterations, options)

    u = ca.if_else(conv_a, u_a, u_c)
    lam = ca.if_else(conv_a, lam_a, lam_c)
    warm_out = ca.vertcat(lam, ca.if_else(conv_a, mu0, mu))
    iterations = ca.if_else(conv_a, it_a, it_a + it_b + it_c)
    converged = ca.if_else(conv_a, 1, conv_b * conv_c)
    residual = ca.norm_2(ca.mtimes(B, u) - nu)
    feasible = residual <= options.feasibility_tolerance * ca.fmax(1.0, ca.norm_2(nu))
    finite_lo = ca.if_else(lower > -ca.inf, ca.fabs(lower), 0.0)
    finite_up = ca.if_else(upper < ca.inf, ca.fabs(upper), 0.0)
    span = ca.fmax(1.0, ca.fmax(ca.mmax(finite_lo), ca.mmax(finite_up)))
    active = ca.sum1((u <= lower + 1e-7 * span) + (u >= upper - 1e-7 * span) > 0)
    return DualAllocation(u=u, warm=warm_out, multipliers=lam * scale, iterations=iterations,
                          converged=converged, feasible=feasible, residual=residual, active_bounds=active)
