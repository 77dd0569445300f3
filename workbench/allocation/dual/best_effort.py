"""The best effort of an infeasible (146): stages B (least residual) and C (least energy among the
least-residual inputs) of :func:`~workbench.allocation.dual.dual_allocation` (:class:`BestEffort`),
the active-set polish of stage B (:func:`polish_step`) and the least-residual conditions that
certify it (:func:`least_residual_met`, :func:`least_residual_check`)."""

from __future__ import annotations

import math

import numpy as np

from workbench.allocation.dual.ops import NumpyOps
from workbench.allocation.dual.options import (FACE_TOLERANCE, LEAST_RESIDUAL_TOLERANCE, POLISH_ROUNDING,
                                               STAGE_C_RESIDUAL, DualOptions, Problem)


def polish_step(data: Problem, target, n2, col_norms, u, tolerance: float = LEAST_RESIDUAL_TOLERANCE):
    """One step of the active-set finish of stage B (after the proximal passes): a step of
    bounded-variable least squares (BVLS, Stark & Parker 1995) on min ‖Bu − ν‖ over the box, from
    u in the box.  The face is the free components of u; when the face's least-squares conditions
    hold (|gⱼ| ≤ tolerance·‖r‖·‖bⱼ‖ there, g = Bᵀr, as :func:`least_residual_met`), the bound
    component that violates its sign condition most (|gⱼ|/‖bⱼ‖) joins it; the step goes to the
    face's least residual (:func:`face_solve`, least-norm in W), cut at the first bound reached
    (which is then set exactly).  Returns the new u (in the box)."""
    o = data.ops
    norms = o.sqrt(n2)
    r_s, g, res2 = residual_gradient(data, target, n2, u)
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


def residual_gradient(data: Problem, target, n2, u):
    """(r_s, g, ‖r‖²) at u: r_s = target − B u on the unit rows (r = ‖bᵢ‖ r_s on the original
    ones), g = Bᵀr (original B, from the unit-row one and the squared row norms n2) and ‖r‖²."""
    o = data.ops
    r_s = target - o.times(data, u)
    return r_s, o.times_t(data, n2 * r_s), o.dot(n2 * r_s, r_s)


def least_residual_met(data: Problem, target, n2, col_norms, u, tolerance: float = LEAST_RESIDUAL_TOLERANCE):
    """Whether u (in the box) minimises ‖Bu − ν‖ over it, on the original rows: with r = ν − Bu and
    g = Bᵀr, gⱼ ≥ 0 where uⱼ is at its upper bound, gⱼ ≤ 0 at its lower one and gⱼ = 0 between,
    each to ``tolerance``·‖r‖·‖bⱼ‖ (at a bound: within 1e-9 of the largest finite |bound|).
    ``data`` holds the unit-row B, ``target`` the unit-row ν, n2 the squared row norms (0 for a
    dropped row), ``col_norms`` the original columns' norms (``ops.column_norms``).  Scalar 0/1
    (CasADi) or bool (numpy)."""
    _, g, res2 = residual_gradient(data, target, n2, u)
    return conditions_met(data, g, res2, col_norms, u, tolerance)


def conditions_met(data: Problem, g, res2, col_norms, u, tolerance: float = LEAST_RESIDUAL_TOLERANCE):
    """:func:`least_residual_met` from g = Bᵀr and ‖r‖² at u (:func:`residual_gradient`)."""
    o = data.ops
    limit = tolerance * o.sqrt(res2) * col_norms
    near = 1e-9 * o.bound_span(data.lower, data.upper)
    at_up, at_lo = u >= data.upper - near, u <= data.lower + near
    wrong = o.if_else(at_up * at_lo, 0 * g, o.if_else(at_up, g < -limit, o.if_else(at_lo, g > limit, o.fabs(g) > limit)))
    return o.count(wrong) == 0


def least_residual_face(data: Problem, target, n2, col_norms, u, tolerance: float = FACE_TOLERANCE):
    """The box of stage C after the polish: (l', ū') = (uⱼ, uⱼ) for the components of u at a bound
    whose gradient gⱼ of ½‖Bu − ν‖² is nonzero (|gⱼ| > tolerance·‖r‖·‖bⱼ‖, the form of
    :func:`least_residual_met`'s conditions, stricter: at the least residual r is unique, and so is
    g, so every least-residual u has them there), the box elsewhere.  On the whole box the target p̂ = B u_B
    lies on its boundary, where the dual of (146) has no maximiser (λ grows along r without
    bound) and stage C cannot converge; on this face it can."""
    o = data.ops
    _, g, res2 = residual_gradient(data, target, n2, u)
    fixed = (o.fabs(g) > tolerance * o.sqrt(res2) * col_norms) * o.logic_or(u >= data.upper, u <= data.lower)
    return o.if_else(fixed, u, data.lower), o.if_else(fixed, u, data.upper)


