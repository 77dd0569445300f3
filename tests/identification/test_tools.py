"""The System Identification Toolbox's habits (workbench.identification.tools): compare with the
NRMSE fit %, resid with 99 % bounds, predict, to_tf, the parameter table, plot_compare and
``identify --compare``, on the repository's data/identification/servo_multi.csv (fitted without
the per-experiment fits: under a second) and its held-out servo_ic3.csv."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from workbench.errors import InputError
from workbench.identification import (PARAMETER_UNITS, IdentificationResult, ParameterEstimate, compare, fit_percent,
                                      identify, load_data, predict, resid)
from workbench.identification.tools import Z99, autocorrelation, cross_correlation, residual_analysis

DATA = Path(__file__).resolve().parents[2] / "data" / "identification"
SERVO_MULTI = DATA / "servo_multi.csv"
SERVO_IC3 = DATA / "servo_ic3.csv"


@pytest.fixture(scope="module")
def data():
    return load_data(SERVO_MULTI)


@pytest.fixture(scope="module")
def fit(data) -> IdentificationResult:
    return identify(data, per_experiment=False)


@pytest.fixture(scope="module")
def bad_fit(fit) -> IdentificationResult:
    """The fit with a1 30 % low: a wrong model, whose residuals carry its error."""
    a1 = fit.estimates["a1"]
    return replace(fit, estimates=dict(fit.estimates, a1=ParameterEstimate("a1", 0.7 * a1.value, 0.0, (0.0, 0.0))))


# ----------------------------------------------------------------------------- fit %
def test_fit_percent_closed_forms():
    rng = np.random.default_rng(0)
    y = rng.normal(size=200) + np.linspace(0, 3, 200)
    mean = np.full_like(y, y.mean())
    assert fit_percent(y, y) == 100.0                       # a perfect fit
    assert fit_percent(y, mean) == pytest.approx(0.0, abs=1e-12)   # no better than the mean
    for alpha in (0.1, 0.5, 2.0):  # yhat = mean + (1 - alpha)(y - mean): the error is alpha |y - mean|
        assert fit_percent(y, mean + (1 - alpha) * (y - mean)) == pytest.approx(100 * (1 - alpha), abs=1e-9)
    rows = np.vstack([y, 2 * y])
    np.testing.assert_allclose(fit_percent(rows, np.vstack([y, mean * 2])), [100.0, 0.0], atol=1e-9)


# ----------------------------------------------------------------------------- compare
def test_compare_on_the_fitted_data(fit, data):
    c = compare(fit, data)
    assert not c.initial_estimated and len(c) == len(data.experiments)
    for e in data.experiments:
        ce = c[e.name]
        np.testing.assert_array_equal(ce.measured, e.y)
        np.testing.assert_array_equal(ce.t, e.t)
        y, yhat = e.y[0], ce.simulated[0]
        direct = 100 * (1 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean()))  # the toolbox's definition
        assert ce.fit_percent["angle"] == pytest.approx(direct, abs=1e-9)
        # the fit's own simulation (its goodness-of-fit summary) gives the same number
        own = 100 * (1 - fit.fit.per_experiment[e.name].nrmse_by_output["angle"])
        assert ce.fit_percent["angle"] == pytest.approx(own, abs=1e-6)
        # a model fitted to angle data with noise 0.01 rad is within a few noise levels
        assert np.sqrt(np.mean((y - yhat) ** 2)) < 3 * 0.01
    frame = c.to_frame()
    assert list(frame.index) == [e.name for e in data.experiments] and "angle" in frame.columns


def test_compare_on_the_validation_file_is_reported(fit, bad_fit):
    good = compare(fit, SERVO_IC3)  # a path is read by load_data
    assert good.initial_estimated and [e.name for e in good] == ["IC3"]
    pct = good["IC3"].fit_percent["angle"]
    print(f"compare fit % on servo_ic3.csv (held out): {pct:.3f} %")
    # noise 0.01 rad against a signal of standard deviation ~8 rad: a right model fits to ~99.9 %
    assert 99.0 < pct < 100.0
    assert compare(bad_fit, SERVO_IC3)["IC3"].fit_percent["angle"] < pct - 1.0
    assert json.loads(json.dumps(good.to_dict()))["fit_percent"]["IC3"]["angle"] == pytest.approx(pct)


def test_compare_refuses_other_models_data(fit, tmp_path):
    with pytest.raises(InputError) as exc:
        compare(fit, DATA / "wmr_ic6.csv")
    assert "wmr" in exc.value.message
    with pytest.raises(InputError):
        compare(fit, SERVO_IC3, estimate_initial=False)  # no fitted initial angle for held-out data


# ----------------------------------------------------------------------------- resid
def test_correlations_against_numpy():
    rng = np.random.default_rng(1)
    e, u = rng.normal(size=300), rng.normal(size=300) + 1.0
    ec, uc = e - e.mean(), u - u.mean()
    full = np.correlate(ec, ec, "full")[ec.size - 1:] / (ec @ ec)
    np.testing.assert_allclose(autocorrelation(e, 20), full[:21], atol=1e-12)
    cross = np.correlate(ec, uc, "full") / np.sqrt((ec @ ec) * (uc @ uc))  # index n-1+k: sum e(t+k) u(t)
    np.testing.assert_allclose(cross_correlation(e, u, 20), cross[ec.size - 1 - 20: ec.size + 20], atol=1e-12)


def test_white_noise_inside_the_bounds_sinusoid_outside():
    rng = np.random.default_rng(2)
    N, L = 4000, 200
    white = residual_analysis(rng.normal(size=N), rng.normal(size=N), max_lag=L)
    assert white.bound == pytest.approx(Z99 / np.sqrt(N)) and Z99 == pytest.approx(2.5758, abs=1e-4)
    # 99 % bounds: about 2 of 200 lags outside; 0.97 is three binomial standard deviations (1.4 lags) below
    assert white.fraction_inside >= 0.97
    assert np.mean(np.abs(white.cross_correlation) <= white.bound) >= 0.97
    t = np.arange(N)
    sine = residual_analysis(np.sin(2 * np.pi * t / 50), rng.normal(size=N), max_lag=L)
    assert sine.fraction_inside < 0.3   # |cos(2 pi k/50)| > 0.041 for all but a few lags near the zeros


def test_resid_on_the_fit(fit, bad_fit, data):
    r = resid(fit, data)
    c = compare(fit, data)
    assert len(r) == len(data.experiments) and r.max_lag == 25
    for e in data.experiments:
        re = r[e.name]
        np.testing.assert_array_equal(re.lags, np.arange(26))
        np.testing.assert_array_equal(re.cross_lags, np.arange(-25, 26))
        assert re.autocorrelation.shape == (1, 26) and re.cross_correlation.shape == (1, 1, 51)
        assert re.autocorrelation[0, 0] == pytest.approx(1.0)
        assert re.bound == pytest.approx(2.5758293035489004 / np.sqrt(e.n))
        np.testing.assert_array_equal(re.residuals, c[e.name].residuals)
        # the right model leaves white measurement noise: (nearly) every lag inside the 99 % bound
        assert re.fraction_inside >= 0.9
    # a wrong a1 leaves its error in the residuals: they are far from white
    worst = min(x.fraction_inside for x in resid(bad_fit, data))
    assert worst < 0.5
    with pytest.raises(InputError):
        resid(fit, data, max_lag=0)


# ----------------------------------------------------------------------------- predict
def test_predict_reproduces_the_fits_simulation(fit, data):
    c = compare(fit, data)
    for e in data.experiments:
        y = predict(fit, e.u[0], e.t, initial=fit.fit.per_experiment[e.name].initial)
        assert y.shape == (1, e.n)
        np.testing.assert_allclose(y, c[e.name].simulated, rtol=0, atol=1e-9)
    e = data.experiments[0]
    w = predict(fit, e.u, e.t, output="omega")  # the speed: no initial angle
    # the angle from rest is the integral of omega (held input, RK4 substeps): close to the trapezoid rule
    phi = predict(fit, e.u, e.t)[0]
    trap = np.concatenate([[0.0], np.cumsum(np.diff(e.t) * (w[0, 1:] + w[0, :-1]) / 2)])
    assert np.max(np.abs(phi - trap)) < 0.05 * np.max(np.abs(phi))
    with pytest.raises(InputError):
        predict(fit, e.u[0][:-1], e.t)
    with pytest.raises(InputError):
        predict(fit, e.u[0], e.t[::-1])
    with pytest.raises(InputError):
        predict(fit, e.u[0], e.t, initial={"x0": 1.0})


# ----------------------------------------------------------------------------- to_tf, parameters
def test_to_tf_is_the_linear_part_of_157(fit):
    import control

    a1, a2 = fit.estimates["a1"].value, fit.estimates["a2"].value
    G = fit.to_tf()
    assert isinstance(G, control.TransferFunction)
    assert G.input_labels == ["U"] and G.output_labels == ["omega"]
    assert float(np.real(control.dcgain(G))) == pytest.approx(a1 / a2, rel=1e-12)
    np.testing.assert_allclose(G.poles(), [-a2], rtol=1e-12)
    H = fit.to_tf("angle")
    np.testing.assert_allclose(np.sort(np.real(H.poles())), [-a2, 0.0], rtol=1e-12, atol=1e-12)
    s = 2.0j  # H = G/s at any point
    assert complex(H(s)) == pytest.approx(complex(G(s)) / s, rel=1e-12)
    with pytest.raises(InputError):
        fit.to_tf("theta")


def test_to_tf_of_a_wmr_is_one_servo_per_wheel(fit):
    import control

    from workbench.systems.wmr_swarm import TABLE_9

    wmr = replace(fit, model="wmr", estimates={k: ParameterEstimate(k, v, 0.0, (v, v)) for k, v in TABLE_9.items()})
    G = wmr.to_tf()
    assert G.ninputs == 2 and G.noutputs == 2 and G.output_labels == ["omega_R", "omega_L"]
    dc = np.real(control.dcgain(G))
    np.testing.assert_allclose(dc, np.diag([TABLE_9["a1_R"] / TABLE_9["a2_R"], TABLE_9["a1_L"] / TABLE_9["a2_L"]]),
                               rtol=1e-12, atol=1e-12)


def test_parameters_is_a_table_with_units(fit):
    p = fit.parameters
    assert isinstance(p, pd.DataFrame)
    assert list(p.index) == ["a1", "a2", "a3"]
    assert {"value", "std_error", "ci95_low", "ci95_high", "unit"} <= set(p.columns)
    for name, est in fit.estimates.items():
        assert p.loc[name, "value"] == est.value and p.loc[name, "std_error"] == est.std_error
        assert p.loc[name, "ci95_low"] < est.value < p.loc[name, "ci95_high"]
    # (157): a1 U, a2 omega and a3 are angular accelerations (rad/s^2) with U in V and omega in rad/s
    assert p.loc["a1", "unit"] == "rad/(V·s²)" and p.loc["a2", "unit"] == "1/s" and p.loc["a3", "unit"] == "rad/s²"
    assert PARAMETER_UNITS["a2"] == p.loc["a2", "unit"]


# ----------------------------------------------------------------------------- notebook display
def test_reprs_are_short_and_html_is_a_table(fit, data):
    objects = [fit, fit.fit, fit.identifiability, fit.estimates["a1"], fit.fit.per_experiment["IC1"],
               compare(fit, data), resid(fit, data)]
    for obj in objects:
        text = repr(obj)
        assert len(text) < 1000, (type(obj).__name__, len(text))
        assert "\n" not in text or len(text.splitlines()) <= 12
    assert "a1 = 329" in repr(fit) and "99.9" in repr(fit)
    for obj in (fit, compare(fit, data), resid(fit, data), fit.identifiability):
        html = obj._repr_html_()
        assert isinstance(html, str) and "<table" in html


# ----------------------------------------------------------------------------- figure, CLI
def test_plot_compare_draws_into_the_axes_given(fit, data):
    from matplotlib.figure import Figure

    from workbench.plots.identification import plot_compare

    c = compare(fit, data)
    fig = Figure()
    ax = fig.add_subplot()
    assert plot_compare(c, ax=ax) is fig
    assert ax.get_ylabel() == "angle [rad]" and ax.get_xlabel() == "t [s]"
    assert len(ax.get_lines()) == 2 * len(data.experiments)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(l.startswith("IC1: fit 99.") for l in labels)
    fresh = plot_compare(c)
    assert isinstance(fresh, Figure) and fresh is not fig


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_identify_compare_writes_the_figure_and_prints_fit(tmp_path, capsys):
    from workbench.cli.main import main

    out = tmp_path / "compare.png"
    argv = ["identify", str(SERVO_MULTI), "--no-per-experiment", "--quiet", "--validate", str(SERVO_IC3),
            "--compare", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert out.is_file() and out.read_bytes()[:4] == b"\x89PNG"
    assert "compare: fit % = 100 (1 - |y - yhat| / |y - mean(y)|)" in text
    for name in ("IC1", "IC2", "step:0.3", "step:-0.15", "IC3"):
        assert any(line.strip().startswith(name) and "angle 99." in line for line in text.splitlines()), name
    assert main(argv) == 2                        # the figure exists: only with --force (refused before fitting)
    assert "--compare" in capsys.readouterr().err


@pytest.mark.slow
def test_identify_compare_json_and_formats(tmp_path, capsys):
    from workbench.cli.main import main

    argv = ["identify", str(SERVO_MULTI), "--no-per-experiment", "--quiet", "--validate", str(SERVO_IC3),
            "--compare", str(tmp_path / "cmp.png"), "--json", "--format", "png,svg"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["compare"]["validation"]["initial_estimated"] is True
    assert 99.0 < doc["compare"]["validation"]["fit_percent"]["IC3"]["angle"] < 100.0
    assert set(doc["compare"]["fitted"]["fit_percent"]) == {"IC1", "IC2", "step:0.3", "step:-0.15"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp.png", "cmp.svg"]
