"""Interaction (91)-(94) and (2): conservation, balance distance, sign (ERRATA 1-2)."""

import casadi as ca
import numpy as np
import pytest

from tests.core import reference as ref
from tests.core.conftest import random_swarm


def _u_in(model, x, inter):
    f = ca.Function("u_in", [model.x, model.parameters], [model.internal_input])
    p = model.parameter_vector({k: 1.0 for k in ("m", "h", "b", "omega_bar", "omega_tilde", "alpha")}, inter)
    return np.asarray(f(x, p))


@pytest.mark.parametrize("family", ["inverse-power", "gaussian"])
def test_internal_inputs_sum_to_zero(make_model, n, family):
    M = 7
    model = make_model(n, M, family)
    x, _, _, inter = random_swarm(n, M, 4)
    if family == "gaussian":
        inter = {"a": 0.3, "b": 2.0, "c": 1.5}
    u = _u_in(model, x, inter)
    assert np.abs(u.sum(axis=1)).max() < 1e-12 * max(1.0, np.abs(u).max())
    assert np.abs(u).max() > 1e-3  # not trivially zero


def test_matches_closed_form_91_94(make_model, n):
    M = 5
    model = make_model(n, M)
    x, _, _, inter = random_swarm(n, M, 9)
    np.testing.assert_allclose(_u_in(model, x, inter), ref.internal_inputs(x, inter["A"], inter["B"]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("A,B", [(0.2, 0.2), (0.5, 2.0), (2.0, 0.7)])
def test_two_agents_balance_at_B_over_A(make_model, A, B):
    model = make_model(2, 2)
    d_eq = B / A
    for dist, sign in [(d_eq, 0), (1.5 * d_eq, +1), (0.6 * d_eq, -1)]:
        x = np.array([[0.0, dist], [0.0, 0.0]])
        u = _u_in(model, x, {"A": A, "B": B})
        toward_other = u[0, 0]  # agent 1 at the origin, agent 2 on +x
        if sign == 0:
            assert abs(toward_other) < 1e-12
        else:
            assert np.sign(toward_other) == sign  # attraction when far (ERRATA 2), repulsion when near
    assert model.interaction.balance_distance({"A": A, "B": B}) == pytest.approx(d_eq)


def test_gaussian_balance_distance_eq3(make_model):
    model = make_model(2, 2, "gaussian")
    a, b, c = 0.4, 2.0, 3.0
    delta = np.sqrt(c * np.log(b / a))
    assert model.interaction.balance_distance({"a": a, "b": b, "c": c}) == pytest.approx(delta)
    x = np.array([[0.0, delta], [0.0, 0.0]])
    assert abs(_u_in(model, x, {"a": a, "b": b, "c": c})[0, 0]) < 1e-12
    x = np.array([[0.0, 3 * delta], [0.0, 0.0]])
    assert _u_in(model, x, {"a": a, "b": b, "c": c})[0, 0] > 0  # ERRATA 1: short-range repulsion
