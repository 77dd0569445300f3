"""Shared settings of the feasibility tests.

Closed-loop tests use a shortened horizon: ``simulation.t_final`` = 8 s (the steady-state window
is its second half, [4, 8] s) instead of the thesis's 20 s, so that the directory runs in a few
minutes on a 2-core machine.  The full-length numbers are in the report and the benchmark.
"""

import os
import subprocess
import sys

import pytest

from tests.conftest import computed_once


def run_cli(*args, timeout=600, cwd=None):
    """``workbench feasibility ...`` in a subprocess: (returncode, stdout, stderr)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.run([sys.executable, "-m", "workbench", "feasibility", *args], capture_output=True, text=True,
                       timeout=timeout, cwd=cwd, env=env)
    return p.returncode, p.stdout, p.stderr


@pytest.fixture
def cli():
    return run_cli


#: horizon of the closed-loop acceptance tests (steady window [4, 8] s)
T_FINAL = 8.0
#: δ of the acceptance map: twice the default 0.05 (the short mode of this directory: half the
#: scanned U; boundaries are still refined to the default 0.025, in two rounds instead of one).
#: The default-resolution map is the report's (reports/section_3_5, 7×7 at δ = 0.05).
RESOLUTION = 0.1


@pytest.fixture(scope="session")
def grid():
    """The 2×2 map T, J ∈ {5, 20} by the scan (CLI, JIT, 8 s): (DIR, rows, {(T, J): row}, fit, stderr)."""
    import csv
    import json

    def compute(folder):
        rc, _, err = run_cli("--grid", "--T", "5,20", "--J", "5,20", "--out", str(folder / "map"), "--workers", "2",
                             "--jit", "--resolution", str(RESOLUTION), "--set", f"simulation.t_final={T_FINAL}")
        (folder / "stderr.txt").write_text(err)
        assert rc == 0, err

    # once per run: test_acceptance.py and test_independent.py may sit on two workers
    folder = computed_once("acceptance-map", compute)
    out, err = folder / "map", (folder / "stderr.txt").read_text()
    with open(out / "feasibility.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    u = {(float(r["T_des"]), float(r["J_des"])): r for r in rows}
    return out, rows, u, json.loads((out / "fit.json").read_text()), err
