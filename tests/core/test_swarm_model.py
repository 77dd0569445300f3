"""Macroscopic outputs (95)-(101) against numpy closed forms, heterogeneous, n = 2 and 3."""

import numpy as np

from tests.core import reference as ref
from tests.core.conftest import random_swarm


def test_outputs_match_closed_forms(make_model, n):
    M = 6
    model = make_model(n, M)
    x, v, agent, inter = random_swarm(n, M, 17)
    p = model.parameter_vector(agent, inter)
    f = model.output_functions()
    np.testing.assert_allclose(np.asarray(f["centre"](x, v, p)).ravel(), ref.centre(x, agent), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(f["centre_velocity"](x, v, p)).ravel(), ref.centre(v, agent), rtol=1e-12)
    np.testing.assert_allclose(float(f["temperature"](x, v, p)), ref.temperature(v, agent), rtol=1e-12)
    np.testing.assert_allclose(float(f["potential"](x, v, p)), ref.potential(x, agent), rtol=1e-12)
    dev = x - ref.centre(x, agent)[:, None]
    np.testing.assert_allclose(float(f["size"](x, v, p)), np.linalg.norm(dev, axis=0).max(), rtol=1e-12)


def test_temperature_is_zero_for_rigid_translation(make_model):
    """Equal velocities carry only bulk kinetic energy: T = 0 (97)-(99) with ω̃ = ω̄."""
    model = make_model(2, 4)
    x, _, agent, inter = random_swarm(2, 4, 2)
    agent["omega_tilde"] = agent["omega_bar"]
    v = np.tile([[1.5], [-0.5]], (1, 4))
    p = model.parameter_vector(agent, inter)
    assert abs(float(model.output_functions()["temperature"](x, v, p))) < 1e-12


def test_dynamics_88(make_model):
    model = make_model(2, 3)
    x, v, agent, inter = random_swarm(2, 3, 5)
    u = np.random.default_rng(1).normal(size=(2, 3))
    d = np.random.default_rng(2).normal(size=(2, 3))
    p = model.parameter_vector(agent, inter)
    xdot, vdot = model.dynamics_function()(x, v, u, d, p)
    u_in = ref.internal_inputs(x, inter["A"], inter["B"])
    expected = (agent["h"] * (u_in + u) - agent["b"] * v + d) / agent["m"]
    np.testing.assert_allclose(np.asarray(xdot), v)
    np.testing.assert_allclose(np.asarray(vdot), expected, rtol=1e-12)
