"""Symbolic RC servo model, thesis eq. (157).

The reduced actuator model of Section 4.2 is

.. math:: \\dot\\omega = a_1 U - a_2 \\omega - a_3 \\operatorname{sgn}(\\omega)   \\qquad (157)

with :math:`a_1 = K_1/J`, :math:`a_2 = (\\eta + K_b)/J`, :math:`a_3 = \\mu/J` (158).  Every
parameter, and the smoothing width ``eps`` of the sign function, is a symbol or an argument: this
module contains no numerical values.  Where a differentiable model is needed (output-error
identification, Gauss-Newton Jacobians) ``sgn(omega)`` is replaced by ``tanh(omega/eps)``;
``eps=None`` keeps the exact (non-smooth) sign.
"""

from __future__ import annotations

import math

import casadi as ca

#: parameter names of (157), in order
PARAMETERS = ("a1", "a2", "a3")
#: state names: shaft angle (rad) and angular velocity (rad/s)
STATES = ("angle", "omega")
#: input names: voltage (V)
INPUTS = ("U",)


def sign(omega, eps=None):
    """``sgn(omega)`` or its smooth replacement ``tanh(omega/eps)``.

    Parameters
    ----------
    omega : casadi.SX or casadi.MX or float
        Angular velocity (rad/s).
    eps : symbol or float or None
        Smoothing width (rad/s).  ``None`` gives the exact sign of (157).
    """
    if eps is None:
        return ca.sign(omega)
    return ca.tanh(omega / eps)


def servo_acceleration(omega, U, a1, a2, a3, eps=None):
    """Right-hand side of (157): ``a1 U - a2 omega - a3 sgn(omega)``."""
    return a1 * U - a2 * omega - a3 * sign(omega, eps)


def steady_speed(U, a1, a2, a3):
    """The speed (157) settles at under a constant voltage ``U > 0``: ``ω̇ = 0`` with ``ω > 0`` gives

    .. math:: \\omega_\\infty = (a_1 U - a_3) / a_2

    (by symmetry ``−ω_∞`` under ``−U``).  ``inf`` when ``a2 = 0`` (no viscous friction: the wheel
    never settles); ``0`` when ``a1 U ≤ a3`` (the Coulomb friction holds the wheel).  Plain floats.
    """
    drive = float(max(a1 * U - a3, 0))
    if a2 <= 0:
        return math.inf if drive else drive
    return drive / a2


def servo_ode(smooth: bool = True) -> ca.Function:
    """The servo state equation as a CasADi Function.

    Returns
    -------
    casadi.Function
        ``servo_ode(x[2], u[1], p[3], eps) -> xdot[2]`` with ``x = [angle, omega]``,
        ``u = [U]``, ``p = [a1, a2, a3]`` and ``xdot = [omega, (157)]``.  With ``smooth=False``
        the sign is exact and ``eps`` is ignored.
    """
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 3)
    eps = ca.SX.sym("eps")
    acc = servo_acceleration(x[1], u[0], p[0], p[1], p[2], eps if smooth else None)
    return ca.Function("servo_ode", [x, u, p, eps], [ca.vertcat(x[1], acc)],
                       ["x", "u", "p", "eps"], ["xdot"])
