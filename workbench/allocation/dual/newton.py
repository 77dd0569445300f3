"""One semismooth Newton iteration on the dual of (146) and its line search: the iteration every
backend makes (:class:`~workbench.allocation.dual.loops.Loop`), written against ``problem.ops``.

F(λ) = B u(λ) − target + ε⊙λ with u(λ) = clip(c + W⁻¹Bᵀλ, l, ū); the direction solves
(B D W⁻¹Bᵀ + (ε + δ)I) d = −F; the full step is taken when it passes a strong Wolfe curvature test
(:func:`full_step`), else the root of ψ'(t) = −dᵀF(λ + t d) by bisection (:func:`line_search`).
"""

from __future__ import annotations

from workbench.allocation.dual.options import ROUNDING, DualOptions, FullStepTest, Problem


def evaluate(data: Problem, target, lam, options: DualOptions, eps=None, centre=None):
    """At λ: s = Bᵀλ, F(λ) = B u(λ) − target + ε⊙λ and the convergence test (u(λ) = clip(z),
    z = c + W⁻¹s, formed by the caller that needs it: ``ops.clipped_product``)."""
    o = data.ops
    s = o.times_t(data, lam)
    z = o.scaled(s, data.w_inv) if centre is None else centre + o.scaled(s, data.w_inv)
    F = o.clipped_product(data, lam, z, centre is None) - target
    F = F if eps is None else F + eps * lam
    tol = options.tolerance * (1.0 + o.norm_2(target)) + ROUNDING * data.gscale * o.norm_2(lam)
    return s, F, o.norm_2(F) <= tol


def newton_step(data: Problem, target, lam, s, F, options: DualOptions, eps=None, centre=None,
                short_circuit: bool = False):
    """One semismooth Newton step on F(λ) = B u(λ) − target + ε⊙λ from (λ, s = Bᵀλ, F(λ)):
    returns (λ⁺, s⁺, F⁺, converged at λ⁺).  The one iteration of every backend (:class:`Loop`):
    :func:`direction`; the full step's curvature test (:func:`full_step`); then the full step
    (:func:`kept`) or the line search along d (:func:`searched`).

    ``eps`` is None for (146) or a (k, 1) vector (the proximal passes, whose least curvature
    ``mmin(eps)`` also scales the Levenberg–Marquardt term: there the multipliers are ≈ −r/ε and a
    δ ≫ ε would shrink every step to δ/ε of what is needed).

    ``short_circuit`` (numbers only, the NUMPY runner's): the line search is not evaluated when the
    full step passes (an ``if``); otherwise both are evaluated and the result selected (branch-free, UNROLLED).  LOOPED
    composes the same pieces as Functions (:meth:`~workbench.allocation.dual.loops.Looped.split_step`).
    """
    o = data.ops
    d = direction(data, target, s, F, options, eps, centre)
    accept, aux = full_step(data, target, lam, s, d, F, options, eps, centre)
    if short_circuit:
        if accept:
            return kept(data, target, lam, d, aux, options, eps, centre)
        return searched(data, target, lam, s, d, aux, options, eps, centre)
    if options.full_step_test is FullStepTest.DIRECTIONAL:  # one evaluation, at the selected step
        eps_v = 0.0 if eps is None else eps
        t = o.if_else(accept, 1.0, line_search(aux, d, s, lam, target, eps_v, centre, data, options))
        return finish(data, target, lam, d, t, options, eps, centre)
    full = kept(data, target, lam, d, aux, options, eps, centre)
    search = searched(data, target, lam, s, d, aux, options, eps, centre)
    return tuple(o.if_else(accept, x, y) for x, y in zip(full, search))


def direction(data: Problem, target, s, F, options: DualOptions, eps=None, centre=None):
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


def full_step(data: Problem, target, lam, s, d, F, options: DualOptions, eps=None, centre=None):
    """The strong Wolfe curvature test of the full step, |ψ'(1)| ≤ 0.1 ψ'(0) with
    ψ'(t) = −dᵀF(λ + t d) (:func:`line_search`), and what the continuations need (``aux``).

    :class:`FullStepTest` says how ψ'(1) is computed: ``DIRECTIONAL`` from g = Bᵀd and s (aux = g,
    which the line search reuses); ``EVALUATED`` from the full step's own evaluation F(λ + d)
    (aux = (λ + d, s, F, converged) there, which :func:`kept` returns as they are: an accepted
    step then costs one pass over N less than :func:`finish` after the directional test).
    """
    o = data.ops
    if options.full_step_test is FullStepTest.EVALUATED:
        s1, F1, done1 = evaluate(data, target, lam + d, options, eps, centre)
        return o.fabs(o.dot(d, F1)) <= 0.1 * (-o.dot(d, F)), (lam + d, s1, F1, done1)
    g = o.times_t(data, d)
    eps_v = 0.0 if eps is None else eps
    td, a, b = line_terms(d, lam, target, eps_v, o)
    values = [g, s, td, a, b, data.lower, data.upper, data.w_inv] + ([] if centre is None else [centre])
    return o.fabs(dpsi(1.0, values, o)) <= 0.1 * (-o.dot(d, F)), g


