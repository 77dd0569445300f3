"""Low-level controllers of Chapter 5 on single WMRs, run through the engine.

- (169)-(173): the derived compensator equals the thesis's closed form;
- (171)-(172): on a circular reference the error obeys e'' + k_d e' + k_p e = 0 exactly, i.e. it
  decays at the rate the (python-control) gains set;
- (178): the guard keeps ω finite through a reversal of direction;
- (74)-(76): the point-ahead output follows its reference exactly (e = e0 exp(-K1 t)).
"""

import math

import casadi as ca
import numpy as np
import pytest

from workbench.control.gains import GainDesign, GainMethod, design_gains
from workbench.control.lowlevel import dfl_compensator, dfl_decoupling, pd_law, point_ahead_law, \
    singularity_guard, tip_function
from workbench.models.wmr import unicycle
from workbench.simulation.engine import BoundSchedule, Engine, EngineOptions, System

DT = 1e-3


def _run(dynamics, z0, t_final, reset=None, output_every=1):
    sysm = System("wmr-test", dynamics, np.zeros(0), reset=reset, sync_every=1 if reset is not None else 0)
    eng = Engine(sysm, EngineOptions(dt=DT, output_every=output_every))
    return eng.run_window(eng.initial_state(z0), 0, int(round(t_final / DT)), BoundSchedule.unbounded(0))


def _circle(t, r=2.0, w=1.0):
    ref = ca.vertcat(r * ca.cos(w * t), r * ca.sin(w * t))
    return ref, ca.jacobian(ref, t), ca.jacobian(ca.jacobian(ref, t), t)


def test_compensator_is_173():
    f, E = dfl_compensator(), dfl_decoupling()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=3)
        xi = rng.uniform(0.2, 3.0) * rng.choice([-1, 1])
        u = rng.normal(size=2)
        xi_dot, v, om = (float(a) for a in f(q, xi, u))
        c, s = math.cos(q[2]), math.sin(q[2])
        assert xi_dot == pytest.approx(u[0] * c + u[1] * s, rel=1e-12, abs=1e-12)
        assert v == pytest.approx(xi)
        assert om == pytest.approx((u[1] * c - u[0] * s) / xi, rel=1e-12, abs=1e-12)
        assert np.asarray(E(q, xi)) == pytest.approx(np.array([[c, -xi * s], [s, xi * c]]), abs=1e-14)


def _dfl_system(gains, reference, xi_min=0.01, disturbance=None):
    z, u, t = ca.SX.sym("z", 5), ca.SX.sym("u", 0), ca.SX.sym("t")  # [x, y, theta, xi, resets]
    ref, ref_dot, ref_ddot = reference(t)
    xi = singularity_guard(z[3], xi_min)
    eta_dot = xi * ca.vertcat(ca.cos(z[2]), ca.sin(z[2]))
    u_ll = pd_law(z[0:2], eta_dot, ref, ref_dot, ref_ddot, gains.kp, gains.kd)
    xi_dot, v, om = dfl_compensator()(z[0:3], xi, u_ll)
    dyn = ca.Function("f", [z, u, t, ca.SX.sym("p", 0)], [ca.vertcat(unicycle(z[2], v, om), xi_dot, 0)])
    p = ca.SX.sym("p", 0)
    hit = ca.fabs(z[3]) < xi_min
    reset = ca.Function("g", [z, t, p], [ca.vertcat(z[0:3], singularity_guard(z[3], xi_min), z[4] + hit)])
    omega = ca.Function("omega", [z, t], [om])
    return dyn, reset, omega


def test_dfl_converges_at_the_rate_the_gains_set():
    poles = (-1.5, -3.0)
    g = design_gains(GainDesign(GainMethod.PLACE, poles=poles))
    dyn, reset, _ = _dfl_system(g, _circle)
    z0 = np.array([2.5, -0.4, 1.3, 1.5, 0.0])  # off the circle (2, 0), heading and speed wrong
    traj = _run(dyn, z0, 4.0, reset, output_every=10)
    t = traj.t
    ref = np.column_stack([2 * np.cos(t), 2 * np.sin(t)])
    e = ref - traj.z[:, 0:2]
    # analytic: e'' + kd e' + kp e = 0 with e(0), e'(0) = ref'(0) - xi0 (cos th0, sin th0)
    e0 = np.array([2.0, 0.0]) - z0[:2]
    de0 = np.array([0.0, 2.0]) - z0[3] * np.array([np.cos(z0[2]), np.sin(z0[2])])
    p1, p2 = poles
    c2 = (de0 - p1 * e0) / (p2 - p1)
    c1 = e0 - c2
    e_exact = c1[None, :] * np.exp(p1 * t)[:, None] + c2[None, :] * np.exp(p2 * t)[:, None]
    assert traj.z[-1, 4] == 0  # the guard never acted
    assert np.max(np.abs(e - e_exact)) < 1e-7
    # and the rate: the slope of log|e| over the tail is the slowest pole, -1.5 /s
    tail = t >= 2.0
    slope = np.polyfit(t[tail], np.log(np.linalg.norm(e[tail], axis=1)), 1)[0]
    assert slope == pytest.approx(-1.5, rel=0.02)


