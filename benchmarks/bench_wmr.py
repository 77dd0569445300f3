"""The two-layer WMR swarm (Chapter 5): thesis-5.4's run and the whole T_swarm study.

Usage: python benchmarks/bench_wmr.py [--t-final 20] [--repeats 3] [--allocation pinv|scenario]

Targets (issue 9): thesis-5.4's 20 s in under 2 s of wall_time_s; the T_swarm study
(0.1, 0.25, 0.5, 1, 2 s), setup included, under 1 minute.  ``--allocation scenario`` uses the
scenario's (146) as written (the dual solver); ``pinv`` (default until the dual is on main) uses
(145), which in thesis-5.4 never leaves the box ±50 and so equals (146) at every step.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe  # noqa: E402

from workbench.config.scenario import read_scenario  # noqa: E402
from workbench.systems import wmr_swarm as W  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--allocation", choices=("pinv", "scenario"), default="pinv")
    ap.add_argument("--jit", action="store_true", help="also the JIT-compiled step (compiled once, cached on disk)")
    args = ap.parse_args(argv)
    ov = {"simulation.t_final": args.t_final}
    if args.allocation == "pinv":
        ov["allocation.method"] = "pinv"
    raw, name = read_scenario("thesis-5.4", ov)
    sc = W.load(raw, name)
    print(f"machine: {describe()}")
    print(f"thesis-5.4, dt = {sc.swarm.simulation.dt:g}, t_final = {args.t_final:g} s, allocation {args.allocation}")
    t0 = time.perf_counter()
    loop = W.WmrSwarmLoop(sc)
    setup = time.perf_counter() - t0
    runs = [loop.run() for _ in range(args.repeats)]
    wall = statistics.median(r.wall_time_s for r in runs)
    steps = sc.swarm.simulation.n_steps
    print(f"{'case':40s} {'setup [s]':>10s} {'run [s]':>9s} {'steps/s':>10s}")
    print(f"{'thesis-5.4 (one run)':40s} {setup:10.3f} {wall:9.3f} {steps / wall:10.0f}"
          f"   target < 2 s: {'met' if wall < 2.0 * args.t_final / 20.0 else 'NOT met'}")
    if args.jit:
        from workbench.config.settings import Compile

        t0 = time.perf_counter()
        jl = W.WmrSwarmLoop(sc, Compile.JIT)
        jsetup = time.perf_counter() - t0
        jwall = statistics.median(jl.run().wall_time_s for _ in range(args.repeats))
        print(f"{'thesis-5.4, JIT (setup: compile or cache)':40s} {jsetup:10.3f} {jwall:9.3f} {steps / jwall:10.0f}")
    t0 = time.perf_counter()
    rows = W.t_swarm_study(sc, (0.1, 0.25, 0.5, 1.0, 2.0))
    total = time.perf_counter() - t0
    print(f"{'T_swarm study, 5 runs (setup included)':40s} {sum(r.setup_s for r in rows):10.3f} "
          f"{sum(r.wall_time_s for r in rows):9.3f} {5 * steps / sum(r.wall_time_s for r in rows):10.0f}"
          f"   total {total:.1f} s, target < 60 s: {'met' if total < 60 * args.t_final / 20.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
