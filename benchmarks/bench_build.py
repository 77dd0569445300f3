"""Cold and warm JIT builds of the engine's step on thesis-3.4: the setup of a closed loop with an
empty cache (the compiler runs) and again with that cache (the library is loaded).

Usage: python benchmarks/bench_build.py [--quick]

Cases: the pinv (145) step and the dual (146) step at U = 15 as ``workbench simulate`` builds them
(one library: step, row and chunk), and a feasibility point's library (the dual step with and
without B and ν recorded, and the lane kernel).  For the two simulate cases the same Functions are
also compiled as separate libraries, one each (what the engine did before), in the same run.  The
times are setups, graph building included (the warm time is that, plus generating the C, hashing
it and loading the library); each case uses a fresh temporary cache.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe  # noqa: E402

from workbench.codegen import compile as codegen  # noqa: E402
from workbench.config.scenario import load_scenario  # noqa: E402
from workbench.config.settings import Compile  # noqa: E402
from workbench.simulation.kernels import Family  # noqa: E402
from workbench.systems.closed_loop import ClosedLoop  # noqa: E402

SAT = {"allocation.method": "saturated", "allocation.solver": "dual", "allocation.u_max": 15.0}
CASES = [("simulate, pinv (145)", {"allocation.method": "pinv"}, Family()),
         ("simulate, dual (146) U = 15", SAT, Family()),
         ("feasibility point (dual, recorded, lanes)", SAT, Family((False, True), lanes=True))]


def _setup(sc, family) -> tuple[float, ClosedLoop]:
    t0 = time.perf_counter()
    loop = ClosedLoop(sc, compile=Compile.JIT, family=family)
    return time.perf_counter() - t0, loop


def _kib(folder: str) -> float:
    return sum(p.stat().st_size for p in Path(folder).glob("*.so")) / 1024


def _separately(loop: ClosedLoop, folder: str) -> float:
    """The window's step, row and chunk compiled one library each (the engine before the families)."""
    k = loop.engine.kernels
    fns = [k.symbolic_step(False), k.symbolic_row(False), k._chunk_graph(k.rows_per_chunk, False)]
    t0 = time.perf_counter()
    for fn in fns:
        codegen.jit(fn, Path(folder), optimisation=k.strategy.optimisation)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the simulate cases only")
    args = ap.parse_args(argv)
    print(describe())
    print(f"JIT: {codegen.describe()}")
    if codegen.compiler() is None:
        print("no C compiler: nothing to build")
        return 0
    print(f"{'case':44s} {'cold s':>8s} {'warm s':>8s} {'library kB':>11s} {'separately s':>13s}")
    for name, over, family in CASES[:2] if args.quick else CASES:
        sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.1, **over})
        with tempfile.TemporaryDirectory(prefix="wb-bench-build-") as cache, \
                tempfile.TemporaryDirectory(prefix="wb-bench-apart-") as apart:
            os.environ["WORKBENCH_CACHE"] = cache
            cold, loop = _setup(sc, family)
            warm, _ = _setup(sc, family)
            size = _kib(cache)
            alone = "" if family.lanes else f"{_separately(loop, apart):13.1f}"
        print(f"{name:44s} {cold:8.1f} {warm:8.2f} {size:11.0f} {alone:>13s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
