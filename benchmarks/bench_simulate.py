"""The closed-loop engine on thesis-3.4: run time per case, interpreted and JIT-compiled, against a
hand-written numpy + DAQP loop; and a 1000-agent swarm.

Usage: python benchmarks/bench_simulate.py [--repeats 5] [--t-final 20] [--quick] [--breakdown]

Each case is set up once (Functions built; with JIT compiled or loaded from the disk cache --
setup is reported separately) and run ``--repeats`` times (once if a run takes over 2 s); the
median of ``wall_time_s`` (the run itself) is reported, with µs per step.  The numpy + DAQP loop (benchmarks/reference_loop.py,
the same model and controller formulas, DAQP through its own Python API) is timed in the same
run; ratios are against it.  ``--breakdown`` times the parts of the JIT pinv step in one run: RK4
alone (u held at 0: the four stages of (88) with u^in), the controller (139)-(142) with (145)
alone, and the whole step (2 000-step ``mapaccum`` chunks, median of 15 calls).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe  # noqa: E402
from reference_loop import ReferenceLoop  # noqa: E402

from workbench.config.scenario import load_scenario  # noqa: E402
from workbench.config.settings import Compile  # noqa: E402
from workbench.systems.closed_loop import ClosedLoop  # noqa: E402

SAT = {"allocation.method": "saturated", "allocation.solver": "dual"}
CASES = [
    ("pinv (145)", {"allocation.method": "pinv"}),
    ("saturated (146) dual, U = 40 (never binds)", {**SAT, "allocation.u_max": 40.0}),
    ("saturated (146) dual, U = 25 (Table 13)", {**SAT, "allocation.u_max": 25.0}),
    ("saturated (146) dual, U = 15 (binds, some best effort)", {**SAT, "allocation.u_max": 15.0}),
    ("saturated (146) dual, U = 5 (best effort every step)", {**SAT, "allocation.u_max": 5.0}),
]
REFERENCE = [("saturated (146) qpOASES reference path, U = 40", {**SAT, "allocation.solver": "qpoases",
                                                                   "allocation.u_max": 40.0})]


def _case(name, over, t_final, compile, repeats):
    sc = load_scenario("thesis-3.4", {"simulation.t_final": t_final, **over})
    t0 = time.perf_counter()
    loop = ClosedLoop(sc, compile=compile)
    setup = time.perf_counter() - t0
    times = [loop.run().wall_time_s]
    if times[0] < 2.0:  # slow cases (several seconds a run) are run once
        times += [loop.run().wall_time_s for _ in range(repeats - 1)]
    return setup, statistics.median(times), min(times), sc.simulation.n_steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--quick", action="store_true", help="2 s horizons, 3 repeats, no 1000-agent case")
    ap.add_argument("--breakdown", action="store_true", help="where a JIT pinv step's time goes")
    args = ap.parse_args(argv)
    if args.breakdown:
        return breakdown()
    if args.quick:
        args.repeats, args.t_final = 3, 2.0
    print(f"machine: {describe()}")
    print(f"thesis-3.4, dt = 1e-3, t_final = {args.t_final:g} s, median of {args.repeats} runs (wall_time_s)")
    ref_times = []
    loop = ReferenceLoop(40.0)
    for _ in range(1 if args.t_final > 5 else max(1, min(3, args.repeats))):
        t0 = time.perf_counter()
        loop.run(args.t_final)
        ref_times.append(time.perf_counter() - t0)
    ref = statistics.median(ref_times)
    n = int(round(args.t_final / 1e-3))
    print(f"{'numpy + DAQP loop, U = 40 (benchmarks/reference_loop.py)':58s} {'':>9s} {ref:9.3f} s "
          f"{ref / n * 1e6:8.2f} µs/step")
    print(f"{'case':58s} {'setup':>9s} {'run':>11s} {'per step':>13s} {'vs numpy+DAQP':>14s} {'best run':>9s}")
    for compile in (Compile.NONE, Compile.JIT):
        for name, over in CASES + (REFERENCE if compile is Compile.NONE else []):
            setup, med, best, steps = _case(name, over, args.t_final, compile, args.repeats)
            print(f"{name + ' [' + compile.value + ']':58s} {setup:8.2f}s {med:9.4f} s {med / steps * 1e6:8.2f} µs/step "
                  f"{ref / med:12.1f}x {best / steps * 1e6:8.2f} µs", flush=True)
    if not args.quick:
        t0 = time.perf_counter()
        sc = load_scenario("swarm-1000", {"simulation.t_final": 1.0})
        big = ClosedLoop(sc, compile=Compile.JIT)
        setup = time.perf_counter() - t0
        r = big.run()
        print(f"swarm-1000 (M = 1000, cut-off 3), 1 s at dt = 1e-3, JIT kernel: load + setup {setup:.1f} s, "
              f"run {r.wall_time_s:.1f} s, total {setup + r.wall_time_s:.1f} s, status {r.status.value}")
    return 0


def breakdown() -> int:
    import casadi as ca
    import numpy as np

    from workbench.codegen.compile import FastCall, jit

    print(f"machine: {describe()}")
    sc = load_scenario("thesis-3.4", {"allocation.method": "pinv"})
    loop = ClosedLoop(sc, compile=Compile.JIT)
    e, n = loop.engine, 2000
    zs, ts, ps = ca.SX.sym("z", e.nz), ca.SX.sym("t"), ca.SX.sym("p", e.p.size)
    u_p = e.control_pinv(zs, ts, ps)[2]
    parts = {  # each a recurrence, so that nothing is optimised away
        "RK4 alone (u = 0)": ca.Function("rk4", [zs, ts, ps], [e.integrate(zs, ca.DM.zeros(e.N), ts, ps)]),
        "controller (139)-(142) + (145) alone": ca.Function("ctl", [zs, ts, ps], [zs + 1e-300 * ca.vertcat(u_p, u_p)]),
    }
    z0 = loop.swarm.z0
    tv = 1e-3 * np.arange(n).reshape(1, -1)
    zm, tm = ca.MX.sym("z", e.nz), ca.MX.sym("t", 1, n)
    rows = []
    for name, f in parts.items():
        o = f.mapaccum("acc", n, [0], [0])(zm, tm, ca.repmat(ca.DM(e.p), 1, n))
        rows.append((name, f.n_instructions(), FastCall(jit(ca.Function(f.name() + "_chunk", [zm, tm], [o[:, -1]]))), z0))
    sm = ca.MX.sym("s", e.state_size)
    o = e.step.mapaccum("acc", n, [0], [0])(sm, tm, ca.repmat(ca.DM(e.p), 1, n), ca.repmat(ca.DM(loop.bounds.vector()), 1, n))
    rows.append(("the pinv step (with its log)", e.step.n_instructions(),
                 FastCall(jit(ca.Function("step_chunk", [sm, tm], [o[0][:, -1]]))), e.initial_state(z0)))
    print(f"{'part (JIT, mapaccum of 2000 steps)':40s} {'SX instr.':>10s} {'µs/step':>9s}")
    for name, count, fn, x0 in rows:
        times = []
        for _ in range(15):
            t0 = time.perf_counter()
            fn(x0, tv)
            times.append(time.perf_counter() - t0)
        print(f"{name:40s} {count:10d} {statistics.median(times) / n * 1e6:9.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
