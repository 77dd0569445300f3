"""A point infeasible even at --u-upper is reported as out of reach, never as a number.

Tiny closed loop (``simulation.t_final`` = 3 s) and --u-upper 5 (Fig. 12's bound, far below the
minimum allowable value).
"""

import csv
import json

import pytest


@pytest.mark.slow  # a JIT map in a subprocess
def test_out_of_reach_is_an_empty_cell(cli, tmp_path):
    out = tmp_path / "o"
    rc, stdout, err = cli("--grid", "--T", "5", "--J", "5,20", "--u-upper", "5", "--out", str(out), "--workers", "1", "--jit",
                          "--set", "simulation.t_final=3")
    assert rc == 0, err
    with open(out / "feasibility.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    for r in rows:
        assert r["status"] == "out_of_reach"
        assert r["u_sat_min"] == "" and r["u_sat_robust"] == "" and r["u_sat_min_transient"] == ""
        assert r["u_lp_steady_max"] == "" and r["n_intervals"] == "0"
        assert float(r["u_pinv_steady_max"]) > 5
    fit = json.loads((out / "fit.json").read_text())
    assert fit["n_points"] == 0 and fit["n_excluded"] == 2 and fit["tight"] is None
    assert "out_of_reach" in stdout
