"""Saturated allocation (146) from Python: the dual solver against qpOASES, DAQP and OSQP.

Usage: python benchmarks/bench_allocation.py [--quick] [--repeats 15] [--no-interpreted] [--crossover]

What is timed is ``allocate(B, v, -U, U)`` as a user calls it, with its defaults (issue 24's
targets are for them): below api.NUMPY_MIN_VARIABLES columns the dual kernel compiled where a C
compiler exists (``api.compiles``; built once per shape into the disk cache, ``WORKBENCH_CACHE``),
the numpy backend from there on.  The first call of each size is made before timing, so the kernel
cache is warm (it compiles there if the cache is cold, and says so).  "interp." is the same call
with ``jit=False`` (the interpreter), for reference.

Instances: n = 2, k = 4, B of (139) from the closed forms (134), (136), (138) (tests/core/reference.py)
at a random state (seeded), ν random, U halfway between the least ‖u‖∞ (u_lp, the LP of
workbench.allocation.linf) and the pseudo-inverse's ‖u‖∞, so that the box is active and (146)
feasible.  Each solver is timed per call (median over ``--repeats`` rounds, cold: no warm start):
DAQP through its own API (arrays built once, only the solve timed), OSQP through its own
(setup and solve, eps 1e-9), qpOASES through CasADi ``conic`` (``method="qpoases"``).  "max|Δu|" is
against qpOASES (M ≤ 600) or DAQP (M = 6000), "KKT" the relative KKT residual of the dual
solver's answer.  The solvers' calls are interleaved (each solver in turn, ``--repeats`` rounds
of 5 timed calls after 2 untimed ones: see ``interleaved``), so that the ratios compare them
under the same machine state.  The last lines print each ratio against issue 24's target.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from machine import describe  # noqa: E402

from tests.allocation.test_dual import instance, kkt_residual, swarm_B  # noqa: E402
from workbench.allocation import allocate  # noqa: E402
from workbench.allocation.api import NUMPY_MIN_VARIABLES  # noqa: E402


def median_time(fn, repeats):
    """Median seconds per call of ``fn`` alone: two untimed calls, then ``repeats`` timed ones."""
    return interleaved({"fn": fn}, 1, block=repeats)["fn"]


def interleaved(fns: dict, repeats: int, block: int = 5) -> dict:
    """Median seconds per call of each of ``fns`` (name -> callable), taken in turn for ``repeats``
    rounds, so that every solver sees the same machine state (this shared VM's speed drifts by up
    to 2x within minutes, which biases solvers timed one after the other).  In each round a
    solver makes two untimed calls, then ``block`` timed ones: its code and data are then in
    cache, as in a loop of calls (right after OSQP and qpOASES, the M = 60 dual kernel's first
    calls took up to 2.5x longer)."""
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            fn()
            fn()
            for _ in range(block):
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def daqp_solve(B, nu, U):
    """DAQP's call with its arrays built once (H = I, f = 0, the bound vectors and the senses), as a
    loop of calls would: only the solve is timed (at M = 60, building np.eye(N) in each call had
    added about 5 of DAQP's 21 µs)."""
    import daqp

    k, N = B.shape
    H, f = np.eye(N), np.zeros(N)
    bu = np.r_[np.full(N, U), nu]
    bl = np.r_[np.full(N, -U), nu]
    sense = np.r_[np.zeros(N), np.full(k, 5)].astype(np.int32)
    return lambda: daqp.solve(H, f, B, bu, bl, sense)


def osqp_solve(B, nu, U):
    import osqp

    k, N = B.shape
    A = sp.vstack([sp.csc_matrix(B), sp.eye(N)]).tocsc()
    P = sp.eye(N, format="csc")
    lo, up = np.r_[nu, np.full(N, -U)], np.r_[nu, np.full(N, U)]

    def run():
        m = osqp.OSQP()
        m.setup(P, np.zeros(N), A, lo, up, eps_abs=1e-9, eps_rel=1e-9, verbose=False, max_iter=100000)
        return m.solve()
    return run


def large_instance(seed, M, frac=0.5):
    """As tests.allocation.test_dual.instance, with u_lp from the library's one LP
    (workbench.allocation.linf.linf_allocation, HiGHS, k rows: 0.2-0.3 s at N = 12 000)."""
    from workbench.allocation.linf import u_lp

    rng = np.random.default_rng(seed)
    B = swarm_B(rng, M)
    nu = rng.normal(size=4) * np.array([5.0, 5.0, 20.0, 20.0])
    hi = float(np.abs(B.T @ np.linalg.solve(B @ B.T, nu)).max())
    lo = u_lp(B, nu)
    return B, nu, lo + frac * (hi - lo), lo


def crossover(sizes=(600, 2000, 6000), repeats=15) -> None:
    """The dual's two numeric backends on the same instances, interleaved (:func:`interleaved`):
    the measurement behind api.NUMPY_MIN_VARIABLES."""
    from workbench.allocation import api

    def forced(limit, B, nu, U):
        def run():
            api.NUMPY_MIN_VARIABLES = limit
            return allocate(B, nu, -U, U)
        return run

    print("backend crossover: allocate(..., method='dual') forced to each backend, calls interleaved")
    print(f"{'M':>5s} {'N':>6s} {'looped [us]':>12s} {'numpy [us]':>11s}")
    keep = api.NUMPY_MIN_VARIABLES
    try:
        for M in sizes:
            B, nu, U, _ = instance(2026 + M, M=M) if M <= 600 else large_instance(2026 + M, M)
            t = interleaved({"looped": forced(float("inf"), B, nu, U), "numpy": forced(0, B, nu, U)}, repeats)
            print(f"{M:5d} {B.shape[1]:6d} {t['looped'] * 1e6:12.1f} {t['numpy'] * 1e6:11.1f}")
    finally:
        api.NUMPY_MIN_VARIABLES = keep


#: issue 24's targets for allocate's defaults: (M, reference solver) -> least speed-up
TARGETS = {(6, "qpoases"): 5.0, (60, "daqp"): 1.0, (600, "daqp"): 5.0, (600, "osqp"): 30.0, (6000, "osqp"): 100.0}


def backend(N: int) -> str:
    """Which kernel allocate's defaults run at N columns."""
    from workbench.allocation.api import compiles

    if N >= NUMPY_MIN_VARIABLES:
        return "numpy"
    return "jit" if compiles(None) else "interp."


def warm_call(B, nu, U):
    """The first default call of a size: compiles (once, into the disk cache) or loads the kernel."""
    from workbench.codegen.compile import build_notices

    with build_notices(lambda notice: print(f"  ({notice.line()})", flush=True)):
        return allocate(B, nu, -U, U)


def solve_row(M: int, repeats: int, interpreted: bool) -> dict:
    """Median seconds per call of each solver at M (interleaved), and the checks of the answer."""
    B, nu, U, _ = instance(2026 + M, M=M) if M <= 600 else large_instance(2026 + M, M)
    N = B.shape[1]
    r = warm_call(B, nu, U)
    d, o = daqp_solve(B, nu, U), osqp_solve(B, nu, U)
    fns = {"default": lambda: allocate(B, nu, -U, U), "daqp": d, "osqp": o}
    if interpreted and N < NUMPY_MIN_VARIABLES:  # jit is ignored on the numpy path
        ri = allocate(B, nu, -U, U, jit=False)
        assert np.abs(ri.u - r.u).max() <= 1e-12 * U
        fns["interp"] = lambda: allocate(B, nu, -U, U, jit=False)
    if M < 600:
        fns["qpoases"] = lambda: allocate(B, nu, -U, U, method="qpoases")
    t = interleaved(fns, repeats)
    if M == 600:  # 1.4 s a call: three calls, apart
        t["qpoases"] = median_time(lambda: allocate(B, nu, -U, U, method="qpoases"), 3)
    u_ref = allocate(B, nu, -U, U, method="qpoases").u if M <= 600 else np.asarray(d()[0])
    t["kkt"] = kkt_residual(B, nu, r.u, r.multipliers, -U * np.ones(N), U * np.ones(N), np.ones(N))
    t["du"], t["its"], t["N"], t["backend"] = float(np.abs(r.u - u_ref).max()), r.iterations, N, backend(N)
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="M = 6, 60 only, 5 repeats")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--no-interpreted", action="store_true", help="skip the jit=False column")
    ap.add_argument("--crossover", action="store_true", help="also time the LOOPED and NUMPY backends at M = 600, 2000, 6000")
    args = ap.parse_args(argv)
    sizes = [6, 60] if args.quick else [6, 60, 600, 6000]
    repeats = 5 if args.quick else args.repeats
    print(f"machine: {describe()}")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"allocate(B, v, -U, U) with its defaults, kernel cache warm; median time per call over {repeats} "
          "rounds; U between u_lp and the pseudo-inverse's max|u|; ratios of the default")
    head = f"{'M':>5s} {'N':>6s} {'backend':>8s} {'default [us]':>12s} {'interp. [us]':>12s} {'qpOASES [us]':>13s} " \
           f"{'DAQP [us]':>10s} {'OSQP [us]':>10s} {'x qpOASES':>9s} {'x DAQP':>7s} {'x OSQP':>7s} " \
           f"{'max|du|':>9s} {'KKT':>8s} {'its':>4s}"
    print(head)
    nan = float("nan")
    rows = {}
    for M in sizes:
        t = rows[M] = solve_row(M, repeats, not args.no_interpreted)
        best = t["default"]
        print(f"{M:5d} {t['N']:6d} {t['backend']:>8s} {best * 1e6:12.1f} {t.get('interp', nan) * 1e6:12.1f} "
              f"{t.get('qpoases', nan) * 1e6:13.1f} {t['daqp'] * 1e6:10.1f} {t['osqp'] * 1e6:10.1f} "
              f"{t.get('qpoases', nan) / best:9.1f} {t['daqp'] / best:7.2f} {t['osqp'] / best:7.1f} "
              f"{t['du']:9.1e} {t['kkt']:8.1e} {t['its']:4d}")
        sys.stdout.flush()
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("issue 24's targets (allocate's defaults, this run):")
    for (M, ref), target in TARGETS.items():
        if M in rows:
            ratio = rows[M][ref] / rows[M]["default"]
            print(f"  M = {M:4d}: {ratio:6.2f}x {ref} (target {target:g}x): {'met' if ratio >= target else 'NOT met'}")
    if args.crossover:
        crossover(repeats=repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
