"""Wall time of the feasibility map (Section 3.5) on this machine.

Usage::

    python benchmarks/bench_feasibility.py --jit                      # the default 7×7 map by the scan (issue 8)
    python benchmarks/bench_feasibility.py --jit --method bisection   # today's bisection definition (issue 7)
    python benchmarks/bench_feasibility.py --quick                    # a 2×2 grid (T, J ∈ {5, 20}), t_final 8 s
    python benchmarks/bench_feasibility.py --jit --profile 10,10      # where one point's time goes

Runs :func:`workbench.feasibility.run_grid` into a temporary folder on a local process pool of
``--workers`` (default all cores) and prints the wall time, the mean time per point, the closed-loop
runs made and the machine.  ``--repeats N`` gives the median of N runs.  ``--jit`` compiles the
step (cached on disk: the first run on a machine pays ~20-30 s of compilation once).

``--profile T,J`` computes one point in this process and prints, per window, the probes (working,
failing), the closed-loop steps simulated (lanes × steps) and how many the restarts on the base run
saved, the share of steps where the box was active (the dual solver ran), and the CPU time per
simulated step; then the CPU cost of a step with (145) kept and with an active box, from two
batched windows of 16 lanes.  CPU time, not wall time: the machine may be shared.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe  # noqa: E402

from workbench.config.scenario import load_scenario  # noqa: E402
from workbench.feasibility import FeasibilitySettings, parse_spec, run_grid  # noqa: E402
from workbench.executors import default_workers  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2×2 grid at t_final = 8 s")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--method", choices=("scan", "bisection"), default="scan")
    ap.add_argument("--resolution", type=float, default=0.05)
    ap.add_argument("--jit", action="store_true")
    ap.add_argument("--profile", metavar="T,J", default=None, help="profile one point instead of the map")
    args = ap.parse_args(argv)
    if args.profile:
        return profile(args)
    if args.quick:
        T, J, overrides, label = parse_spec("5,20"), parse_spec("5,20"), {"simulation.t_final": 8.0}, "2×2 (T, J ∈ {5, 20}), t_final 8 s"
    else:
        T, J, overrides, label = parse_spec("5:20:7"), parse_spec("5:20:7"), {}, "7×7 default (5:20:7 × 5:20:7), t_final 20 s"
    from workbench.config.settings import Compile
    from workbench.feasibility.settings import Method

    settings = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", overrides), method=Method(args.method),
                                                 resolution=args.resolution,
                                                 compile=Compile.JIT if args.jit else Compile.NONE)
    workers = args.workers or default_workers()
    print(f"machine: {describe()}")
    print(f"grid: {label}, thesis-3.4, dt 1e-3, method {settings.method.value}"
          f"{f', resolution {settings.resolution:g}' if settings.method.value == 'scan' else ''}, "
          f"tolerance {settings.tolerance:g}, u_upper {settings.u_upper:g}, jit {args.jit}, "
          f"{workers} local workers, {args.repeats} run(s)", flush=True)
    walls, per_point = [], []
    for i in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run = run_grid(settings, T, J, Path(tmp) / "map", workers=workers, progress=True)
            walls.append(time.perf_counter() - t0)
            per_point.append(statistics.mean(r.wall_s for r in run.results))
            n_runs = sum(r.n_runs for r in run.results)
        print(f"run {i + 1}: wall {walls[-1]:.1f} s, mean per point {per_point[-1]:.1f} s (in a worker), "
              f"{n_runs} closed-loop runs", flush=True)
    print(f"median wall time: {statistics.median(walls):.1f} s for {len(T) * len(J)} points "
          f"(median per-point {statistics.median(per_point):.1f} s)")
    return 0


def profile(args) -> int:
    import numpy as np

    from workbench.config.settings import Compile
    from workbench.feasibility import point as P
    from workbench.simulation.engine import BoundSchedule, Engine

    T, J = (float(x) for x in args.profile.split(","))
    settings = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4"), resolution=args.resolution,
                                                 compile=Compile.JIT if args.jit else Compile.NONE)
    calls = []
    run_batch = Engine.run_batch

    def counted(self, state0, k0, k1, bounds_list, **kw):
        t0 = time.process_time()
        out = run_batch(self, state0, k0, k1, bounds_list, **kw)
        calls.append((k0, k1, out, time.process_time() - t0))
        return out

    Engine.run_batch = counted
    loop = P._loop_for(settings, T, J)
    loop.engine.prepare()
    t0 = time.process_time()
    r = P.compute_point_scan(settings, T, J)
    cpu = time.process_time() - t0
    Engine.run_batch = run_batch
    print(f"machine: {describe()}")
    print(f"point ({T:g}, {J:g}), resolution {settings.resolution:g}, jit {args.jit}: {cpu:.1f} s CPU, "
          f"{r.n_runs} closed-loop runs")
    for name, k0 in (("steady", int(round(loop.scenario.simulation.steady_state_start / loop.engine.dt))), ("transient", 0)):
        mine = [c for c in calls if c[0] == k0]
        trajs = [t for c in mine for t in c[2]]
        steps = sum(t.k_end - t.k0 for t in trajs)
        full = sum(t.k_end - c[0] for c in mine for t in c[2])
        active = sum(int((~t.log.kept).sum()) for t in trajs)
        ok = sum(t.status.finished for t in trajs)
        sec = sum(c[3] for c in mine)
        print(f"  {name:9s}: {len(trajs)} probes ({ok} working, {len(trajs) - ok} failing), {steps} steps simulated "
              f"(restarts saved {full - steps}), box active at {100 * active / max(1, steps):.0f} % of them, "
              f"{sec:.1f} s CPU = {1e6 * sec / max(1, steps):.2f} µs per simulated step")
    e = loop.engine
    s_ss = e.run_window(e.initial_state(loop.initial_state()), 0, 10000, BoundSchedule.symmetric(200.0, e.N)).state_end
    for label, U in (("(145) kept", 200.0), ("box active", 16.0)):
        e.run_batch(s_ss, 10000, 10250, [BoundSchedule.symmetric(U, e.N)] * 16, chunk_steps=250)
        t0 = time.process_time()
        tr = e.run_batch(s_ss, 10000, 15000, [BoundSchedule.symmetric(U, e.N)] * 16, chunk_steps=250)
        sec = time.process_time() - t0
        share = float(np.mean([(~t.log.kept).mean() for t in tr]))
        print(f"  step cost, {label} (U = {U:g}, box active at {100 * share:.0f} % of steps): "
              f"{1e6 * sec / (16 * 5000):.2f} µs CPU per lane-step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
