"""Lie derivatives, brackets, rank tests and linearising feedbacks, Section 2.3, eqs. (52)-(87)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from workbench.control import lie

RNG = np.random.default_rng(20261214)
POINTS = RNG.uniform(-3, 3, size=(25, 3))
TOL = 1e-12


def _eval(expr, syms, *values):
    return np.asarray(ca.Function("e", list(syms), [expr])(*values), dtype=float)


def test_lie_derivative_recursion_54_and_mixed_55():
    x = ca.SX.sym("x", 2)
    f = ca.vertcat(x[1], -x[0])          # harmonic oscillator
    g = ca.vertcat(0, 1)
    h = x[0] ** 2
    # L_f h = 2 x1 x2, L_f^2 h = 2 x2^2 - 2 x1^2, L_g L_f h = 2 x1 (closed forms)
    for p in POINTS[:, :2]:
        a, b = p
        assert _eval(lie.lie_derivative(h, f, x), [x], p) == pytest.approx(2 * a * b, abs=TOL)
        assert _eval(lie.lie_derivative(h, f, x, 2), [x], p) == pytest.approx(2 * b * b - 2 * a * a, abs=TOL)
        assert _eval(lie.lie_derivative(lie.lie_derivative(h, f, x), g, x), [x], p) == pytest.approx(2 * a, abs=TOL)
    assert _eval(lie.lie_derivative(h, f, x, 0), [x], POINTS[0, :2]) == pytest.approx(POINTS[0, 0] ** 2)


def test_bracket_60_unicycle():
    """(60): [g1, g2] = [sin θ, -cos θ, 0]; antisymmetry; ad^0 = identity (57)."""
    sys = lie.unicycle()
    g1, g2 = sys.columns()
    br = lie.lie_bracket(g1, g2, sys.x)
    for p in POINTS:
        th = p[2]
        np.testing.assert_allclose(_eval(br, [sys.x], p).ravel(), [np.sin(th), -np.cos(th), 0.0], atol=TOL)
        np.testing.assert_allclose(_eval(lie.lie_bracket(g2, g1, sys.x) + br, [sys.x], p).ravel(), 0, atol=TOL)
    assert ca.is_equal(lie.ad(g1, g2, sys.x, 0), g2)
    np.testing.assert_allclose(_eval(lie.ad(g1, g2, sys.x, 1) - br, [sys.x], POINTS[0]).ravel(), 0, atol=TOL)


def test_accessibility_rank_3_unicycle_nonholonomic_60():
    sys = lie.unicycle()
    res = lie.accessibility_rank(sys.columns(), sys.x, POINTS, depth=2)
    assert res.rank == 3 and set(res.ranks) == {3}
    assert res.labels == ("g1", "g2", "[g1,g2]")
    # the matrix (60) itself, entry by entry
    th = POINTS[3, 2]
    expected = [[np.cos(th), 0, np.sin(th)], [np.sin(th), 0, -np.cos(th)], [0, 1, 0]]
    np.testing.assert_allclose(_eval(res.matrix, [sys.x], POINTS[3]), expected, atol=TOL)
    assert lie.accessibility_rank(sys.columns(), sys.x, POINTS, depth=1).rank == 2
    assert not lie.is_involutive(sys.columns(), sys.x, POINTS)


def test_involutive_distribution_is_recognised():
    """Counter-example the test must pass: span{∂x, ∂y} in R^3 is involutive, rank stays 2."""
    x = ca.SX.sym("x", 3)
    fields = [ca.vertcat(1, 0, 0), ca.vertcat(0, ca.cos(x[0]) + 2, 0)]
    assert lie.is_involutive(fields, x, POINTS)
    assert lie.accessibility_rank(fields, x, POINTS, depth=3).rank == 2


def test_chained_form_64():
    """(62)-(63) map the unicycle (58) to ż1 = u1, ż2 = u2, ż3 = z2 u1 (64)."""
    sys = lie.unicycle()
    cf = lie.unicycle_chained_form(sys)
    qdot = sys.vector_field(cf.feedback)
    z = ca.SX.sym("z", 3)
    zdot = lie.transform_vector_field(cf.z, sys.x, qdot, cf.q_of_z, z)
    u = cf.u
    expected = ca.vertcat(u[0], u[1], z[1] * u[0])
    for zp, up in zip(RNG.uniform(-2, 2, (20, 3)), RNG.uniform(-2, 2, (20, 2))):
        np.testing.assert_allclose(_eval(zdot - expected, [z, u], zp, up).ravel(), 0, atol=1e-12)
    # the inverse is an inverse
    for p in POINTS:
        np.testing.assert_allclose(np.asarray(cf.q_of_z(_eval(cf.z, [sys.x], p))).ravel(), p, atol=1e-12)


def test_point_ahead_io_linearisation_74_76():
    """(74): ẏ = E u with E = [[cos, -D sin],[sin, D cos],[0, 1]]; (75) gives ẏ = ṽ for ṽ in range(E)."""
    D = 0.15
    sys = lie.unicycle()
    y = lie.point_ahead_output(sys.x, D)
    degrees = sys.relative_degree(y, POINTS)
    assert degrees == (1, 1, 1)
    dec = lie.decoupling_matrix(y, sys.f, sys.columns(), sys.x, degrees)
    th = POINTS[5, 2]
    np.testing.assert_allclose(_eval(dec.E, [sys.x], POINTS[5]),
                               [[np.cos(th), -D * np.sin(th)], [np.sin(th), D * np.cos(th)], [0, 1]], atol=TOL)
    np.testing.assert_allclose(_eval(dec.P, [sys.x], POINTS[5]).ravel(), 0, atol=TOL)
    v = ca.SX.sym("v", 3)
    u = lie.io_linearising_feedback(dec, v)
    ydot = ca.mtimes(ca.jacobian(y, sys.x), sys.vector_field(u))
    for p in POINTS[:10]:
        w = RNG.uniform(-1, 1, 2)
        vt = _eval(dec.E, [sys.x], p) @ w  # ṽ in the range of E -> exact
        np.testing.assert_allclose(_eval(ydot, [sys.x, v], p, vt).ravel(), vt, atol=1e-12)


def test_relative_degree_and_decoupling_of_double_integrator():
    """ẋ1 = x2, ẋ2 = -sin x1 + u: y = x1 has r = 2, P = -sin x1, E = 1; (69)+(72) gives (73)."""
    x = ca.SX.sym("x", 2)
    sys = lie.ControlAffine(x, ca.vertcat(x[1], -ca.sin(x[0])), ca.vertcat(0, 1))
    assert lie.relative_degree(x[0], sys.f, [sys.G], x, POINTS[:, :2]) == (2,)
    assert lie.relative_degree(x[1], sys.f, sys.G, x) == (1,)  # generic points
    assert sys.relative_degree(ca.SX(1.0), POINTS[:, :2]) == (None,)
    dec = sys.decoupling(x[0], (2,))
    p = POINTS[0, :2]
    assert _eval(dec.P, [x], p) == pytest.approx(-np.sin(p[0]))
    assert _eval(dec.E, [x], p) == pytest.approx(1.0)
    # tracking y_r = sin t with K1 = 3, K2 = 2: e'' + 3 e' + 2 e = 0 (73)
    t = ca.SX.sym("t")
    yr = ca.sin(t)
    e, edot = yr - x[0], ca.cos(t) - x[1]
    v = lie.tracking_input(-ca.sin(t), [e, edot], [3.0, 2.0])
    u = lie.io_linearising_feedback(dec, v)
    xdot = sys.vector_field(u)
    # ë = ÿ_r - ẍ2 = -sin t - ẋ2 ; check ë + 3 ė + 2 e = 0 pointwise
    eddot = -ca.sin(t) - xdot[1]
    resid = eddot + 3 * edot + 2 * e
    for pt, tt in zip(POINTS[:, :2], RNG.uniform(0, 10, len(POINTS))):
        assert _eval(resid, [x, t], pt, tt) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        sys.decoupling(x[0], (None,))


def test_dynamic_feedback_linearisation_84_87():
    """Unicycle, η = [x, y] (78): compensator (84), coordinates (85), closed loop (86)-(87)."""
    sys = lie.unicycle()
    eta = sys.x[:2]
    # without extension the decoupling matrix (79) is singular: ω does not appear
    assert sys.relative_degree(eta, POINTS) == (1, 1)
    E0 = sys.decoupling(eta, (1, 1)).E
    assert all(abs(np.linalg.det(_eval(E0, [sys.x], p))) < 1e-12 for p in POINTS)
    dfl = lie.dynamic_feedback_linearisation(sys, eta, extend=[0], degrees=(2, 2))
    q, xi, u = sys.x, dfl.xi, dfl.u
    qe = dfl.extended.x
    th = q[2]
    expect_xi_dot = u[0] * ca.cos(th) + u[1] * ca.sin(th)
    expect_w = ca.vertcat(xi[0], (u[1] * ca.cos(th) - u[0] * ca.sin(th)) / xi[0])
    expect_z = ca.vertcat(q[0], q[1], xi[0] * ca.cos(th), xi[0] * ca.sin(th))
    for p in RNG.uniform(-2, 2, (15, 4)):
        p[3] = p[3] + np.sign(p[3]) * 0.5           # stay away from ξ = 0
        up = RNG.uniform(-1, 1, 2)
        np.testing.assert_allclose(_eval(dfl.xi_dot - expect_xi_dot, [qe, u], p, up).ravel(), 0, atol=1e-12)
        np.testing.assert_allclose(_eval(dfl.w - expect_w, [qe, u], p, up).ravel(), 0, atol=1e-12)
        np.testing.assert_allclose(_eval(dfl.coordinates - expect_z, [qe], p).ravel(), 0, atol=1e-12)
        # (86): ż̃ = A z̃ + B u with the closed loop q̇ = G w, ξ̇ = a + b u
        closed = ca.vertcat(sys.vector_field(dfl.w), dfl.xi_dot)
        zdot = ca.mtimes(ca.jacobian(dfl.coordinates, qe), closed)
        zp = _eval(dfl.coordinates, [qe], p).ravel()
        np.testing.assert_allclose(_eval(zdot, [qe, u], p, up).ravel(), [zp[2], zp[3], up[0], up[1]], atol=1e-12)


def test_chained_form_61_four_states_needs_depth_3():
    """(61) with n = 4: g1 = [1, 0, z2, z3], g2 = [0, 1, 0, 0]; span{g1, g2, [g1,g2]} has rank 3 and
    [g1, [g1, g2]] brings rank 4 (so the Lie-algebra rank condition needs depth 3)."""
    z = ca.SX.sym("z", 4)
    g1, g2 = ca.vertcat(1, 0, z[1], z[2]), ca.vertcat(0, 1, 0, 0)
    pts = RNG.uniform(-2, 2, (20, 4))
    assert lie.accessibility_rank([g1, g2], z, pts, depth=2).rank == 3
    res = lie.accessibility_rank([g1, g2], z, pts, depth=3)
    assert res.rank == 4 and "[g1,[g1,g2]]" in res.labels
    # [g1, g2] = -e3 and [g1, [g1, g2]] = e4 (closed forms with the convention of (56)/(60))
    np.testing.assert_allclose(_eval(lie.lie_bracket(g1, g2, z), [z], pts[0]).ravel(), [0, 0, -1, 0], atol=TOL)
    np.testing.assert_allclose(_eval(lie.ad(g1, g2, z, 2), [z], pts[0]).ravel(), [0, 0, 0, 1], atol=TOL)
