"""The short try of the looped dual solver skips frozen iterations and the line-search bisection
of a full step; its outputs must be those of the plain loop (every iteration run), bit for bit."""

import casadi as ca
import numpy as np

from workbench.allocation import dual as D
from workbench.allocation import dual_loop as L


def _plain_short(k, N, w_inv, n):
    """The short try as it was: ``n`` iterations of the SX iteration in a mapaccum loop."""
    opts = D.DualOptions(max_iterations=20, feasibility_tolerance=1e-8)
    it = L._iteration(k, N, ca.DM(w_inv), opts, proximal=False)
    B, nu, lo, hi, warm = (ca.MX.sym(n_, s) for n_, s in (("B", (k, N)), ("nu", k), ("lo", N), ("hi", N),
                                                          ("warm", D.warm_size(k))))
    Bu, nuu, _ = D._unit_rows(B, nu)
    lam, count = L._stage(it, n, warm[:k], Bu, nuu, lo, hi)
    return ca.Function("plain", [B, nu, lo, hi, warm], [lam, count])


def _skipping_short(k, N, w_inv, n):
    opts = D.DualOptions(max_iterations=20, feasibility_tolerance=1e-8)
    w = ca.DM(w_inv)
    B, nu, lo, hi, warm = (ca.MX.sym(n_, s) for n_, s in (("B", (k, N)), ("nu", k), ("lo", N), ("hi", N),
                                                          ("warm", D.warm_size(k))))
    Bu, nuu, _ = D._unit_rows(B, nu)
    lam, count = L._stage_skipping(L._iteration_short_circuit(k, N, w, opts), L._check(k, N, w, opts), n,
                                   warm[:k], Bu, nuu, lo, hi)
    return ca.Function("skipping", [B, nu, lo, hi, warm], [lam, count])


def test_short_try_is_the_plain_loop_bit_for_bit():
    """Random active boxes (some feasible, some not), cold and warm starts, 1-4 iterations: λ and
    the iteration count agree exactly (np.array_equal, no tolerance)."""
    rng = np.random.default_rng(7)
    k, N = 4, 12
    w_inv = rng.uniform(0.5, 2.0, N)
    fns = {n: (_plain_short(k, N, w_inv, n), _skipping_short(k, N, w_inv, n)) for n in (1, 3, 4)}
    solve = _plain_short(k, N, w_inv, 30)
    seen_converged = seen_unconverged = 0
    for trial in range(60):
        B = rng.normal(size=(k, N))
        nu = rng.normal(size=k) * rng.uniform(0.1, 10)
        u_p = np.linalg.lstsq(B, nu, rcond=None)[0]
        U = np.abs(u_p).max() * rng.uniform(0.3, 1.2)  # the box cuts the pseudo-inverse (or not)
        warm = np.zeros(D.warm_size(k))
        if trial % 3:  # warm start from the solution of a nearby instance, as in a closed loop
            lam, _ = solve(B + 1e-3 * rng.normal(size=B.shape), nu, -U * np.ones(N), U * np.ones(N), warm)
            warm[:k] = np.asarray(lam).ravel()
        for n, (plain, skipping) in fns.items():
            a = [np.asarray(x) for x in plain(B, nu, -U * np.ones(N), U * np.ones(N), warm)]
            b = [np.asarray(x) for x in skipping(B, nu, -U * np.ones(N), U * np.ones(N), warm)]
            assert all(np.array_equal(x, y) for x, y in zip(a, b)), (trial, n, a, b)
            if n == 3:
                seen_converged += int(a[1].item() < n)
                seen_unconverged += int(a[1].item() == n)
    assert seen_converged > 0 and seen_unconverged > 0  # both paths (skips taken and not) exercised
