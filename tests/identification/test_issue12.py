"""Issue 12: the thesis's literal method, calibrated intervals, experiment design, robust loss,
multiple shooting through nlpsol, the options API.  Issue 11: contradictions are errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from workbench.cli.main import main
from workbench.errors import InputError
from workbench.identification import IdentifyOptions, Loss, LossKind, Method, generate, identify, load_data
from workbench.identification.synthetic import true_parameters
from workbench.io import atomic_write_csv

ROOT = Path(__file__).resolve().parents[2]
SERVO_MULTI = ROOT / "data" / "identification" / "servo_multi.csv"
SERVO = true_parameters("servo")


def literal_thesis(path):
    """An independent implementation of (159)-(161) as printed (uniform grid, numpy only)."""
    f = pd.read_csv(path)
    A, b = [], []
    for _, g in f.groupby("experiment", sort=False):
        th, U, h = g["angle"].to_numpy(), g["U"].to_numpy(), float(np.diff(g["t"])[0])
        w = (th[2:] - th[:-2]) / (2 * h)
        wd = (th[2:] - 2 * th[1:-1] + th[:-2]) / h ** 2
        A.append(np.column_stack([U[1:-1], -w, -np.sign(w)]))
        b.append(wd)
    A, b = np.vstack(A), np.concatenate(b)
    return np.linalg.solve(A.T @ A, A.T @ b)   # (161)


def test_thesis_method_is_the_literal_159_161():
    ref = literal_thesis(SERVO_MULTI)
    res = identify(load_data(SERVO_MULTI), method="thesis", per_experiment=False)
    assert res.method is Method.THESIS and res.to_dict()["method"] == "thesis"  # the enum; its value goes out
    assert "(thesis)" in repr(res) and "Method." not in repr(res)
    assert res.estimates["a1"].value == pytest.approx(227.7, rel=0.01)           # issue 12
    np.testing.assert_allclose([res.estimates[k].value for k in ("a1", "a2", "a3")], ref, rtol=1e-9)
    variant = identify(load_data(SERVO_MULTI), method="equation-error", per_experiment=False)
    assert variant.estimates["a1"].value == pytest.approx(303.3, rel=0.01)


def test_options_are_enums_and_result_objects():
    o = IdentifyOptions(method="thesis", loss="huber:2")
    assert o.method is Method.THESIS and o.loss == Loss(LossKind.HUBER, 2.0)
    with pytest.raises(InputError):
        IdentifyOptions(method="bogus")
    with pytest.raises(InputError, match="contradicts"):
        IdentifyOptions(method="thesis", shooting="multiple")


def test_output_error_is_unbiased_on_noise_free_data(tmp_path):
    """The eps continuation and the sign-switch refinement remove the RK4 bias at the Coulomb
    discontinuity (it was +0.023 % for a1 with a fixed 10 ms step): below 0.002 % now."""
    atomic_write_csv(tmp_path / "s.csv", generate("servo", ["servo-multi"], noise=0.0, seed=0))
    res = identify(load_data(tmp_path / "s.csv"), per_experiment=False)
    for k, v in SERVO.items():
        assert abs(res.estimates[k].value / v - 1) < 2e-5, (k, res.estimates[k].value)
    assert res.settings["epsilon_continuation"] == [0.05, 0.001] and res.settings["refined_intervals"] > 0


def corrupted(tmp_path, seed=21, frac=0.03):
    f = generate("servo", ["servo-multi"], noise=0.01, seed=seed)
    rng = np.random.default_rng(seed)
    bad = rng.random(len(f)) < frac
    f.loc[bad, "angle"] += rng.choice([-1, 1], bad.sum()) * rng.uniform(1.0, 3.0, bad.sum())
    atomic_write_csv(tmp_path / "bad.csv", f)
    return tmp_path / "bad.csv", int(bad.sum())


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_huber_fits_mis_detected_frames(tmp_path, capsys):
    path, nbad = corrupted(tmp_path)
    res = identify(load_data(path), loss="huber", per_experiment=False)
    err = {k: abs(res.estimates[k].value / v - 1) for k, v in SERVO.items()}
    assert err["a1"] < 0.02 and err["a2"] < 0.02 and err["a3"] < 0.10, err      # issue 12
    assert res.robust["downweighted_frames"] >= nbad and len(res.robust["outliers"]) >= 0.8 * nbad
    assert all(np.isfinite(res.estimates[k].std_error) for k in SERVO)
    # least squares on the same file: a result or a one-line error, never a traceback
    rc = main(["identify", str(path), "--no-per-experiment"])
    err_text = capsys.readouterr().err
    assert rc in (0, 2) and "Traceback" not in err_text


def test_dropped_frames_are_reported(files):
    """The fit on irregular data with 15 % dropped frames is test_general_data_irregular_wrapped_other_truth;
    here: the gaps it reports (``data.gaps`` of the JSON)."""
    from workbench.identification.api import data_gaps

    data = load_data(files["servo_irregular"])
    gaps = data_gaps(data, float(np.median(np.concatenate([np.diff(e.t) for e in data.experiments]))))
    n_missing = sum(g["missing_frames"] for g in gaps.values())
    assert gaps and 0.1 * data.n_samples < n_missing < 0.25 * data.n_samples


@pytest.mark.slow  # a design and its replay (~2.5 s); test_design_round2 keeps design-experiment fast
def test_design_experiment_json_and_schedule_replay(tmp_path, capsys):
    out = tmp_path / "sched.csv"
    rc = main(["design-experiment", "servo", "--duration", "1.2", "--segments", "6", "--max-correlation", "0.9999", "--max-iter", "15", "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and {"schedule", "predicted", "baseline", "criterion", "solver", "settings", "warnings"} == set(doc)
    assert set(doc["predicted"]) == {"names", "std_error", "correlation", "log_det"} == set(doc["baseline"])
    sched = np.array(doc["schedule"])
    assert np.all(np.abs(sched[:, 1]) <= 1.0 + 1e-9) and sched[-1, 0] == 1.2
    assert np.allclose(sched[:, 0] * 25, np.round(sched[:, 0] * 25))    # switches on camera frames
    assert doc["baseline"]["std_error"]["a3"] > 5 * doc["predicted"]["std_error"]["a3"]
    rc = main(["generate-data", "servo", "--schedule", str(out), "--seed", "1", "--out", str(tmp_path / "g.csv")])
    assert rc == 0
    g = pd.read_csv(tmp_path / "g.csv")
    assert g["t"].iloc[-1] == pytest.approx(1.2) and np.allclose(g["U"].iloc[:5], sched[0, 1])


@pytest.mark.parametrize("argv, needle", [
    (["identify", "SERVO", "--fix", "a1=300", "--initial", "a1=5"], "a1: both --fix"),
    (["identify", "SERVO", "--interval", "0", "--shooting", "multiple"], "--interval"),
    (["identify", "SERVO", "--interval", "-1", "--shooting", "multiple"], "--interval"),
    (["identify", "SERVO", "--interval", "2"], "contradicts single shooting"),
    (["identify", "SERVO", "--substeps", "0"], "--substeps"),
    (["identify", "SERVO", "--method", "thesis", "--initial", "a1=300"], "--initial"),
    (["identify", "SERVO", "--fix", "a1=300", "--fix", "a1=5"], "given twice"),
    (["identify", "SERVO", "--initial", "a2=50", "--bounds", "a2=0:10"], "outside its bounds"),
    (["identify", "SERVO", "--loss", "huber:-1"], "--loss"),
    (["generate-data", "servo", "--experiment", "step:nan", "--out", "OUT"], "finite"),
    (["generate-data", "wmr", "--experiment", "IC4", "--noise-theta", "-1", "--wheel-radius", "0.03",
      "--axle-length", "0.1", "--out", "OUT"], "--noise-theta"),
    (["generate-data", "servo", "--out", "OUT"], "--experiment"),
    (["design-experiment", "servo", "--segments", "0"], "--segments"),
    (["design-experiment", "servo", "--prior", "1,2"], "--prior"),
])
def test_contradictions_are_one_line_errors(argv, needle, capsys, tmp_path):
    argv = [str(SERVO_MULTI) if a == "SERVO" else str(tmp_path / "o.csv") if a == "OUT" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.slow  # per-experiment fits (~2 s)
def test_per_experiment_average_warns_against_the_pooled_interval(files):
    res = identify(load_data(files["servo_multi"]))
    warned = [w for w in res.identifiability.warnings if "per-experiment average" in w]
    for n, a in res.averaged.items():
        lo, hi = res.estimates[n].ci95
        assert any(w.startswith(f"{n}:") for w in warned) == (abs(a["value"] - res.estimates[n].value) > (hi - lo) / 2)
