"""The dual solver of (146) as loops, for the closed-loop step.

:func:`workbench.allocation.dual.dual_allocation` unrolls every Newton iteration: right for one
numeric call, but inside the engine's step (interpreted or compiled) an unrolled solver is tens
of thousands of scalar instructions and takes the C compiler minutes.  Here the same iterations
(:func:`workbench.allocation.dual._newton` with one iteration as the loop body) run as
``mapaccum`` loops, so the graph holds one iteration of each kind.  The stages and the answer are
those of :func:`~workbench.allocation.dual.dual_allocation`: A -- (146) with ν; B -- the least
residual by proximal passes of decreasing ε; C -- (146) with ν replaced by p̂ = B u_B.

The short try (stage A from the warm start, a few iterations: what almost every active step of a
closed loop needs) pays only for the iterations it makes: each iteration is called through a
``Function.conditional`` that is skipped once the iterate has converged (a converged iteration
is frozen -- it returns its input -- so skipping it changes no bit), and its line-search
bisection is skipped when the full Newton step passes.  Its outputs are those of the plain loop,
bit for bit (``tests/allocation/test_dual_loop.py``).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.allocation import dual as D


def _iteration(k: int, N: int, w_inv: ca.DM, options: D.DualOptions, proximal: bool) -> ca.Function:
    """One frozen-after-convergence Newton iteration:
    ``([λ; count], B, target, lo, hi[, centre, ε]) -> [λ; count]``."""
    acc = ca.SX.sym("acc", k + 1)
    B, target = ca.SX.sym("B", k, N), ca.SX.sym("target", k)
    lo, hi = ca.SX.sym("lo", N), ca.SX.sym("hi", N)
    centre, eps = ca.SX.sym("centre", N), ca.SX.sym("eps", k)
    data = D._Data(B, B.T, lo, hi, w_inv, 1.0 / w_inv, ca.mmax(w_inv), k)
    lam, _, c, _ = D._newton(data, target, acc[:k], 1, options, eps if proximal else None,
                             centre if proximal else None)
    ins = [acc, B, target, lo, hi] + ([centre, eps] if proximal else [])
    return ca.Function("dual_prox_iteration" if proximal else "dual_iteration", ins, [ca.vertcat(lam, acc[k] + c)])


def _iteration_short_circuit(k: int, N: int, w_inv: ca.DM, options: D.DualOptions) -> ca.Function:
    """The plain :func:`_iteration` as an MX Function whose line-search bisection is a branch,
    skipped when the full step passes (``_newton_step(short_circuit=True)``).  Same operations on
    the path taken, so the same bits (checked by tests/allocation/test_dual_loop_exact.py)."""
    acc = ca.MX.sym("acc", k + 1)
    B, target = ca.MX.sym("B", k, N), ca.MX.sym("target", k)
    lo, hi = ca.MX.sym("lo", N), ca.MX.sym("hi", N)
    data = D._Data(B, B.T, lo, hi, ca.MX(w_inv), ca.MX(1.0 / w_inv), ca.mmax(w_inv), k)
    lam0 = acc[:k]
    s = ca.mtimes(data.Bt, lam0)
    lam, _, done = D._newton_step(data, target, lam0, s, options, short_circuit=True)
    return ca.Function("dual_iteration_sc", [acc, B, target, lo, hi], [ca.vertcat(lam, acc[k] + (1 - done))])


def _check(k: int, N: int, w_inv: ca.DM, options: D.DualOptions) -> ca.Function:
    """``([λ; count], B, target, lo, hi) -> done``: the convergence test an iteration of
    :func:`_iteration` starts with (the same expression, so the same bits)."""
    acc = ca.SX.sym("acc", k + 1)
    B, target = ca.SX.sym("B", k, N), ca.SX.sym("target", k)
    lo, hi = ca.SX.sym("lo", N), ca.SX.sym("hi", N)
    data = D._Data(B, B.T, lo, hi, w_inv, 1.0 / w_inv, ca.mmax(w_inv), k)
    lam = acc[:k]
    _, _, done = D._evaluate(data, target, lam, ca.mtimes(data.Bt, lam), options)
    return ca.Function("dual_check", [acc, B, target, lo, hi], [done])


def _stage_skipping(it_fn: ca.Function, check_fn: ca.Function, n: int, lam0, *params):
    """:func:`_stage` with the iterations after convergence skipped: an iteration that starts
    converged is frozen (it returns its input), so skipping it changes nothing but the time."""
    acc = ca.vertcat(lam0, 0)
    ins = [ca.MX.sym(f"a{i}", it_fn.sparsity_in(i)) for i in range(it_fn.n_in())]
    keep = ca.Function("frozen", ins, [ins[0]])
    step = ca.Function.conditional(f"{it_fn.name()}_unless_done", [it_fn], keep)
    for _ in range(n):
        acc = step(check_fn(acc, *params), acc, *params)
    k = lam0.numel()
    return acc[:k], acc[k]


def _stage(it_fn: ca.Function, n: int, lam0, *params):
    """n iterations of ``it_fn`` from λ0 (a loop in the graph): (λ, iterations before convergence)."""
    loop = it_fn.mapaccum(f"{it_fn.name()}_loop", n, [0], [0])
    out = loop(ca.vertcat(lam0, 0), *[ca.repmat(e, 1, n) for e in params])[:, -1]
    k = lam0.numel()
    return out[:k], out[k]


@lru_cache(maxsize=32)
def _functions(k: int, N: int, w_inv_key: bytes, tol: float, short: int, full: int):
    w_inv = ca.DM(np.frombuffer(w_inv_key, dtype=float))
    opts = D.DualOptions(max_iterations=full, feasibility_tolerance=tol)
    it_plain = _iteration(k, N, w_inv, opts, proximal=False)
    it_prox = _iteration(k, N, w_inv, opts, proximal=True)
    S = ca.MX
    B, nu, u_in = S.sym("B", k, N), S.sym("nu", k), S.sym("u", N)
    lo, hi, warm = S.sym("lo", N), S.sym("hi", N), S.sym("warm", D.warm_size(k))
    sig = [B, nu, u_in, lo, hi, warm]
    Bu, nuu, scale = D._unit_rows(B, nu)
    gscale = float(np.max(np.asarray(w_inv)))

    def u_of(lam, centre=None):
        z = ca.mtimes(Bu.T, lam) * w_inv
        return ca.fmin(ca.fmax(z if centre is None else centre + z, lo), hi)

    def converged(lam, target, eps=None):
        F = ca.mtimes(Bu, u_of(lam)) - target
        return ca.norm_2(F) <= opts.tolerance * (1 + ca.norm_2(target)) + D._ROUNDING * gscale * ca.norm_2(lam)

    # short: stage A alone, a few iterations
    # (the closed loop's common case: an active box, warm-started, converged in one or two iterations)
    lam_s, it_s = _stage_skipping(_iteration_short_circuit(k, N, w_inv, opts), _check(k, N, w_inv, opts), short,
                                  warm[:k], Bu, nuu, lo, hi)
    short_fn = ca.Function("dual_short", sig, [u_of(lam_s), ca.vertcat(lam_s, warm[k:]), it_s, converged(lam_s, nuu)])
    # full: A, then B (proximal passes of decreasing ε) and C, selected as in dual_allocation
    lam_a, it_a = _stage(it_plain, full, warm[:k], Bu, nuu, lo, hi)
    conv_a = converged(lam_a, nuu)
    n2 = ca.sum2(B * B) * (scale > 0)
    omega = ca.if_else(scale > 0, ca.mmax(n2) / ca.fmax(n2, 1e-300), 1.0)
    centre, y, it_b = ca.MX.zeros(N, 1), warm[k:], 0
    for weight in opts.residual_weights:
        eps = weight * gscale * omega
        mu, it_pass = _stage(it_prox, opts.residual_iterations, y / eps, Bu, nuu, lo, hi, centre, eps)
        centre = u_of(mu, centre)
        y = eps * mu
        it_b = it_b + it_pass
    u_b = centre
    p_hat = ca.mtimes(Bu, u_b)
    lam_c, it_c = _stage(it_plain, full, warm[:k], Bu, p_hat, lo, hi)
    conv_c = converged(lam_c, p_hat)
    u = ca.if_else(conv_a, u_of(lam_a), ca.if_else(conv_c, u_of(lam_c), u_b))
    lam = ca.if_else(conv_a, lam_a, lam_c)
    warm_out = ca.vertcat(lam, ca.if_else(conv_a, warm[k:], y))
    its = ca.if_else(conv_a, it_a, it_a + it_b + it_c)
    ok = ca.if_else(conv_a, 1, conv_c)
    full_fn = ca.Function("dual_full", sig, [u, warm_out, its, ok])
    keep = ca.Function("keep", sig, [u_in, warm, 0, 1])
    return short_fn, full_fn, keep


def looped_dual(k: int, N: int, w_inv, tol: float, short: int, full: int):
    """``(short, full, keep)`` Functions of one signature ``(B, ν, u, lo, hi, warm) -> (u, warm, iterations,
    converged)``: a few iterations of stage A; the full solver (best effort included); u unchanged."""
    w = np.ascontiguousarray(np.asarray(w_inv, float).reshape(-1))
    return _functions(int(k), int(N), w.tobytes(), float(tol), int(short), int(full))
