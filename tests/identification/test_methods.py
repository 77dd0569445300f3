"""Both methods on data with a known truth, and the acceptance points of issue 3."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.identification import identify, load_data, validate
from workbench.identification.equation_error import d1, d2, held_integrals
from workbench.identification.synthetic import true_parameters

SERVO = true_parameters("servo")
WMR = true_parameters("wmr")


def rel(res, truth):
    return {k: abs(res.estimates[k].value / truth[k] - 1) for k in truth}


def test_central_differences_exact_for_quadratics_on_irregular_grids():
    t = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(0.01, 0.05, 30)])
    f = 3 * t ** 2 - 2 * t + 1
    np.testing.assert_allclose(d1(t, f), 6 * t[1:-1] - 2, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(d2(t, f), 6.0, rtol=1e-7)
    u = np.where(t > 0.3, 2.0, 0.0)
    V, W = held_integrals(t, u)
    # V is the exact integral of the held input: piecewise constant u[k] on [t_k, t_k+1)
    exact = np.array([np.sum(u[:k] * np.diff(t)[:k]) for k in range(t.size)])
    np.testing.assert_allclose(V, exact, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("output", ["omega", "angle"])
def test_equation_error_recovers_truth_on_fast_clean_data(tmp_path, output):
    # noise-free 200 Hz data: central differences are accurate, so (159)-(161) must be too
    from workbench.identification import generate
    from workbench.io import atomic_write_csv

    atomic_write_csv(tmp_path / "s.csv", generate("servo", ["servo-multi"], noise=0.0, seed=1, rate=200.0,
                                                   duration=8.0, output=output))
    res = identify(load_data(tmp_path / "s.csv"), method="equation-error", per_experiment=False)
    err = rel(res, SERVO)
    assert err["a1"] < 0.02 and err["a2"] < 0.02 and err["a3"] < 0.10, err
    assert not any("camera rate" in w for w in res.identifiability.warnings)


def test_output_error_on_fast_omega_data(files):
    res = identify(load_data(files["servo_fast"]), per_experiment=False)
    err = rel(res, SERVO)
    assert max(err.values()) < 0.01, err


def test_acceptance_servo_multi_amplitude(files):
    """>= 3 amplitudes, 0.01 rad at 25 Hz: a1, a2 within 2 %, a3 within 10 %; EE beside it."""
    data = load_data(files["servo_multi"])
    assert len({abs(e.u[0].max() + e.u[0].min()) for e in data.experiments}) >= 3
    res = identify(data)
    err = rel(res, SERVO)
    assert err["a1"] < 0.02 and err["a2"] < 0.02 and err["a3"] < 0.10, err
    doc = res.to_dict()
    assert set(doc["equation_error"]) == {"a1", "a2", "a3"}
    assert all(np.isfinite(v) for v in doc["equation_error"].values())
    # the truth lies inside the reported 95 % intervals for a2 (well-determined, white noise)
    lo, hi = doc["parameters"]["a2"]["ci95"]
    assert lo < SERVO["a2"] < hi or err["a2"] < 5 * doc["parameters"]["a2"]["std_error"] / SERVO["a2"]
    # camera-rate warning: 1/a2 = 0.083 s is about two 25 Hz samples
    assert any("camera rate" in w and "1/a2" in w for w in res.identifiability.warnings)
    # per-experiment fits and their average are reported beside the pooled fit
    assert set(res.per_experiment_fits) == {e.name for e in data.experiments}
    assert set(res.averaged) == {"a1", "a2", "a3"}


@pytest.mark.slow  # several fits (~2 s)
def test_step_pair_alone_cannot_separate_a1_a3(files):
    res = identify(load_data(files["servo_pair"]), per_experiment=False)
    idf = res.identifiability
    i, j = idf.names.index("a1"), idf.names.index("a3")
    assert abs(idf.correlation[i][j]) > 0.99
    assert any("a1 and a3" in w and "amplitude" in w for w in idf.warnings)
    ee = identify(load_data(files["servo_pair"]), method="equation-error", per_experiment=False)
    assert ee.method == "equation-error"


@pytest.mark.slow  # a WMR fit of six parameters (~2 s)
def test_acceptance_wmr_all_six_within_3_percent(files, geometry):
    res = identify(load_data(files["wmr_multi"]), geometry=geometry, per_experiment=False)
    err = rel(res, WMR)
    assert max(err.values()) < 0.03, err
    assert list(res.estimates) == ["a1_R", "a2_R", "a3_R", "a1_L", "a2_L", "a3_L"]
    # the initial pose of IC#4 (Table 6) is estimated as a nuisance parameter
    ic4 = res.fit.per_experiment["IC4"].initial
    assert ic4["x0"] == pytest.approx(0.511, abs=0.01) and ic4["theta0"] == pytest.approx(0.7184, abs=0.02)
    assert not any("camera rate" in w for w in res.identifiability.warnings)
    # held-out IC#6 (Table 10): the fitted model predicts it
    v = validate(res, load_data(files["wmr_ic6"]), geometry)
    assert v["nrmse"] < 0.05


def test_equation_error_wmr_uses_projection_and_knows_truth_without_noise(tmp_path, geometry):
    from workbench.identification import generate
    from workbench.io import atomic_write_csv

    atomic_write_csv(tmp_path / "w.csv", generate("wmr", ["wmr-multi"], noise=0.0, seed=0, rate=200.0,
                                                   duration=10.0, geometry=geometry))
    res = identify(load_data(tmp_path / "w.csv"), method="equation-error", geometry=geometry, per_experiment=False)
    err = rel(res, WMR)
    assert max(err[k] for k in ("a1_R", "a2_R", "a1_L", "a2_L")) < 0.03, err


def test_general_data_irregular_wrapped_other_truth(files):
    """Other parameters (positive a3), 30 Hz with dropped frames, unequal lengths, wrapped angle."""
    data = load_data(files["servo_irregular"])
    assert len({e.n for e in data.experiments}) > 1
    res = identify(data, per_experiment=False)
    truth = {"a1": 150.0, "a2": 6.0, "a3": 0.8}
    err = rel(res, truth)
    assert err["a1"] < 0.02 and err["a2"] < 0.02 and err["a3"] < 0.10, err


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_fix_and_bounds_are_honoured(files):
    data = load_data(files["servo_multi"])
    fixed = identify(data, fix={"a3": 0.0}, per_experiment=False, max_iter=15)
    assert fixed.estimates["a3"].value == 0.0 and fixed.estimates["a3"].std_error == 0.0
    assert "a3" not in fixed.identifiability.names
    bounded = identify(data, bounds={"a2": (0.0, 10.0)}, per_experiment=False, max_iter=15)
    assert bounded.estimates["a2"].value <= 10.0 + 1e-12
    assert any("a2 is on its bound" in w for w in bounded.identifiability.warnings)


def test_multiple_shooting_agrees_with_single(files):
    """Issue 12: multiple shooting (nlpsol, gap constraints) gives the single-shooting answer to 1e-6."""
    data = load_data(files["servo_multi"])
    s = identify(data, per_experiment=False)
    m = identify(data, shooting="multiple", interval=2.0, per_experiment=False)
    assert m.settings["shooting"] == "multiple" and m.fit.converged
    for k in s.estimates:
        assert m.estimates[k].value == pytest.approx(s.estimates[k].value, rel=1e-6)
        assert m.estimates[k].std_error == pytest.approx(s.estimates[k].std_error, rel=1e-4)


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_validation_nrmse_on_held_out_ic3(files):
    res = identify(load_data(files["servo_multi"]), per_experiment=False)
    good = validate(res, load_data(files["servo_ic3"]))
    from dataclasses import replace

    from workbench.identification.results import ParameterEstimate

    bad_params = dict(res.estimates, a1=ParameterEstimate("a1", 0.7 * res.estimates["a1"].value, 0, (0, 0)))
    bad = validate(replace(res, estimates=bad_params), load_data(files["servo_ic3"]))
    assert good["nrmse"] < 0.01 < bad["nrmse"]
    assert set(good["per_experiment"]) == {"IC3"}


@pytest.mark.parametrize("model,output,p,g,nq", [
    ("wmr", "pose", [23.0, 0.7, -0.16, 30.0, 0.9, -0.79], [0.033, 0.031, 0.12], 3),
    ("servo", "angle", [329.0, 12.0, -1.66], [], 1),
    ("servo", "omega", [329.0, 12.0, -1.66], [], 0)])
def test_segment_sensitivities_equal_algorithmic_differentiation(model, output, p, g, nq):
    """The multiple-shooting derivatives (sensitivities propagated in the RK4 step) equal CasADi's
    AD of the segment simulation, to rounding (1e-12 relative), at a random node and irregular steps."""
    import casadi as ca

    from workbench.identification.simulate import SPECS, output_map, segment_function, segment_sensitivity_function

    spec, n = SPECS[model], 12
    rng = np.random.default_rng(1)
    x0, q = rng.normal(size=spec.nx), rng.normal(size=nq)
    U, dt = rng.uniform(-0.5, 0.5, (spec.nu, n)), rng.uniform(0.02, 0.05, (1, n))
    Y, DT, xe, dxe = (np.asarray(v) for v in segment_sensitivity_function(model, output, n, 3)(
        x0, p, q, g, 0.05, U, dt))
    X0, P, Q = ca.MX.sym("x0", spec.nx), ca.MX.sym("p", spec.np), ca.MX.sym("q", nq)
    X, XE = segment_function(model, n, 3)(X0, P, g, 0.05, U, dt)
    Ym = output_map(model, output, X, Q)
    z = ca.vertcat(X0, P, Q)
    F = ca.Function("F", [z], [Ym, ca.jacobian(ca.vec(Ym), z), XE, ca.jacobian(XE, ca.vertcat(X0, P))])
    Yr, Jr, xer, dxer = (np.asarray(v) for v in F(np.r_[x0, p, q]))
    np.testing.assert_allclose(Y, Yr, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(DT.T, Jr, rtol=1e-12, atol=1e-12 * np.abs(Jr).max())
    np.testing.assert_allclose(xe.ravel(), xer.ravel(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(dxe, dxer, rtol=1e-12, atol=1e-12 * np.abs(dxer).max())


def test_buffer_evaluation_equals_the_dm_round_trip():
    """simulate.evaluate (numpy buffers) returns exactly what F(...) + DM.full() returns, also for an
    empty nuisance vector and a sparse output (the fallback)."""
    import casadi as ca

    from workbench.identification.simulate import evaluate, sensitivity_function

    F = sensitivity_function("servo", "omega", 30, 2)
    args = ([329.0, 12.0, -1.6], np.zeros(0), [], 0.05, np.full((1, 30), 0.3), np.full((1, 30), 0.04))
    for a, b in zip(evaluate(F, *args), F(*args)):
        np.testing.assert_array_equal(a, b.full())
    x = ca.MX.sym("x", 2)
    S = ca.Function("S", [x], [ca.diag(x)])   # a sparse output
    np.testing.assert_array_equal(evaluate(S, [1.0, 2.0])[0], np.diag([1.0, 2.0]))


def test_long_experiments_use_the_compiled_sensitivities_with_equal_results(files, monkeypatch):
    """Experiments of at least JIT_MIN_POINTS grid points are simulated by the disk-cached compiled
    sensitivity function (workbench.codegen.compile.jit); outputs and Jacobians equal the
    interpreted ones to rounding."""
    from workbench.identification import output_error
    from workbench.identification.fitting import initial_q, make_problem
    from workbench.codegen.compile import compiler

    if compiler() is None:
        pytest.skip("no C compiler: long experiments run interpreted")
    data = load_data(files["servo_multi"]).subset(["IC1"])
    p = np.array([SERVO[k] for k in ("a1", "a2", "a3")])
    args = (data, None, 1e-3, 2, np.ones(3, bool), np.full(3, -np.inf), np.full(3, np.inf), [1.0])
    plain = make_problem(*args)
    monkeypatch.setattr(output_error, "JIT_MIN_POINTS", 10)
    compiled = make_problem(*args)
    assert compiled.functions[0] is not plain.functions[0]
    (Y0, J0), = plain.simulate(p, initial_q(data))
    (Y1, J1), = compiled.simulate(p, initial_q(data))
    np.testing.assert_allclose(Y1, Y0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J1, J0, rtol=1e-10, atol=1e-10 * np.abs(J0).max())
