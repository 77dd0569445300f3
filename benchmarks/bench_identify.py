"""Benchmark: identification of the committed servo and WMR files, single and multiple shooting.

Run ``python benchmarks/bench_identify.py [--repeats N]``.  Each repeat clears the caches of
CasADi Functions, so it times everything ``workbench identify FILE --no-per-experiment`` does after
start-up: reading and validating the CSV, building the model, the robust equation-error start, the
two continuation stages of the output-error fit (multiple shooting through ``nlpsol``, or
single-shooting Levenberg-Marquardt), covariance and diagnostics.  Targets (issue 12): multiple
shooting < 2 s on the servo file and < 5 s on the WMR file, and equal to the single-shooting
answer to 1e-6 relative.  Also timed: the default servo command with its per-experiment fits.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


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
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    import casadi

    from workbench.identification import identify, load_data, make_geometry, simulate

    geometry = make_geometry(toml_file=ROOT / "data" / "identification" / "wmr_geometry.toml")
    files = {"servo": (ROOT / "data" / "identification" / "servo_multi.csv", None, 2.0),
             "wmr": (ROOT / "data" / "identification" / "wmr_multi.csv", geometry, 5.0)}
    results, ok = {}, True
    for model, (path, geo, target) in files.items():
        cases = {"single shooting": {"per_experiment": False},
                 "multiple shooting (nlpsol)": {"per_experiment": False, "shooting": "multiple"}}
        if model == "servo":
            cases["default (pooled + per-experiment fits)"] = {}
        for label, kw in cases.items():
            times = []
            for _ in range(args.repeats):
                for f in (simulate.step_function, simulate.trajectory_function, simulate.segment_function):
                    f.cache_clear()
                t0 = time.perf_counter()
                res = identify(load_data(path), geometry=geo, **kw)
                times.append(time.perf_counter() - t0)
            results[(model, label)] = (statistics.median(times), min(times), max(times), res)
        single = results[(model, "single shooting")][3]
        multi = results[(model, "multiple shooting (nlpsol)")][3]
        rel = max(abs(multi.estimates[k].value / single.estimates[k].value - 1) for k in single.estimates)
        med = results[(model, "multiple shooting (nlpsol)")][0]
        met = med < target and rel < 1e-6
        ok &= met
        print(f"{model}: {path.name} ({single.data['samples']} samples, {len(single.data['experiments'])} experiments)"
              f"; repeats {args.repeats}")
        for (m, label), (md, lo, hi, res) in results.items():
            if m == model:
                print(f"  {label:<42} median {md:.3f} s (min {lo:.3f}, max {hi:.3f}); iterations {res.fit.iterations}")
        print(f"  multiple vs single shooting: max relative difference {rel:.2e}; target < {target:g} s and "
              f"< 1e-6: {'met' if met else 'NOT met'}")
    print(f"machine: {platform.platform()}; CPU {cpu_model()}; {os.cpu_count()} logical cores; "
          f"load {os.getloadavg()[0]:.2f}; Python {sys.version.split()[0]}; casadi {casadi.__version__}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
