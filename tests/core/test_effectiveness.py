"""AD-derived B rows, drifts and gains against the thesis's closed forms, (104)-(138), to 1e-9."""

import casadi as ca
import numpy as np
import pytest

from tests.core import reference as ref
from tests.core.conftest import random_swarm
from workbench.control.effectiveness import differentiate_output
from workbench.control.sliding import (cauchy_schwarz_bound, centre_output, custom_output, potential_output,
                                       temperature_output)

TOL = 1e-9
M = 5


def _eval(model, expr, x, v, agent, inter):
    p = model.parameter_vector(agent, inter)
    f = ca.Function("f", [model.x, model.v, model.parameters], [expr])
    return np.asarray(f(x, v, p), float)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_centre_rows_and_drift(make_model, n, seed):
    model = make_model(n, M)
    x, v, agent, inter = random_swarm(n, M, seed)
    der = differentiate_output(model, model.centre, 2)
    u_in = ref.internal_inputs(x, inter["A"], inter["B"])
    np.testing.assert_allclose(_eval(model, der.B, x, v, agent, inter), ref.B_c(agent, n), atol=TOL, rtol=0)
    np.testing.assert_allclose(_eval(model, der.drift, x, v, agent, inter).ravel(), ref.zeta(v, u_in, agent), atol=TOL, rtol=TOL)
    # the disturbance enters as Σ ω̄_i/m_i d_i / Σ ω̄ (104)
    D_ref = np.hstack([agent["omega_bar"][i] / agent["m"][i] * np.eye(n) for i in range(M)]) / agent["omega_bar"].sum()
    np.testing.assert_allclose(_eval(model, der.D, x, v, agent, inter), D_ref, atol=TOL)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_temperature_row_and_drift(make_model, n, seed):
    model = make_model(n, M)
    x, v, agent, inter = random_swarm(n, M, seed)
    der = differentiate_output(model, model.temperature, 1)
    u_in = ref.internal_inputs(x, inter["A"], inter["B"])
    np.testing.assert_allclose(_eval(model, der.B, x, v, agent, inter).ravel(), ref.B_T(v, agent), atol=TOL, rtol=TOL)
    np.testing.assert_allclose(_eval(model, der.drift, x, v, agent, inter).item(), ref.sigma_psi(v, u_in, agent) / M,
                               atol=TOL, rtol=TOL)


@pytest.mark.parametrize("seed", [6, 7, 8])
def test_potential_row_and_drift(make_model, n, seed):
    model = make_model(n, M)
    x, v, agent, inter = random_swarm(n, M, seed)
    der = differentiate_output(model, model.potential, 2)
    u_in = ref.internal_inputs(x, inter["A"], inter["B"])
    np.testing.assert_allclose(_eval(model, der.B, x, v, agent, inter).ravel(), ref.B_J(x, agent), atol=TOL, rtol=TOL)
    np.testing.assert_allclose(_eval(model, der.drift, x, v, agent, inter).item(), ref.xi_tilde(x, v, u_in, agent),
                               atol=TOL, rtol=TOL)
    np.testing.assert_allclose(_eval(model, der.rate, x, v, agent, inter).item(), ref.J_dot(x, v, agent), atol=TOL, rtol=TOL)


def test_gains_follow_111_121_130_and_dominate_cauchy_schwarz(make_model, n):
    model = make_model(n, M)
    x, v, agent, inter = random_swarm(n, M, 11)
    beta = np.random.default_rng(5).uniform(0.5, 3.0, M)
    t = ca.SX.sym("t")
    c = centre_output(model, ca.vertcat(*[ca.cos(t)] * n), beta, 2.0, 1.5, 1.0)
    T = temperature_output(model, 5 + 0 * t, beta, 3.0, 0.5)
    J = potential_output(model, 5 + 0 * t, beta, 2.0, 3.0, 0.5)
    np.testing.assert_allclose(_eval(model, c.gain, x, v, agent, inter).ravel(), [ref.k_c(agent, beta, 1.5)] * n, rtol=TOL)
    np.testing.assert_allclose(_eval(model, T.gain, x, v, agent, inter).item(), ref.k_T(x, v, agent, beta, 3.0), rtol=TOL)
    np.testing.assert_allclose(_eval(model, J.gain, x, v, agent, inter).item(), ref.k_J(x, agent, beta, 3.0), rtol=TOL)
    # (111) is exactly Σ β_i ‖D_i‖; (121) and (130) use the triangle inequality, so they dominate it
    for out in (c, T, J):
        cs = _eval(model, cauchy_schwarz_bound(model, out.derivatives.D, beta), x, v, agent, inter).ravel()
        bound = _eval(model, out.bound, x, v, agent, inter).ravel()
        assert np.all(bound >= cs - 1e-12), out.name
    cs_c = _eval(model, cauchy_schwarz_bound(model, c.derivatives.D, beta), x, v, agent, inter).ravel()
    np.testing.assert_allclose(_eval(model, c.bound, x, v, agent, inter).ravel(), cs_c, rtol=TOL)


def test_virtual_input_cancels_drift_on_the_surface(make_model):
    """With s on the surface and d = 0, applying B u = ν gives ṡ = 0 for each output, (109)/(119)/(129)."""
    n = 2
    model = make_model(n, M)
    x, v, agent, inter = random_swarm(n, M, 21)
    t = ca.SX.sym("t")
    out = temperature_output(model, ca.SX(ref.temperature(v, agent)), np.zeros(M), 1.0, 0.5)
    s, nu = out.surface_and_input(t, __import__("workbench.config.settings", fromlist=["Switching"]).Switching.SATURATION)
    # s = 0 exactly (target = current T), so ν = -drift and the closed-loop Ṫ = drift + ν = 0
    val_nu = _eval(model, ca.substitute(nu, t, 0), x, v, agent, inter).item()
    drift = _eval(model, out.derivatives.drift, x, v, agent, inter).item()
    assert abs(val_nu + drift) < 1e-9


def test_custom_output_needs_no_hand_derivation(make_model):
    """A user output (the centre's first coordinate) gets the same B row and drift as x̄_1."""
    n = 2
    model = make_model(n, M)
    x, v, agent, inter = random_swarm(n, M, 31)
    t = ca.SX.sym("t")
    out = custom_output(model, "x1", model.centre[0], 2, ca.sin(t), np.ones(M), 1.0, 1.0, 1.0)
    np.testing.assert_allclose(_eval(model, out.derivatives.B, x, v, agent, inter), ref.B_c(agent, n)[:1], atol=TOL)
    np.testing.assert_allclose(_eval(model, out.bound, x, v, agent, inter).item(), ref.k_c(agent, np.ones(M), 0.0), rtol=TOL)


def test_relative_degree_two_rejects_velocity_dependence(make_model):
    model = make_model(2, 3)
    with pytest.raises(ValueError):
        differentiate_output(model, model.temperature, 2)
