"""Symbolic models (157), (154), (156): equations as printed, no numbers baked in."""

from __future__ import annotations

import ast
import inspect

import casadi as ca
import numpy as np
import pytest

from workbench.models import servo, wmr


def test_servo_ode_is_157():
    f = servo.servo_ode(smooth=True)
    x, U, p, eps = [0.3, 2.0], 0.4, [300.0, 12.0, 1.5], 0.05
    xdot = np.asarray(f(x, U, p, eps)).ravel()
    assert xdot[0] == pytest.approx(2.0)
    assert xdot[1] == pytest.approx(300 * 0.4 - 12 * 2.0 - 1.5 * np.tanh(2.0 / 0.05), rel=1e-12)
    exact = servo.servo_ode(smooth=False)
    assert float(exact(x, U, p, eps)[1]) == pytest.approx(300 * 0.4 - 24 - 1.5, rel=1e-12)
    assert float(exact([0, -1.0], 0.0, p, eps)[1]) == pytest.approx(12.0 + 1.5)


def test_wmr_kinematics_is_154_with_unequal_wheels():
    f = wmr.wmr_ode()
    x = [0.2, -0.1, 0.7, 10.0, 6.0]
    g = [0.03, 0.035, 0.15]
    xdot = np.asarray(f(x, [0.0, 0.0], [1, 1, 0, 1, 1, 0], g, 0.05)).ravel()
    v = 0.5 * (10 * 0.03 + 6 * 0.035)
    w = (10 * 0.03 - 6 * 0.035) / 0.15
    np.testing.assert_allclose(xdot[:3], [v * np.cos(0.7), v * np.sin(0.7), w], rtol=1e-12)
    np.testing.assert_allclose(xdot[3:], [-10.0, -6.0], rtol=1e-12)
    wr, wl = wmr.wheel_speeds(v, w, 0.03, 0.035, 0.15)
    assert (float(wr), float(wl)) == pytest.approx((10.0, 6.0))


def test_models_have_no_forbidden_imports_and_numbers_are_inputs():
    for mod in (servo, wmr):
        tree = ast.parse(inspect.getsource(mod))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                name = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
                assert not any(part in (name or "") for part in ("control", "allocation", "simulation", "cli"))
        numbers = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, float)}
        assert numbers == set()
    # geometry really enters: doubling L halves the turn rate
    f = wmr.wmr_ode()
    a = float(f([0, 0, 0, 5, 1], [0, 0], [0] * 6, [0.03, 0.03, 0.1], 0.05)[2])
    b = float(f([0, 0, 0, 5, 1], [0, 0], [0] * 6, [0.03, 0.03, 0.2], 0.05)[2])
    assert a == pytest.approx(2 * b)
    assert isinstance(servo.servo_acceleration(ca.SX.sym("w"), 1.0, 1.0, 1.0, 1.0, 0.1), ca.SX)
