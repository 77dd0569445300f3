"""Large swarms (issue 24): whole-process times of the three large-swarm commands, and where a step goes.

    python benchmarks/bench_large.py [--quick] [--no-profile]

Each case is the CLI command run in its own process (``workbench simulate ... --quiet --out DIR``,
figures and files included, the JIT cache as it is), timed from outside: wall time, the process's
CPU time (user + system, the compiler's included) and peak RSS.  The machine is shared, so the CPU
time is the steadier figure.  Cases (issue 24's targets on 2 cores):

* ``swarm-1000 --set t_final=20`` (target: under 20 s);
* ``swarm-10000 --set t_final=1`` (target: under 60 s and 4 GiB);
* all pairs at M = 1000: ``benchmarks/all-pairs-1000.toml --set t_final=1`` (swarm-1000 without its
  cut-off: Section 3.4's settings with 1000 agents, pinv; target: under 30 s).

Then, unless ``--no-profile``, a per-step profile of each scenario's step (each part called
through ``FastCall``, median of 15): the pair kernel (u^in and the closest pair, as the step's
first stage asks for them), u^in alone (RK4's later stages), the dynamics (one kernel and (88)),
RK4 (four), the controller with (145), the whole step.  ``--quick``: 2 s of swarm-1000, 0.1 s of the others.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from machine import describe  # noqa: E402

ALL_PAIRS = str(HERE / "all-pairs-1000.toml")
CASES = [("swarm-1000", "swarm-1000", 20.0, 2.0), ("swarm-10000", "swarm-10000", 1.0, 0.1),
         ("all pairs, M = 1000", ALL_PAIRS, 1.0, 0.1)]


def _command(target: str, t_final: float, out: str) -> list[str]:
    """The CLI command in a process that prints its own peak RSS (bytes) last on stderr (a
    process's children's peak is the largest so far, not this one's)."""
    argv = ["simulate", target, "--set", f"t_final={t_final:g}", "--quiet", "--out", out]
    code = ("import resource, sys; from workbench.cli.main import main; c = main(%r); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, file=sys.stderr); sys.exit(c)" % argv)
    return [sys.executable, "-c", code]


def whole_process(target: str, t_final: float) -> dict:
    """Wall, CPU (user + system, children included) and peak RSS of one CLI run."""
    with tempfile.TemporaryDirectory(prefix="bench-large-") as out:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        proc = subprocess.run(_command(target, t_final, out), capture_output=True, text=True)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode:
        raise RuntimeError(f"{target} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "rss_gib": int(proc.stderr.strip().splitlines()[-1]) / 1024**3}


def _timed(fn, *args, repeats: int = 5) -> float:
    fn(*args)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def step_profile(target: str) -> dict[str, float]:
    """ms per call of each part of one step, every compiled Function called through ``FastCall``
    (numbers in and out of numpy buffers, a few µs of Python a call)."""
    import casadi as ca
    import numpy as np

    from workbench.codegen.compile import FastCall
    from workbench.config.scenario import load_scenario
    from workbench.config.settings import Compile
    from workbench.control.virtual import model_for
    from workbench.systems.closed_loop import ClosedLoop
    from workbench.systems.energetic import _kernels

    sc = load_scenario(target, {"simulation.t_final": 1.0})
    loop = ClosedLoop(sc, compile=Compile.JIT)
    eng, n, M = loop.engine, sc.dimension, sc.M
    z, p, aux = loop.initial_state(), eng.p.copy(), eng.system.auxiliary
    if aux is not None:
        p[p.size - aux.size :] = aux.refresh(z)[0]
    lists = p[p.size - aux.size :] if aux is not None else np.zeros(0)
    model = model_for(sc, interaction_input=True)
    kernel, _ = _kernels(sc, model, aux, Compile.JIT)
    values = [sc.interaction.parameters[k] for k in model.interaction.parameter_names]
    x, u0 = z[: n * M].reshape(M, n).T, np.zeros(eng.N)
    xs = [ca.MX.sym(f"a{i}", kernel.sparsity_in(i)) for i in range(3)]
    u_only = ca.Function("u_in_only", xs, [kernel(*xs)[0]])  # RK4's later stages: no closest pair
    parts = {"pair kernel (u^in + closest pair)": (kernel, (x, values, lists)), "u^in alone": (u_only, (x, values, lists)),
             "dynamics (88)": (eng.system.dynamics, (z, u0, 0.0, p)), "RK4": (eng.integrate, (z, u0, 0.0, p)),
             "controller + (145)": (eng.control_pinv, (z, 0.0, p)),
             "whole step": (eng.step, (eng.initial_state(z), 0.0, p, loop.bounds.vector()))}
    return {name: 1e3 * _timed(FastCall(fn), *args, repeats=15) for name, (fn, args) in parts.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter horizons (module docstring)")
    ap.add_argument("--no-profile", action="store_true", help="whole-process times only")
    args = ap.parse_args(argv)
    print(describe())
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    for label, target, t_final, quick in CASES:
        tf = quick if args.quick else t_final
        r = whole_process(target, tf)
        print(f"{label}, t_final = {tf:g} s: wall {r['wall_s']:.1f} s, CPU {r['cpu_s']:.1f} s, "
              f"peak RSS {r['rss_gib']:.2f} GiB", flush=True)
    if not args.no_profile:
        for label, target, _, _ in CASES:
            prof = step_profile(target)
            print(f"{label}, ms a call: " + ", ".join(f"{k} {v:.3f}" for k, v in prof.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
