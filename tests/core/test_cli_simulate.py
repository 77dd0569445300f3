"""`workbench simulate`: the acceptance runs of Section 3.4 and bad input (exit 2, one line)."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from tests.core import reference as ref
from workbench.cli.main import main


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "base"
    assert main(["simulate", "thesis-3.4", "--out", str(out), "--quiet"]) == 0
    return out


def test_thesis_3_4_steady_state(base_run):
    """Section 3.4 base case (Figs. 1-5): T within 1 %, J within 2 %, centre within 0.3."""
    s = json.loads((base_run / "summary.json").read_text())
    ss = s["steady_state"]
    assert s["scenario"] == "thesis-3.4" and s["M"] == 6 and s["status"] == "completed"
    assert ss["t_start"] == pytest.approx(10.0)
    assert ss["T_rms_rel_error"] < 0.01
    assert ss["J_rms_rel_error"] < 0.02
    assert ss["centre_rms_error"] < 0.3
    assert ss["residual_max"] < 1e-6
    for name in ["trajectories", "size", "centre", "temperature", "potential", "inputs"]:
        assert (base_run / f"{name}.png").stat().st_size > 1000


@pytest.mark.slow  # T and J recomputed row by row from agents.csv of the 20 s run
def test_swarm_csv_T_J_recomputed_from_agents_csv(base_run):
    """T (97) and J (101) in swarm.csv equal those recomputed from agents.csv."""
    swarm = pd.read_csv(base_run / "swarm.csv")
    agents = pd.read_csv(base_run / "agents.csv")
    assert list(swarm.columns[:10]) == ["t", "xbar", "ybar", "xbar_des", "ybar_des", "T", "J", "rho", "residual", "u_inf"]
    assert list(agents.columns) == ["t", "agent", "x", "y", "vx", "vy", "ux", "uy"]
    assert len(swarm) == 20000 // 10 + 1
    ones = {k: np.ones(6) for k in ("m", "h", "b", "omega_bar", "omega_tilde", "alpha")}
    rows = agents.groupby("t")
    checked = 0
    for (t, g), T, J in zip(rows, swarm["T"], swarm["J"]):
        x = g[["x", "y"]].to_numpy().T
        v = g[["vx", "vy"]].to_numpy().T
        assert T == pytest.approx(ref.temperature(v, ones), rel=1e-7, abs=1e-9)
        assert J == pytest.approx(ref.potential(x, ones), rel=1e-7, abs=1e-9)
        checked += 1
    assert checked == len(swarm)


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_higher_temperature(tmp_path):
    """Second set of Section 3.4 at its extreme, T_des = 40: T error < 1 %, J error < 5 %."""
    out = tmp_path / "t40"
    assert main(["simulate", "--set", "T_des=40", "--out", str(out), "--quiet", "--no-plots"]) == 0
    ss = json.loads((out / "summary.json").read_text())["steady_state"]
    assert ss["T_rms_rel_error"] < 0.01
    assert ss["J_rms_rel_error"] < 0.05


@pytest.mark.parametrize("setting,key", [
    ("dt=0", "dt"), ("T_des=-1", "T_des"), ("J_des=0", "J_des"), ("t_final=nan", "t_final"),
    ("no_such_key=1", "no_such_key"), ("agents.m=[1,1,1,1,1,0]", "agents.m"), ("agents.h=0", "agents.h"),
    ("agents.b=-1", "agents.b"), ("agents.beta=-1", "agents.beta"), ("T_des=5*sin(t", "T_des"),
    ("agents.x0=[[0,0]]", "M >= 2"), ("A=nan", "interaction.A"),
])
def test_bad_input_exits_2_naming_the_key(tmp_path, capsys, setting, key):
    out = tmp_path / "never"
    code = main(["simulate", "--set", setting, "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in captured.err
    assert not out.exists()
    assert not list(tmp_path.iterdir())  # no half-written staging folder either


@pytest.mark.slow  # console-script subprocesses (~5 s); in-process bad-input tests stay fast
def test_console_script_bad_input_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "workbench", "simulate", "--set", "dt=0", "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "dt" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_divergence_exits_1_and_keeps_results(tmp_path, capsys):
    out = tmp_path / "div"
    # finite over the horizon (an input check), but too large for the state to stay finite
    code = main(["simulate", "--set", 'agents.disturbance=["exp(354*t)", "0"]', "--set", "t_final=2",
                 "--out", str(out), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 1 and "non-finite state" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "diverged"
    assert len(pd.read_csv(out / "swarm.csv")) >= 2


def test_unknown_scenario(capsys):
    assert main(["simulate", "no-such-scenario"]) == 2
    assert "no-such-scenario" in capsys.readouterr().err
