"""The actuated plant at two scales (issue 23): thesis-5.4-lab tracks within its targets with its
wheels far from their voltage limit; thesis-5.4 at thesis scale saturates, warns so (exit 3 under
--strict) and keeps ξ within the anti-windup's bound; and a committed row of the Chapter 5
report reproduces from the command it quotes.

Slow: three full runs (about 20 s of CPU together)."""

import importlib.util
import json
import math
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from workbench.cli.main import main

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
REPORT = ROOT / "reports" / "chapter_5"


def _simulate(argv, out, capsys):
    code = main([*argv, "--out", str(out), "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    return code, err, json.loads((out / "summary.json").read_text())


def test_lab_scenario_tracks_within_its_voltage(tmp_path, capsys):
    """Its targets (issue 23), at its own t_final (80 s): RMS tracking error < 0.1 m over the whole
    run, max < 0.3 m, T and J within 5 % (the swarm model's and the robots' own), no warning, and
    no wheel ever at its limit -- the largest voltage used is under 0.8 U_lim."""
    code, err, s = _simulate(["simulate", "thesis-5.4-lab", "--plant", "actuated", "--strict"], tmp_path / "lab",
                             capsys)
    assert code == 0 and err == "" and s["warnings"] == [] and s["status"] == "completed"
    w = s["wmr"]
    whole = w["tracking"]["whole_run"]
    assert whole["t_from"] == 0.0 and whole["t_to"] == pytest.approx(80.0)
    assert max(whole["rms_error"]) < 0.1 and max(whole["max_error"]) < 0.3
    for part in (s["steady_state"], w["robots"]):
        assert part["T_rms_rel_error"] < 0.05 and part["J_rms_rel_error"] < 0.05
    act = w["actuator"]
    assert act["U_max_used"] < 0.8 * act["voltage_limit"]
    assert all(d["voltage_limit_share"] == 0.0 and d["guard_activations"] == 0 and d["starts_on_reference"]
               for d in w["diagnostics"])


def test_thesis_scale_saturates_warns_and_bounds_xi(tmp_path, capsys):
    """thesis-5.4 actuated (Table 9's servos): the robots spend most of the run at 2.5 V, the run
    warns actuator_saturated with the shares (exit 3 under --strict); along the run the speed
    command obeys |ξ| ≤ v_max (the anti-windup) and so |ξ − v| ≤ v_max + v_reach, v_reach the
    mean of the wheels' steady rim speeds at U_lim (the fastest the robot itself can go)."""
    out = tmp_path / "a54"
    code, err, s = _simulate(["simulate", "thesis-5.4", "--plant", "actuated", "--strict"], out, capsys)
    assert code == 3
    line = next(ln for ln in err.splitlines() if "[actuator_saturated]" in ln)
    assert "% of the time" in line and "WMR 1" in line
    diag = s["wmr"]["diagnostics"]
    assert [d["wmr"] for d in diag] == list(range(1, 7))
    assert all(d["voltage_limit_share"] > 0.5 for d in diag)
    assert any(x["code"] == "actuator_saturated" for x in s["warnings"])
    v_max = s["wmr"]["actuator"]["anti_windup_v_max"]
    from workbench.models.servo import steady_speed
    from workbench.systems.wmr_swarm import TABLE_9

    v_reach = 0.033 * (steady_speed(2.5, TABLE_9["a1_R"], TABLE_9["a2_R"], TABLE_9["a3_R"])
                       + steady_speed(2.5, TABLE_9["a1_L"], TABLE_9["a2_L"], TABLE_9["a3_L"])) / 2
    wmr = pd.read_csv(out / "wmr.csv")
    assert np.abs(wmr["xi"]).max() <= v_max * (1 + 1e-9)  # (wmr.csv holds 10 digits)
    assert np.abs(wmr["v"]).max() <= v_reach * (1 + 1e-6)  # the servos never exceed their steady speed
    gap = np.abs(wmr["xi"] - wmr["v"]).max()
    assert gap <= v_max + v_reach and gap == pytest.approx(max(d["max_xi_speed_gap"] for d in diag))
    assert (np.abs(wmr[["U_R", "U_L"]]) <= 2.5).all().all()


def _study():
    spec = importlib.util.spec_from_file_location("chapter_5", ROOT / "studies" / "chapter_5.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_actuated_row_reproduces(tmp_path, capsys, monkeypatch):
    """The lab row of reports/chapter_5/actuated.csv, rerun from the command it quotes (from the
    repository root, with the servos the study fitted, wmr_identified.json beside the report),
    agrees with the committed numbers to 1e-6 (relative)."""
    table = pd.read_csv(REPORT / "actuated.csv")
    assert "command" in table.columns, "reports/chapter_5 predates the quoted commands: regenerate the study"
    committed = table[table["case"] == "thesis-5.4-lab actuated"].iloc[0]
    argv = shlex.split(committed["command"])
    assert argv[0] == "workbench" and "--servo-params" in argv
    monkeypatch.chdir(ROOT)
    code, _, s = _simulate(argv[1:], tmp_path / "again", capsys)
    assert code == 0
    again = _study().row(committed["case"], s, committed["allocation"])
    cols = ["rms_error_max", "max_error_max", "rms_whole_max", "max_whole_max", "T_rel", "J_rel", "centre_rms",
            "robots_T_rel", "robots_J_rel", "robots_centre_rms", "U_max_used", "min_distance", "robots_min_distance",
            "u_ext_max", "xi_speed_gap_max"]
    for c in cols:
        assert math.isclose(again[c], float(committed[c]), rel_tol=1e-6, abs_tol=1e-12), c
    assert again["warnings"] == committed["warnings"] and again["status"] == committed["status"]