def test_guard_keeps_omega_finite_through_a_reversal():
    g = design_gains(GainDesign())

    def back_and_forth(t):
        ref = ca.vertcat(2 * ca.sin(t), 0 * t)
        return ref, ca.jacobian(ref, t), ca.jacobian(ca.jacobian(ref, t), t)

    dyn, reset, omega = _dfl_system(g, back_and_forth)
    z0 = np.array([0.0, 0.0, 0.0, 2.0, 0.0])  # on the reference, heading along it
    traj = _run(dyn, z0, 4.0, reset, output_every=1)  # the reference reverses at t = pi/2
    assert traj.status.finished and np.isfinite(traj.z).all()
    assert traj.z[-1, 4] > 0  # the guard acted
    om = np.array([float(omega(z, t)) for z, t in zip(traj.z, traj.t)])
    assert np.isfinite(om).all()
    # |ω| <= |u| / ξ_min with |u| bounded along the run
    assert np.abs(om).max() < 1e4
    # the WMR reversed (ξ changed sign: it drives backwards); the guard's kick is a bounded
    # transient that the PD law (172) then removes
    assert traj.z[:, 3].min() < 0 < traj.z[:, 3].max()
    err = np.hypot(traj.z[:, 0] - 2 * np.sin(traj.t), traj.z[:, 1])
    assert err.max() < 2.0 and err[-1] < 0.5 * err[traj.t > 1.5].max()


def test_without_guard_the_compensator_is_singular():
    f = dfl_compensator()
    out = f([0, 0, 0], 0.0, [1.0, 1.0])
    assert not np.isfinite(float(out[2]))  # ω = (u2 cos θ - u1 sin θ)/ξ at ξ = 0
    out = f([0, 0, 0], float(singularity_guard(0.0)), [1.0, 1.0])
    assert float(out[2]) == pytest.approx(100.0)


@pytest.mark.parametrize("D", [0.05, 0.3])
def test_point_ahead_follows_its_reference_exactly(D):
    K1 = 3.0
    z, u, t, p = ca.SX.sym("z", 3), ca.SX.sym("u", 0), ca.SX.sym("t"), ca.SX.sym("p", 0)
    ref, ref_dot, _ = _circle(t, r=1.5, w=0.8)
    e = ref - tip_function()(z, D)
    v, om = point_ahead_law()(z, D, ref_dot, e, ca.DM([K1, K1]))
    dyn = ca.Function("f", [z, u, t, p], [unicycle(z[2], v, om)])
    # on the reference at t = 0: tip = (1.5, 0); the pose behind it by D, any heading
    th0 = 0.7
    z_on = np.array([1.5 - D * math.cos(th0), -D * math.sin(th0), th0])
    traj = _run(dyn, z_on, 5.0, output_every=10)
    tips = np.array([np.asarray(tip_function()(zz, D)).ravel() for zz in traj.z])
    refs = np.column_stack([1.5 * np.cos(0.8 * traj.t), 1.5 * np.sin(0.8 * traj.t)])
    assert np.max(np.linalg.norm(tips - refs, axis=1)) < 1e-9
    # off the reference: e(t) = e0 exp(-K1 t) per axis (74)-(76)
    z_off = z_on + np.array([0.4, -0.3, 0.0])
    traj = _run(dyn, z_off, 2.0, output_every=10)
    tips = np.array([np.asarray(tip_function()(zz, D)).ravel() for zz in traj.z])
    refs = np.column_stack([1.5 * np.cos(0.8 * traj.t), 1.5 * np.sin(0.8 * traj.t)])
    e0 = np.array([-0.4, 0.3])
    assert np.max(np.abs(refs - tips - e0[None, :] * np.exp(-K1 * traj.t)[:, None])) < 1e-9
