"""`workbench feasibility --json` prints exactly one JSON document on stdout (workers stay quiet)."""

import json
import subprocess
import sys

import pytest


@pytest.mark.slow  # a JIT map in a subprocess (two workers)
def test_json_stdout_is_clean(tmp_path):
    out = tmp_path / "map"
    proc = subprocess.run([sys.executable, "-m", "workbench", "feasibility", "--grid", "--T", "5", "--J", "5,20",
                           "--set", "simulation.t_final=2", "--tolerance", "1", "--resolution", "0.5", "--jit", "--out", str(out), "--json",
                           "--quiet", "--no-plots", "--workers", "2"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # fails on any stray solver text
    assert proc.stdout.startswith("{")  # not even a blank line before it
    assert [(p["T_des"], p["J_des"]) for p in doc["points"]] == [(5.0, 5.0), (5.0, 20.0)]
    assert all(p["status"] == "ok" and p["u_sat_min"] >= p["u_lp_steady_max"] for p in doc["points"])
    assert doc["fit"]["thesis"]["c0"] == 12.0
