"""The solver of (146): :func:`dual_allocation` (stage A, then the best effort of
:mod:`~workbench.allocation.dual.best_effort` when (146) is not met) and :func:`dual_function`,
the same as one CasADi Function."""

from __future__ import annotations

import casadi as ca
import numpy as np

from workbench.allocation.dual.best_effort import BestEffort
from workbench.allocation.dual.loops import Loop, runner
from workbench.allocation.dual.ops import CasadiOps, NumpyOps
from workbench.allocation.dual.options import DualAllocation, DualOptions, Problem, warm_size

#: names of the outputs of :func:`dual_function`
OUTPUTS = ("u", "warm_out", "multipliers", "iterations", "converged", "feasible", "residual")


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
    o = NumpyOps if loop is Loop.NUMPY else CasadiOps
    B, nu, lower, upper, w_inv, warm = o.inputs(B, nu, lower, upper, w_inv, warm)
    k, N = o.shape(B)
    if o.numel(warm) != warm_size(k):
        raise ValueError(f"warm has {o.numel(warm)} entries, warm_size({k}) = {warm_size(k)}")
    run = runner(loop, k, N, options, w_inv)
    w_inv = o.vec(w_inv)
    lower, upper = o.vec(lower), o.vec(upper)
    Bs, nus, scale, norms2, gram0, row_scale = o.unit_rows(B, nu, w_inv)
    data = Problem(Bs, Bs.T, lower, upper, w_inv, o.mmax(w_inv), k, o, gram0, row_scale)
    lam0, mu0 = warm[:k], warm[k : 2 * k]

    # A: (146) itself
    lam_a, u_a, it_a, conv_a = run.newton(data, nus, lam0, options.max_iterations, options)
    if not options.best_effort:
        return result(B, nu, lower, upper, u_a, lam_a, o.vertcat(lam_a, mu0), it_a, conv_a, scale, options, o)
    # B and C, unless A met (146)
    baked = isinstance(w_inv, (ca.DM, np.ndarray))
    stages = BestEffort(run, options, data, N, baked)
    u_bc, lam_c, y, it_bc, conv_bc = run.unless(conv_a, stages.best_effort, Bs, nus, lower, upper, norms2, scale, lam0,
                                                mu0, *([] if baked else [w_inv]))
    u = o.if_else(conv_a, u_a, u_bc)
    lam = o.if_else(conv_a, lam_a, lam_c)
    warm_out = o.vertcat(lam, o.if_else(conv_a, mu0, y))
    iterations = o.if_else(conv_a, it_a, it_a + it_bc)
    converged = o.if_else(conv_a, 1, conv_bc)
    return result(B, nu, lower, upper, u, lam, warm_out, iterations, converged, scale, options, o)


def result(B, nu, lower, upper, u, lam, warm_out, iterations, converged, scale, options, o) -> DualAllocation:
    """The :class:`DualAllocation` of u and λ on the original B and ν (λ unscaled)."""
    residual = o.norm_2(o.mtimes(B, u) - nu)
    feasible = residual <= options.feasibility_tolerance * o.fmax(1.0, o.norm_2(nu))
    span = o.bound_span(lower, upper)
    active = o.count(o.logic_or(u <= lower + 1e-7 * span, u >= upper - 1e-7 * span))
    return DualAllocation(u=u, warm=warm_out, multipliers=lam * scale, iterations=iterations,
                          converged=converged, feasible=feasible, residual=residual, active_bounds=active)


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