def residual2(data: Problem, target, n2, u):
    """‖Bu − ν‖² on the original rows, from the unit-row B and ν (n2: squared row norms)."""
    r_s = target - data.ops.times(data, u)
    return data.ops.dot(n2 * r_s, r_s)


def least_residual_check(B, nu, u, lower, upper, tolerance: float = LEAST_RESIDUAL_TOLERANCE) -> bool:
    """:func:`least_residual_met` for numpy arrays and the original B (``allocate``'s status)."""
    B = np.asarray(B, float)
    k = B.shape[0]
    lower, upper = (np.atleast_1d(np.asarray(x, float)) for x in (lower, upper))
    data = Problem(B, B.T, lower, upper, np.ones(1), 1.0, k, NumpyOps, row_scale=np.ones(k))
    return bool(least_residual_met(data, np.asarray(nu, float), np.ones(k), NumpyOps.column_norms(data, None),
                                   np.asarray(u, float), tolerance))


class BestEffort:
    """Stages B and C of one solve, as blocks a runner (:mod:`~workbench.allocation.dual.loops`)
    calls: :meth:`best_effort` (both stages, run unless stage A met (146)) and, inside it, the
    blocks :meth:`proximal_pass`, :meth:`polish` and :meth:`on_face` (in LOOPED each a Function of
    its own, built once per solve and called again).  Their arguments are the Functions' inputs
    in LOOPED; ``w`` is W⁻¹'s diagonal when it is an input (not ``baked``)."""

    def __init__(self, runner, options: DualOptions, data: Problem, N: int, baked: bool):
        self.runner, self.options, self.data, self.N, self.baked = runner, options, data, N, baked

    def stage_data(self, Bs, lower, upper, *w) -> Problem:
        """The unit-row problem of the best effort's stages (from their Function's inputs in LOOPED)."""
        data, o = self.data, self.data.ops
        wi = data.w_inv if self.baked else w[0]
        return Problem(Bs, Bs.T, lower, upper, wi, o.mmax(wi), data.k, o, data.gram0, data.row_scale)

    def proximal_pass(self, Bs, nus, lower, upper, lam, centre, eps, *w):
        """One extra proximal pass of stage B from ``centre`` (a Function of its own in LOOPED)."""
        options = self.options
        return self.runner.newton(self.stage_data(Bs, lower, upper, *w), nus, lam, options.residual_iterations, options,
                                  eps, centre)

    def polish(self, u, res, it, met, Bs, nus, lower, upper, n2, cn, nu_norm, *w):
        """One active-set step of stage B and its acceptance (``runner.repeat``'s block): the new
        (u, ‖r‖², iterations, conditions met) and whether the steps end."""
        dp = self.stage_data(Bs, lower, upper, *w)
        o = dp.ops
        u_p = polish_step(dp, nus, n2, cn, u)
        _, g_p, res_p = residual_gradient(dp, nus, n2, u_p)
        better = res_p <= res + POLISH_ROUNDING * o.sqrt(res) * nu_norm
        met_p = conditions_met(dp, g_p, res_p, cn, u_p)
        return (o.if_else(better, u_p, u), o.if_else(better, res_p, res), it + 1, o.if_else(better, met_p, met),
                o.logic_or(o.logic_not(better), met_p))

    def on_face(self, Bs, nus, p_hat, lower, upper, u, n2, cn, lam, *w):
        """Stage C on the face of the least residual u (:func:`least_residual_face`; a Function
        of its own in LOOPED)."""
        face = least_residual_face(self.stage_data(Bs, lower, upper, *w), nus, n2, cn, u)
        return self.runner.newton(self.stage_data(Bs, *face, *w), p_hat, lam, self.options.max_iterations, self.options)

    def best_effort(self, Bs, nus, lower, upper, norms2, scale, lam0, mu0, *w):
        """Stages B and C: (u, λ of stage C, y = ε⊙μ of the last pass, iterations, converged)."""
        o = self.data.ops
        n2 = norms2 * (scale > 0)
        omega = o.if_else(scale > 0, o.mmax(n2) / o.fmax(n2, 1e-300), 1.0)
        d = self.stage_data(Bs, lower, upper, *w)
        u_b, res_b, cn, y, it_b, conv_b = self.least_residual(d, Bs, nus, lower, upper, n2, omega, mu0, *w)
        u, lam_c, it_c, conv_c = self.least_energy(d, Bs, nus, lower, upper, n2, cn, u_b, res_b, lam0, *w)
        return u, lam_c, y, it_b + it_c, conv_b * conv_c

    def least_residual(self, d: Problem, Bs, nus, lower, upper, n2, omega, mu0, *w):
        """Stage B: least residual ‖Bu − ν‖ (original rows: weight 1/‖bᵢ‖² on the unit rows, ``omega``
        their ratio to the largest) by proximal passes of decreasing ε, then the extra passes and
        the polish the options ask for.  y = ε⊙μ ≈ −r is what carries over between passes and
        calls.  Returns (u_B, ‖r‖² or None, column norms or None, y, iterations, converged)."""
        o, runner, options = d.ops, self.runner, self.options
        centre = o.zeros(self.N)
        y, it_b, conv_b = mu0, 0, 1
        for weight in options.residual_weights:
            eps = weight * d.gscale * omega
            mu, u_b, it_pass, conv_b = runner.newton(d, nus, y / eps, options.residual_iterations, options, eps,
                                                     centre)
            centre = u_b
            y = eps * mu
            it_b = it_b + it_pass
        cn = res_b = None
        if options.residual_extra_weights or options.residual_polish_steps:
            cn, res_b = o.column_norms(d, n2), residual2(d, nus, n2, u_b)
        stop = False
        for weight in options.residual_extra_weights:
            # a pass only while u_b is not the least residual; kept only if it lowers the residual
            # (its rounding, ~1e-16‖r‖/ε, can otherwise undo an answer already exact), else the last
            stop = o.logic_or(stop, least_residual_met(d, nus, n2, cn, u_b))
            if runner.known(stop):
                break
            eps = weight * d.gscale * omega
            mu, u_e, it_pass, conv_e = runner.unless(stop, self.proximal_pass, Bs, nus, lower, upper, y / eps, u_b, eps,
                                                     *w)
            res_e = residual2(d, nus, n2, u_e)
            better = o.if_else(stop, 0, res_e < res_b)
            u_b, y, conv_b = o.if_else(better, u_e, u_b), o.if_else(better, eps * mu, y), o.if_else(better, conv_e, conv_b)
            res_b = o.if_else(better, res_e, res_b)
            it_b = it_b + o.if_else(stop, 0, it_pass)
            stop = o.logic_or(stop, o.if_else(better, 0, 1))
        if options.residual_polish_steps:
            # the active-set finish: steps while u_b is not the least residual, each kept unless it
            # raises the residual by more than its rounding (POLISH_ROUNDING); a step not kept
            # ends them.  conv_b: u_b meets the conditions
            met = least_residual_met(d, nus, n2, cn, u_b)
            nu_norm = o.sqrt(o.dot(n2 * nus, nus))
            u_b, res_b, it_b, conv_b = runner.repeat(self.polish, options.residual_polish_steps, met,
                                                     (u_b, res_b, it_b, met),
                                                     (Bs, nus, lower, upper, n2, cn, nu_norm, *w))
        return u_b, res_b, cn, y, it_b, conv_b

    def least_energy(self, d: Problem, Bs, nus, lower, upper, n2, cn, u_b, res_b, lam0, *w):
        """Stage C: least energy among the least-residual inputs, (146) with ν replaced by
        p̂ = B u_B, warm-started from λ0; with the polish, kept only if it keeps u_B's residual
        (STAGE_C_RESIDUAL), else solved again on u_B's face.  Returns (u, λ, iterations,
        converged); u is u_B's if stage C did not converge (right residual, not least energy)."""
        o, runner, options = d.ops, self.runner, self.options
        p_hat = o.times(d, u_b)
        lam_c, u_c, it_c, conv_c = runner.newton(d, p_hat, lam0, options.max_iterations, options)
        if options.residual_polish_steps:
            # with p̂ on the boundary of the box's image the dual has no maximiser, λ grows, and the
            # test's rounding term (∝ ‖λ‖) can pass a u whose residual is above u_b's
            conv_c = o.logic_and(conv_c, residual2(d, nus, n2, u_c) <= res_b * (1.0 + STAGE_C_RESIDUAL))
        if options.residual_polish_steps and not runner.known(conv_c):
            # not converged: again on u_b's face, from λ = 0 (λ0 is the previous call's, which on
            # the boundary grows without bound)
            lam_f, u_f, it_f, conv_f = runner.unless(conv_c, self.on_face, Bs, nus, p_hat, lower, upper, u_b, n2, cn,
                                                     o.zeros(d.k), *w)
            lam_c, u_c = o.if_else(conv_c, lam_c, lam_f), o.if_else(conv_c, u_c, u_f)
            it_c, conv_c = it_c + o.if_else(conv_c, 0, it_f), o.logic_or(conv_c, conv_f)
        return o.if_else(conv_c, u_c, u_b), lam_c, it_c, conv_c
