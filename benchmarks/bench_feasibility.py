"""Wall time of the feasibility map (Section 3.5) on this machine.

Usage::

    python benchmarks/bench_feasibility.py --jit                      # the default 7×7 map by the scan (issue 8)
    python benchmarks/bench_feasibility.py --jit --method bisection   # today's bisection definition (issue 7)
    python benchmarks/bench_feasibility.py --quick                    # a 2×2 grid (T, J ∈ {5, 20}), t_final 8 s

Runs :func:`workbench.feasibility.run_grid` into a temporary folder on a local process pool of
``--workers`` (default all cores) and prints the wall time, the mean time per point, the closed-loop
runs made and the machine.  ``--repeats N`` gives the median of N runs.  ``--jit`` compiles the
step (cached on disk: the first run on a machine pays ~20-30 s of compilation once).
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
from workbench.feasibility.executors import default_workers  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2×2 grid at t_final = 8 s")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--method", choices=("scan", "bisection"), default="scan")
    ap.add_argument("--resolution", type=float, default=0.05)
    ap.add_argument("--jit", action="store_true")
    args = ap.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
