"""Run every benchmark: python benchmarks/run.py [--quick]

Each ``bench_*.py`` beside this file runs in its own process and prints its figures and the
machine, with the settings ``benchmarks/README.md`` quotes (``FULL``; the feasibility map with
JIT: interpreted, the scan map alone takes about 20 minutes).  ``--quick`` passes a shorter
setting to those that have one instead.
"""

import subprocess
import sys
from pathlib import Path

QUICK = {"bench_simulate.py": ["--quick"], "bench_large.py": ["--quick"], "bench_feasibility.py": ["--quick"],
         "bench_build.py": ["--quick"],
         "bench_identify.py": [], "bench_allocation.py": ["--quick"],
         "bench_wmr.py": ["--t-final", "2", "--repeats", "1"]}
FULL = {"bench_feasibility.py": ["--jit"], "bench_wmr.py": ["--jit"], "bench_allocation.py": ["--crossover"],
        "bench_identify.py": ["--repeats", "3"]}


def main() -> int:
    quick = "--quick" in sys.argv[1:]
    here = Path(__file__).resolve().parent
    status = 0
    for script in sorted(here.glob("bench_*.py")):
        print(f"\n=== {script.name} ===", flush=True)
        extra = (QUICK if quick else FULL).get(script.name, [])
        status |= subprocess.call([sys.executable, str(script), *extra])
    return status


if __name__ == "__main__":
    sys.exit(main())
