"""Synthetic data (Tables 1, 5, 6, 7, 10; Table 4 and 9 defaults), the ZOH simulation, the study."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from workbench.cli.main import main
from workbench.identification import DEFAULT_PARAMETERS, generate, identify, load_data
from workbench.identification.experiments import EXPERIMENTS

ROOT = Path(__file__).resolve().parents[2]


def test_defaults_are_tables_4_and_9():
    assert DEFAULT_PARAMETERS["servo"]["right"] == {"a1": 329.2818, "a2": 12.0678, "a3": -1.6637}
    assert DEFAULT_PARAMETERS["servo"]["left"] == {"a1": 239.6265, "a2": 8.0310, "a3": -4.51115}
    assert DEFAULT_PARAMETERS["wmr"] == {"a1_R": 23.15147, "a2_R": 0.72736, "a3_R": -0.1642,
                                         "a1_L": 30.4327, "a2_L": 0.9131, "a3_L": -0.79022}


def test_thesis_inputs_and_poses():
    t = np.array([0.0, 4.96, 5.0, 5.04, 10.0])
    np.testing.assert_allclose(EXPERIMENTS["IC1"].inputs(t)[0], [0, 0, 0, 0.5, 0.5])
    np.testing.assert_allclose(EXPERIMENTS["IC2"].inputs(t)[0], [0, 0, 0, -0.5, -0.5])
    np.testing.assert_allclose(EXPERIMENTS["IC3"].inputs(t)[0], [0, 0, 0, 0.5 * np.sin(5.04), 0.5 * np.sin(10)])
    np.testing.assert_allclose(EXPERIMENTS["IC5"].inputs(t)[:, -1], [0.5, -0.5])
    np.testing.assert_allclose(EXPERIMENTS["IC6"].inputs(t)[:, -1], [0.3, 0.5])
    assert EXPERIMENTS["IC4"].pose0 == (0.511, 0.3747, 0.7184)
    assert EXPERIMENTS["IC5"].pose0 == (1.3545, 0.7871, -0.4444)


def test_zoh_simulation_matches_the_analytic_step_response():
    # a3 = 0: omega(t) = a1 U / a2 (1 - exp(-a2 (t - ts))) with ts the first sample where U is on
    f = generate("servo", ["IC1"], {"a3": 0.0}, noise=0.0, output="omega", rate=25.0, duration=8.0)
    a1, a2 = DEFAULT_PARAMETERS["servo"]["right"]["a1"], DEFAULT_PARAMETERS["servo"]["right"]["a2"]
    t = f["t"].to_numpy()
    ts = t[f["U"].to_numpy() > 0][0]
    assert ts == pytest.approx(5.04)
    exact = np.where(t > ts, a1 * 0.5 / a2 * (1 - np.exp(-a2 * (t - ts))), 0.0)
    np.testing.assert_allclose(f["omega"].to_numpy(), exact, atol=1e-6 * exact.max())


def test_wmr_generation_starts_at_the_table_pose(geometry):
    f = generate("wmr", ["IC4"], noise=0.0, geometry=geometry)
    assert f[["x", "y", "theta"]].iloc[0].tolist() == pytest.approx([0.511, 0.3747, 0.7184])
    # Table 9 wheels differ, so equal inputs still turn the robot
    assert f["theta"].iloc[-1] != pytest.approx(0.7184, abs=1e-3)


def test_noise_level_and_seed(tmp_path):
    a = generate("servo", ["IC1"], noise=0.02, seed=3)
    b = generate("servo", ["IC1"], noise=0.0, seed=3)
    c = generate("servo", ["IC1"], noise=0.02, seed=4)
    resid = (a["angle"] - b["angle"]).to_numpy()
    assert np.std(resid) == pytest.approx(0.02, rel=0.15)
    assert not np.allclose(a["angle"], c["angle"])


def test_epsilon_is_settable_and_recorded(files):
    data = load_data(files["servo_multi"])
    r = identify(data, eps=0.2, per_experiment=False)
    assert r.settings["epsilon"] == 0.2 and r.settings["epsilon_continuation"] == [0.2]
    assert r.estimates["a2"].value == pytest.approx(12.0678, rel=0.02)


def test_equation_error_json_via_cli(files, capsys):
    assert main(["identify", str(files["servo_multi"]), "--method", "equation-error", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["method"] == "equation-error" and doc["equation_error"] is None
    assert any("camera rate" in w and "central differences" in w for w in doc["identifiability"]["warnings"])


@pytest.mark.slow  # a WMR fit with its report and figures
def test_wmr_report(files, tmp_path, capsys):
    rc = main(["identify", str(files["wmr_multi"]), "--wheel-radius", "0.033", "--axle-length", "0.12",
               "--no-per-experiment", "--report", str(tmp_path / "r"), "--validate", str(files["wmr_ic6"])])
    assert rc == 0
    names = {p.name for p in (tmp_path / "r").iterdir()}
    assert {"fit_IC4.png", "validation_IC6.png", "transfer_function.png", "report.md"} <= names
    text = (tmp_path / "r" / "report.md").read_text()
    assert "a1_R" in text and "G(s)" in text


@pytest.mark.slow  # a study rerun (Chapter 4, short mode)
def test_study_short(tmp_path):
    mod = importlib.import_module("studies.chapter_4")  # by its name: the pool's workers import its jobs
    assert mod.main(["--short", "--out", str(tmp_path / "ch4")]) == 0
    assert (tmp_path / "ch4" / "report.md").exists() and (tmp_path / "ch4" / "errors.png").exists()
    s = pd.read_csv(tmp_path / "ch4" / "summary.csv")
    assert set(s["method"]) == {"thesis", "equation-error", "output-error"}
    assert {"coverage", "spread_over_se", "mean_se"} <= set(s.columns)
    oe = s[(s["method"] == "output-error") & (s["model"] == "servo")].set_index("parameter")
    assert (oe["bias"].abs() < 0.02).all()
    text = (tmp_path / "ch4" / "report.md").read_text()
    assert "a1 = 227.73" in text and "## Experiment design" in text and "Huber" in text
    est = pd.read_csv(tmp_path / "ch4" / "estimates.csv")
    assert est.groupby("noise")["seed"].unique().map(tuple).is_unique  # independent seeds per level
