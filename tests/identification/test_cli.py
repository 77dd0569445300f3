"""CLI behaviour of ``identify`` and ``generate-data``: bad input gets one line, exit 2, no traceback."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from workbench.cli.main import main

GEO = ["--wheel-radius", "0.033", "--axle-length", "0.12"]


def run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def bad(argv, capsys, *needles):
    rc, out, err = run(argv, capsys)
    assert rc == 2, (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and lines[0].startswith("workbench ")
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def small_servo(tmp_path, name="s.csv", n=40, **changes):
    t = np.arange(n) * 0.04
    df = pd.DataFrame({"t": t, "U": np.where(t > 0.5, 0.5, 0.0), "angle": np.cumsum(np.where(t > 0.5, 0.5, 0.0))})
    for k, v in changes.items():
        df[k] = v
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def test_missing_and_misnamed_columns(tmp_path, capsys):
    p = small_servo(tmp_path)
    df = pd.read_csv(p).rename(columns={"t": "time"})
    df.to_csv(tmp_path / "m.csv", index=False)
    bad(["identify", tmp_path / "m.csv"], capsys, "error: t:", "missing column", "time")
    df = pd.read_csv(p).drop(columns=["angle"])
    df.to_csv(tmp_path / "m2.csv", index=False)
    bad(["identify", tmp_path / "m2.csv"], capsys, "angle", "missing column")
    df = pd.read_csv(p).rename(columns={"U": "u"})
    df.to_csv(tmp_path / "m3.csv", index=False)
    bad(["identify", tmp_path / "m3.csv"], capsys, "error: U:", "'u'")


def test_wmr_missing_theta(tmp_path, capsys):
    df = pd.DataFrame({"t": np.arange(20) * 0.04, "U_R": 0.5, "U_L": 0.5, "x": 0.0, "y": 0.0})
    df.to_csv(tmp_path / "w.csv", index=False)
    bad(["identify", tmp_path / "w.csv", *GEO], capsys, "theta", "missing column")


def test_non_numeric_cell(tmp_path, capsys):
    p = small_servo(tmp_path)
    df = pd.read_csv(p).astype(object)
    df.loc[7, "U"] = "abc"
    df.to_csv(p, index=False)
    bad(["identify", p], capsys, "error: U:", "non-numeric", "'abc'", "row 9")


def test_nan_rows_are_dropped_with_a_counted_warning(tmp_path, capsys, files):
    df = pd.read_csv(files["servo_multi"])
    df.loc[[3, 50, 400], "angle"] = np.nan
    df.loc[700, "U"] = np.nan
    df.to_csv(tmp_path / "n.csv", index=False)
    rc, out, err = run(["identify", tmp_path / "n.csv", "--json", "--no-per-experiment"], capsys)
    assert rc == 0
    assert "warning [data_quality]: dropped 4 row(s) with missing values" in err
    doc = json.loads(out)
    assert doc["data"]["samples"] == len(df) - 4
    assert any("dropped 4" in w for w in doc["data"]["warnings"])


def test_time_not_increasing(tmp_path, capsys):
    t = np.arange(40) * 0.04
    t[20] = t[19]
    p = small_servo(tmp_path, t=t)
    bad(["identify", p], capsys, "error: t:", "not strictly increasing", "row 22")


def test_time_restarts_per_experiment_is_fine_but_not_within(tmp_path, capsys):
    a = pd.read_csv(small_servo(tmp_path, "a.csv")).assign(experiment="A")
    b = pd.read_csv(small_servo(tmp_path, "b.csv")).assign(experiment="B")
    both = pd.concat([a, b])
    both.to_csv(tmp_path / "ab.csv", index=False)
    from workbench.identification import load_data

    assert [e.name for e in load_data(tmp_path / "ab.csv").experiments] == ["A", "B"]
    both.assign(experiment="A").to_csv(tmp_path / "aa.csv", index=False)
    bad(["identify", tmp_path / "aa.csv"], capsys, "not strictly increasing", "experiment 'A'")


def test_fewer_than_10_samples(tmp_path, capsys):
    p = small_servo(tmp_path, n=8)
    bad(["identify", p], capsys, "8 sample(s)", "at least 10")


def test_input_zero_throughout(tmp_path, capsys):
    p = small_servo(tmp_path, U=0.0)
    bad(["identify", p], capsys, "error: U:", "zero throughout")


def test_wmr_without_geometry(files, capsys):
    bad(["identify", files["wmr_multi"]], capsys, "error: geometry:", "--axle-length")
    bad(["identify", files["wmr_multi"], "--wheel-radius", "0.03"], capsys, "geometry", "--axle-length")
    bad(["identify", files["wmr_multi"], "--wheel-radius", "-1", "--axle-length", "0.1"], capsys,
        "wheel_radius_right", "positive")


@pytest.mark.parametrize("opt,value,needles", [
    ("--fix", "a9=0", ("error: a9:", "unknown parameter", "a1, a2, a3")),
    ("--fix", "a3", ("--fix", "malformed", "NAME=VALUE")),
    ("--fix", "a3=zero", ("--fix", "not a number")),
    ("--bounds", "b2=0:1", ("error: b2:", "unknown parameter")),
    ("--bounds", "a2=0-100", ("--bounds", "malformed", "LO:HI")),
    ("--bounds", "a2=5:1", ("--bounds", "lower bound")),
    ("--bounds", "a2=x:1", ("--bounds", "not a number")),
])
def test_bad_fix_and_bounds(files, capsys, opt, value, needles):
    bad(["identify", files["servo_pair"], opt, value], capsys, *needles)


def test_unknown_file_and_generate_errors(tmp_path, capsys):
    bad(["identify", tmp_path / "nope.csv"], capsys, "not found")
    bad(["generate-data", "wmr", "--experiment", "IC4", "--out", tmp_path / "x.csv"], capsys, "geometry")
    bad(["generate-data", "servo", "--experiment", "IC4", "--out", tmp_path / "x.csv"], capsys,
        "IC4 is a wmr experiment")
    bad(["generate-data", "servo", "--experiment", "IC1", "--set", "a7=1", "--out", tmp_path / "x.csv"], capsys,
        "a7", "unknown parameter")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_json_document_shape(files, capsys):
    rc, out, err = run(["identify", files["servo_multi"], "--json"], capsys)
    assert rc == 0
    doc = json.loads(out)
    assert doc["model"] == "servo" and doc["method"] == "output-error"
    for n in ("a1", "a2", "a3"):
        p = doc["parameters"][n]
        assert set(p) == {"value", "std_error", "ci95"} and len(p["ci95"]) == 2
        assert p["ci95"][0] < p["value"] < p["ci95"][1]
    assert {"nrmse", "residual_rms", "per_experiment"} <= set(doc["fit"])
    assert set(doc["fit"]["per_experiment"]) == {"IC1", "IC2", "step:0.3", "step:-0.15"}
    idf = doc["identifiability"]
    assert idf["names"] == ["a1", "a2", "a3"] and np.shape(idf["correlation"]) == (3, 3)
    assert idf["condition_number"] >= 1 and isinstance(idf["warnings"], list)
    assert set(doc["per_experiment_fits"]) == set(doc["fit"]["per_experiment"])
    assert set(doc["averaged"]["a1"]) == {"value", "min", "max", "std"}


@pytest.mark.slow  # a WMR output-error fit (~4 s)
def test_wmr_json_names_and_table(files, capsys):
    rc, out, _ = run(["identify", files["wmr_multi"], *GEO, "--json", "--no-per-experiment"], capsys)
    assert rc == 0
    doc = json.loads(out)
    assert list(doc["parameters"]) == ["a1_R", "a2_R", "a3_R", "a1_L", "a2_L", "a3_L"]
    assert doc["settings"]["geometry"] == {"R_R": 0.033, "R_L": 0.033, "L": 0.12}
    rc, out, _ = run(["identify", files["servo_pair"], "--no-per-experiment"], capsys)
    assert rc == 0 and "a1 and a3 cannot be separated" in out and "EE start" in out


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_generate_then_identify_then_report(tmp_path, capsys, files):
    rc, out, _ = run(["generate-data", "servo", "--experiment", "IC1", "step:0.2", "--noise", "0.01", "--seed",
                      "5", "--out", tmp_path / "g.csv"], capsys)
    assert rc == 0 and "wrote" in out
    df = pd.read_csv(tmp_path / "g.csv")
    assert list(df.columns) == ["t", "U", "angle", "experiment"]
    assert np.allclose(np.diff(df["t"][df["experiment"] == "IC1"]), 0.04)
    again = tmp_path / "g2.csv"
    run(["generate-data", "servo", "--experiment", "IC1", "step:0.2", "--noise", "0.01", "--seed", "5",
         "--out", again], capsys)
    assert again.read_bytes() == (tmp_path / "g.csv").read_bytes()  # seeded
    rc, out, _ = run(["identify", files["servo_multi"], "--validate", files["servo_ic3"], "--report",
                      tmp_path / "rep", "--no-per-experiment"], capsys)
    assert rc == 0 and "validation on" in out
    names = {p.name for p in (tmp_path / "rep").iterdir()}
    assert {"report.md", "parameters.csv", "result.json", "residuals.png", "autocorrelation.png",
            "transfer_function.png", "fit_IC1.png", "validation_IC3.png"} <= names
    doc = json.loads((tmp_path / "rep" / "result.json").read_text())
    assert doc["validation"]["nrmse"] < 0.01


@pytest.mark.slow  # CLI subprocesses
def test_console_script_subprocess(tmp_path, files):
    exe = shutil.which("workbench")
    cmd = [exe] if exe else [sys.executable, "-m", "workbench"]
    p = small_servo(tmp_path, U=0.0)
    r = subprocess.run(cmd + ["identify", str(p)], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert "zero throughout" in r.stderr
    r = subprocess.run(cmd + ["identify", str(files["servo_multi"]), "--json", "--no-per-experiment"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["model"] == "servo"
