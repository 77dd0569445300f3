"""Closed-loop steps per second of thesis-3.4 for each allocation.

Usage: python benchmarks/bench_simulate.py [--repeats 5] [--t-final 5]

Each case is set up once (Functions and solvers built: the setup time is reported separately)
and run ``--repeats`` times; the median wall time of ``ClosedLoop.run`` gives steps/s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe  # noqa: E402

from workbench.config.scenario import load_scenario  # noqa: E402
from workbench.simulation import ClosedLoop  # noqa: E402

CASES = [
    ("pinv (145)", {"allocation.method": "pinv"}),
    ("saturated (146), U = 1e3 (never binds)", {"allocation.method": "saturated", "allocation.u_max": 1e3}),
    ("saturated (146), U = 25 (Table 13)", {"allocation.method": "saturated", "allocation.u_max": 25.0}),
    ("saturated (146), U = 15 (binds, feasible)", {"allocation.method": "saturated", "allocation.u_max": 15.0}),
    ("saturated (146), U = 5 (infeasible, best effort)", {"allocation.method": "saturated", "allocation.u_max": 5.0}),
    ("saturated (146) with IPOPT, U = 15", {"allocation.method": "saturated", "allocation.u_max": 15.0,
                                            "allocation.solver": "ipopt"}),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--t-final", type=float, default=5.0)
    args = ap.parse_args(argv)
    print(f"machine: {describe()}")
    print(f"thesis-3.4, dt = 1e-3, t_final = {args.t_final:g} s, median of {args.repeats} runs")
    print(f"{'case':52s} {'setup [s]':>10s} {'run [s]':>9s} {'steps/s':>10s} {'vs pinv':>8s}")
    base = None
    for name, over in CASES:
        sc = load_scenario("thesis-3.4", {"simulation.t_final": args.t_final, **over})
        t0 = time.perf_counter()
        loop = ClosedLoop(sc)
        setup = time.perf_counter() - t0
        times = [loop.run().wall_time_s for _ in range(args.repeats)]
        med = statistics.median(times)
        rate = sc.simulation.n_steps / med
        base = base or rate
        print(f"{name:52s} {setup:10.3f} {med:9.3f} {rate:10.0f} {rate / base:8.2f}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
