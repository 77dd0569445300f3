"""Symbolic differential-drive WMR models, thesis eqs. (154), (156) and (165).

Kinematics (154) in terms of the wheel speeds,

.. math::
   \\dot x = \\tfrac12(\\omega_R R_R + \\omega_L R_L)\\cos\\theta,\\quad
   \\dot y = \\tfrac12(\\omega_R R_R + \\omega_L R_L)\\sin\\theta,\\quad
   \\dot\\theta = \\tfrac1l(\\omega_R R_R - \\omega_L R_L),

which is the unicycle (58)/(165) with ``v = (ω_R R_R + ω_L R_L)/2`` and
``ω = (ω_R R_R − ω_L R_L)/l``.  The actuated model (156) adds one servo (157) per wheel.
The wheel radii ``R_R, R_L`` and the axle length ``l`` are never given by the thesis
(ERRATA 9): they are always arguments here.  No numerical values live in this module.
"""

from __future__ import annotations

import casadi as ca

from workbench.models.servo import servo_acceleration

#: parameter names of (156), one servo (157) per wheel
PARAMETERS = ("a1_R", "a2_R", "a3_R", "a1_L", "a2_L", "a3_L")
#: state names, in order (note: (156) lists omega_L before omega_R; we keep R first)
STATES = ("x", "y", "theta", "omega_R", "omega_L")
INPUTS = ("U_R", "U_L")
#: geometry names: wheel radii (m) and axle length (m)
GEOMETRY = ("R_R", "R_L", "L")


def unicycle(theta, v, w):
    """Unicycle kinematics (58)/(165): ``[v cos θ, v sin θ, w]``."""
    return ca.vertcat(v * ca.cos(theta), v * ca.sin(theta), w)


def body_velocity(omega_R, omega_L, R_R, R_L, L):
    """Forward speed ``v`` and turn rate ``w`` from the wheel speeds, (154)."""
    v = (omega_R * R_R + omega_L * R_L) / 2
    w = (omega_R * R_R - omega_L * R_L) / L
    return v, w


def wheel_speeds(v, w, R_R, R_L, L):
    """Inverse of :func:`body_velocity`: ``ω_R = (v + l w/2)/R_R``, ``ω_L = (v − l w/2)/R_L``.

    Together with ``v = ẋ cos θ + ẏ sin θ`` (ERRATA 6) this is the singularity-free form of (162).
    """
    return (v + L * w / 2) / R_R, (v - L * w / 2) / R_L


def kinematics(pose, omega_R, omega_L, R_R, R_L, L):
    """Right-hand side of (154) for ``pose = [x, y, theta]``."""
    v, w = body_velocity(omega_R, omega_L, R_R, R_L, L)
    return unicycle(pose[2], v, w)


def wmr_ode(smooth: bool = True) -> ca.Function:
    """The actuated WMR (156) as a CasADi Function.

    Returns
    -------
    casadi.Function
        ``wmr_ode(x[5], u[2], p[6], g[3], eps) -> xdot[5]`` with
        ``x = [x, y, theta, omega_R, omega_L]``, ``u = [U_R, U_L]``,
        ``p = [a1_R, a2_R, a3_R, a1_L, a2_L, a3_L]`` and geometry ``g = [R_R, R_L, L]``.
    """
    x = ca.SX.sym("x", 5)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", 6)
    g = ca.SX.sym("g", 3)
    eps = ca.SX.sym("eps")
    e = eps if smooth else None
    pose_dot = kinematics(x[0:3], x[3], x[4], g[0], g[1], g[2])
    wR = servo_acceleration(x[3], u[0], p[0], p[1], p[2], e)
    wL = servo_acceleration(x[4], u[1], p[3], p[4], p[5], e)
    return ca.Function("wmr_ode", [x, u, p, g, eps], [ca.vertcat(pose_dot, wR, wL)],
                       ["x", "u", "p", "g", "eps"], ["xdot"])