def kept(data: Problem, target, lam, d, aux, options: DualOptions, eps=None, centre=None):
    """The full step λ + d and (s, F, converged) there."""
    if options.full_step_test is FullStepTest.EVALUATED:
        return tuple(aux)
    return finish(data, target, lam, d, 1.0, options, eps, centre)


def searched(data: Problem, target, lam, s, d, aux, options: DualOptions, eps=None, centre=None):
    """When the full step fails its test: the step t of :func:`line_search` along d, then
    :func:`finish`."""
    g = aux if options.full_step_test is FullStepTest.DIRECTIONAL else data.ops.times_t(data, d)
    eps_v = 0.0 if eps is None else eps
    t = line_search(g, d, s, lam, target, eps_v, centre, data, options)
    return finish(data, target, lam, d, t, options, eps, centre)


def finish(data: Problem, target, lam, d, t, options: DualOptions, eps=None, centre=None):
    """λ⁺ = λ + t d and (s, F, converged) there."""
    lam_next = lam + t * d
    s_next, F_next, done = evaluate(data, target, lam_next, options, eps, centre)
    return lam_next, s_next, F_next, done


def line_search(g, d, s, lam, target, eps_v, centre, data: Problem, options: DualOptions):
    """Step t along d maximising ψ(t) = q(λ + t d), once the full step has failed its test.

    ψ is concave and piecewise quadratic, ψ'(t) = −dᵀF(λ + t d) = dᵀtarget − gᵀu(t) − εdᵀ(λ + t d)
    (g = Bᵀd, O(N) per evaluation).  The full step t = 1 is taken when |ψ'(1)| ≤ 0.1 ψ'(0) (a
    strong Wolfe curvature test, :func:`full_step`); otherwise the root of ψ' is bracketed
    by bisection on a logarithmic scale between ``min_step`` and ``max_step`` and interpolated
    linearly (ψ' is piecewise linear).  Landing near the maximiser (rather than backtracking from a
    step that can be many orders too long when few components are free) is what makes the
    iteration robust for the ill-conditioned proximal passes.
    """
    o = data.ops
    td, a, b = line_terms(d, lam, target, eps_v, o)
    values = [g, s, td, a, b, data.lower, data.upper, data.w_inv] + ([] if centre is None else [centre])
    return bisection(values, options, o)


def line_terms(d, lam, target, eps_v, o):
    """dᵀtarget, ε dᵀλ, ε dᵀd: the affine part of ψ'."""
    return o.dot(d, target), o.dot(eps_v * d, lam), o.dot(eps_v * d, d)


def dpsi(t, values, o):
    """ψ'(t); ``values`` = [g, s, dᵀtarget, εdᵀλ, εdᵀd, l, ū, w⁻¹(, centre)]."""
    g, s, td, a, b, lo, up, w_inv = values[:8]
    z = o.scaled(s + t * g, w_inv)  # (a pass saved on numpy with W = I; the same expression on CasADi)
    z = z if len(values) == 8 else values[8] + z
    return td - o.dot(g, o.clip(z, lo, up)) - a - t * b


def bisection(values, options: DualOptions, o):
    """The root of ψ' bracketed on a log scale in [min_step, max_step], interpolated linearly."""
    t_lo, t_hi = options.min_step, options.max_step
    p_lo, p_hi = dpsi(t_lo, values, o), dpsi(t_hi, values, o)
    tl, th, pl, ph = t_lo, t_hi, p_lo, p_hi
    for _ in range(options.line_search_bisections):
        tm = o.sqrt(tl * th)
        pm = dpsi(tm, values, o)
        up_ = pm >= 0
        tl, pl = o.if_else(up_, tm, tl), o.if_else(up_, pm, pl)
        th, ph = o.if_else(up_, th, tm), o.if_else(up_, ph, pm)
    t_int = tl + (th - tl) * pl / o.fmax(pl - ph, 1e-300)
    return o.if_else(p_hi >= 0, t_hi, o.if_else(p_lo < 0, t_lo, t_int))
