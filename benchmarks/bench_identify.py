"""Benchmark: identify one 4-experiment, 15 s, 25 Hz servo file, model building included.

Run ``python benchmarks/bench_identify.py [--repeats N]``.  Each repeat clears the caches of
CasADi Functions, so it times everything ``workbench identify FILE`` does after start-up:
reading and validating the CSV, building the model, the equation-error start, the pooled
output-error fit, covariance and diagnostics, and the four per-experiment fits.  Target: < 2 s.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    import casadi

    from workbench.identification import generate, identify, load_data
    from workbench.identification import simulate
    from workbench.io import atomic_write_csv

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "servo.csv"
        atomic_write_csv(path, generate("servo", ["servo-multi"], noise=0.01, seed=0, rate=25.0, duration=15.0))
        cases = {"default (pooled + 4 per-experiment fits)": {},
                 "pooled output-error only": {"per_experiment": False},
                 "equation-error only": {"method": "equation-error", "per_experiment": False}}
        results = {}
        for label, kw in cases.items():
            times = []
            for _ in range(args.repeats):
                simulate.step_function.cache_clear()
                simulate.trajectory_function.cache_clear()
                simulate.segment_function.cache_clear()
                t0 = time.perf_counter()
                data = load_data(path)
                res = identify(data, **kw)
                times.append(time.perf_counter() - t0)
            results[label] = (statistics.median(times), min(times), max(times), res)
    n = sum(e.n for e in data.experiments)
    print(f"servo file: {len(data.experiments)} experiments x 15 s at 25 Hz ({n} samples); repeats: {args.repeats}")
    for label, (med, lo, hi, res) in results.items():
        print(f"  {label:<44} median {med:.3f} s  (min {lo:.3f}, max {hi:.3f})  a1={res.parameters['a1'].value:.4g}"
              f" a2={res.parameters['a2'].value:.4g} a3={res.parameters['a3'].value:.4g}")
    med = results["default (pooled + 4 per-experiment fits)"][0]
    print(f"target < 2 s: {'met' if med < 2.0 else 'NOT met'} ({med:.3f} s)")
    print(f"machine: {platform.platform()}; CPU {cpu_model()}; {os.cpu_count()} logical cores; "
          f"Python {sys.version.split()[0]}; casadi {casadi.__version__}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
