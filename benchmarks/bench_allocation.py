"""Saturated allocation (146) from Python: the dual solver against qpOASES, DAQP and OSQP.

Usage: python benchmarks/bench_allocation.py [--quick] [--repeats 15] [--no-jit] [--crossover]

Instances: n = 2, k = 4, B of (139) from the closed forms (134), (136), (138) (tests/core/reference.py)
at a random state (seeded), ν random, U halfway between the least ‖u‖∞ (u_lp, the LP of
workbench.allocation.linf) and the pseudo-inverse's ‖u‖∞, so that the box is active and (146)
feasible.  Each solver is timed per call (median over ``--repeats`` calls, cold: no warm start);
"max|Δu|" is against CasADi conic qpOASES (M ≤ 600) or DAQP (M = 6000), "KKT" the relative KKT
residual of the dual solver's answer.  The solvers' calls are interleaved (each solver in turn, ``--repeats``
rounds of 5 timed calls after 2 untimed ones: see ``interleaved``), so that the ratios compare
them under the same machine state.  "backend" is the dual's (docs/allocation.md): the LOOPED
CasADi Function, timed interpreted ("dual") and compiled with ``jit=True`` ("JIT", below
api.NUMPY_MIN_VARIABLES columns; the first call compiles or loads the disk cache), or numpy from
api.NUMPY_MIN_VARIABLES columns.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="M = 6, 60 only, 5 repeats")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--no-jit", action="store_true", help="skip the JIT column (no C compiler)")
    ap.add_argument("--crossover", action="store_true", help="also time the LOOPED and NUMPY backends at M = 600, 2000, 6000")
    args = ap.parse_args(argv)
    sizes = [6, 60] if args.quick else [6, 60, 600, 6000]
    repeats = 5 if args.quick else args.repeats
    print(f"machine: {describe()}")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"median time per call over {repeats} calls; U between u_lp and the pseudo-inverse's max|u|; "
          f"ratios use the best dual column")
    head = f"{'M':>5s} {'N':>6s} {'backend':>8s} {'dual [us]':>10s} {'JIT [us]':>9s} {'qpOASES [us]':>13s} " \
           f"{'DAQP [us]':>10s} {'OSQP [us]':>10s} {'x qpOASES':>9s} {'x DAQP':>7s} {'x OSQP':>7s} " \
           f"{'max|du|':>9s} {'KKT':>8s} {'its':>4s}"
    print(head)
    for M in sizes:
        B, nu, U, _ = instance(2026 + M, M=M) if M <= 600 else large_instance(2026 + M, M)
        N = B.shape[1]
        numpy_path = N >= NUMPY_MIN_VARIABLES
        r = allocate(B, nu, -U, U)
        d, o = daqp_solve(B, nu, U), osqp_solve(B, nu, U)
        fns = {"dual": lambda: allocate(B, nu, -U, U), "daqp": d, "osqp": o}
        if not args.no_jit and not numpy_path:  # allocate ignores jit on the numpy path
            rj = allocate(B, nu, -U, U, jit=True)  # compiles (or loads from the disk cache) once
            assert np.abs(rj.u - r.u).max() <= 1e-12
            fns["jit"] = lambda: allocate(B, nu, -U, U, jit=True)
        if M < 600:
            fns["qpoases"] = lambda: allocate(B, nu, -U, U, method="qpoases")
        t = interleaved(fns, repeats)
        t_dual, t_jit, t_daqp, t_osqp = t["dual"], t.get("jit", float("nan")), t["daqp"], t["osqp"]
        best = np.nanmin([t_dual, t_jit])
        t_qp = t.get("qpoases", float("nan"))
        if M == 600:  # 1.4 s a call: three calls, apart
            t_qp = median_time(lambda: allocate(B, nu, -U, U, method="qpoases"), 3)
        u_ref = allocate(B, nu, -U, U, method="qpoases").u if M <= 600 else np.asarray(d()[0])
        kkt = kkt_residual(B, nu, r.u, r.multipliers, -U * np.ones(N), U * np.ones(N), np.ones(N))
        du = float(np.abs(r.u - u_ref).max())
        print(f"{M:5d} {N:6d} {'numpy' if numpy_path else 'looped':>8s} {t_dual * 1e6:10.1f} {t_jit * 1e6:9.1f} "
              f"{t_qp * 1e6:13.1f} {t_daqp * 1e6:10.1f} {t_osqp * 1e6:10.1f} {t_qp / best:9.1f} "
              f"{t_daqp / best:7.2f} {t_osqp / best:7.1f} {du:9.1e} {kkt:8.1e} {r.iterations:4d}")
        sys.stdout.flush()
    if args.crossover:
        crossover(repeats=repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
