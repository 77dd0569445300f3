"""What Section 3.5's map must show, on the 2×2 grid T, J ∈ {5, 20} (issue 4).

Shortened horizon: ``simulation.t_final`` = 8 s, steady-state window [4, 8] s (the second
half), instead of 20 s, to keep this directory within a few minutes on 2 cores.  The bisection
tolerance is the issue's 0.1.  The full-length values are in the report.
"""

import csv
import json
import math

import pytest

from tests.feasibility.independent import IndependentSwarm, u_sat_min as independent_u_sat_min
from workbench.config.scenario import load_scenario

T_FINAL = 8.0


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    from tests.feasibility.conftest import run_cli

    out = tmp_path_factory.mktemp("accept") / "map"
    rc, stdout, err = run_cli("--grid", "--T", "5,20", "--J", "5,20", "--out", str(out), "--workers", "2",
                              "--set", f"simulation.t_final={T_FINAL}")
    assert rc == 0, err
    with open(out / "feasibility.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    u = {(float(r["T_des"]), float(r["J_des"])): r for r in rows}
    return out, rows, u, json.loads((out / "fit.json").read_text()), err


def val(row, key):
    return float(row[key])


def test_outputs(grid):
    out, rows, _, fit, err = grid
    assert list(rows[0].keys()) == ["T_des", "J_des", "u_sat_min", "u_sat_min_transient", "u_lp_steady_max",
                                    "u_pinv_steady_max", "n_bisection", "status", "wall_s"]
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert set(fit) >= {"tight", "least_squares", "thesis"}
    for name in ("tight", "least_squares", "thesis"):
        assert set(fit[name]) >= {"c0", "c1", "c2", "max_violation"}
    assert (fit["thesis"]["c0"], fit["thesis"]["c1"], fit["thesis"]["c2"]) == (12.0, 1.45, -0.20)
    assert (out / "surface.png").stat().st_size > 0 and (out / "contour.png").stat().st_size > 0
    assert "4/4 points" in err and "ETA" in err  # progress on stderr


def test_ordering(grid):
    u = grid[2]
    assert val(u[20, 5], "u_sat_min") > val(u[5, 5], "u_sat_min") > val(u[5, 20], "u_sat_min")


def test_closed_loop_minimum_is_above_the_lp_bound(grid):
    for r in grid[1]:
        assert val(r, "u_sat_min") >= val(r, "u_lp_steady_max")
        assert val(r, "u_lp_steady_max") > 0
        assert val(r, "u_sat_min") <= val(r, "u_pinv_steady_max") + 1e-9  # (145) itself is a feasible run


def test_tight_plane(grid):
    _, rows, _, fit, _ = grid
    c = fit["tight"]
    assert c["c1"] > 0 > c["c2"]
    assert c["max_violation"] == 0.0
    for r in rows:
        assert c["c0"] + c["c1"] * val(r, "T_des") + c["c2"] * val(r, "J_des") >= val(r, "u_sat_min")


@pytest.mark.parametrize("T, J", [(5.0, 5.0), (20.0, 5.0), (5.0, 20.0), (20.0, 20.0)])
def test_against_independent_closed_loop(grid, T, J):
    """u_sat_min and u_pinv_steady_max against tests/feasibility/independent.py (numpy RK4, own
    controller formulas, own dual-Newton QP, own bisection to 0.25), within 30 %."""
    row = grid[2][T, J]
    sc = load_scenario("thesis-3.4", {"targets.T_des": T, "targets.J_des": J, "simulation.t_final": T_FINAL})
    u_ind, u_pinv_ind = independent_u_sat_min(IndependentSwarm(sc), tol=0.25)
    assert math.isclose(val(row, "u_sat_min"), u_ind, rel_tol=0.30), (val(row, "u_sat_min"), u_ind)
    assert math.isclose(val(row, "u_pinv_steady_max"), u_pinv_ind, rel_tol=0.30)


def test_study_short_writes_the_report(grid, tmp_path):
    """studies/section_3_5.py --short, reusing this module's map (same settings: resumed, nothing recomputed)."""
    import subprocess
    import sys
    from pathlib import Path

    out_map = grid[0]
    before = (out_map / "feasibility.csv").read_text()
    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, str(root / "studies" / "section_3_5.py"), "--short", "--out", str(tmp_path / "r"),
                        "--map", str(out_map)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "[section_3_5" in p.stderr and "4/4 points" in p.stderr  # progress output
    assert (out_map / "feasibility.csv").read_text() == before
    text = (tmp_path / "r" / "report.md").read_text()
    for fig in ("fig12_inputs_u5.png", "fig13_residual_u5.png", "fig14_two_stage.png", "fig15_surface.png"):
        assert fig in text and (tmp_path / "r" / fig).exists()
    assert "| 20 | 5 |" in text and "thesis" in text and "What differs" in text
