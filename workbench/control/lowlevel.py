"""Low-level WMR controllers of Chapter 5: dynamic feedback linearisation (168)-(178) and the
input-output linearisation of a point ahead (74)-(76).

The linearising laws are *derived*, not typed in: :mod:`workbench.control.lie` computes the
decoupling matrices by Lie derivatives on the CasADi unicycle (58)/(165), once, and this module
turns them into small Functions that the two-layer system (:mod:`workbench.systems.wmr_swarm`)
calls inside its continuous dynamics.

- :func:`dfl_compensator` -- (168)-(173): the compensator state ξ = v, the decoupling matrix of
  (169) on the extended state ``[x, y, θ, ξ]`` with output η = (x, y) (relative degree (2, 2)), and
  ``[ã, ω] = E⁻¹ u`` (170), so that ``η̈ = u`` (171, ERRATA 5).
- :func:`pd_law` -- (172): ``u = ẍ_d + k_p (x_d − η) + k_d (ẋ_d − η̇)``.
- :func:`singularity_guard` -- (178): ``|ξ| < ξ_min`` is replaced by ``±ξ_min`` keeping its sign
  (ξ = 0 counts as positive).
- :func:`dfl_law` -- (172)-(173) for a robot whose speed is *measured*: the feedback is
  ``η̇ = v_robot (cos θ, sin θ)`` (the robot's speed, e.g. ``r (ω_R + ω_L)/2`` through (154), or
  the camera's estimate), not the compensator's own ξ; for the kinematic unicycle (165)
  ``v_robot = ξ`` and it is the thesis's law.  With an actuated robot ξ (the speed command) is
  held within what the servos deliver (:func:`anti_windup`, :func:`reachable_speed`).
- :func:`reachable_speed` -- the anti-windup bound: the largest forward speed both wheels hold at
  the voltage limit, ``v_max = min_w R_w (a1_w U_max − a3_w)/a2_w``, (157) at steady state
  (:func:`workbench.models.servo.steady_speed`) through (154) with ω = 0.
- :func:`point_ahead_law` -- (74)-(76) for the tip ``y = (x + D cos θ, y + D sin θ)``: its
  decoupling matrix is square with determinant D, so (75) is the exact inverse and the tip obeys
  ``ẏ = ẏ_r + K₁ e`` exactly.  (74) also lists θ as a third output; with it, (75) is a
  least-squares input and the tip is no longer tracked exactly, so the tip alone is used here.
"""

from __future__ import annotations

import math
from enum import Enum
from functools import lru_cache

import casadi as ca

from workbench.control.lie import (decoupling_matrix, dynamic_feedback_linearisation, io_linearising_feedback,
                                   point_ahead_output, unicycle)
from workbench.models.servo import steady_speed

#: (178): the threshold and the value ξ is reset to
XI_MIN = 0.01


class LowLevel(str, Enum):
    """The low-level controller of each WMR (``--low-level``)."""

    DFL = "dfl"  # dynamic feedback linearisation (168)-(173), Section 5.1
    IO = "io"  # input-output linearisation of a point ahead (74)-(76), Section 2.3.2


@lru_cache(maxsize=None)
def dfl_compensator() -> ca.Function:
    """``(q[3], ξ, u[2]) -> (ξ̇, v, ω)``: the dynamic compensator (173), derived.

    The unicycle (165) extended by ``v = ξ`` (168) has, for η = (x, y), the decoupling matrix
    ``E = [[cos θ, −ξ sin θ], [sin θ, ξ cos θ]]`` of (169) (computed by Lie derivatives) and
    ``P = 0``; ``[ξ̇, ω] = E⁻¹ u`` is (170), i.e. ``ξ̇ = u₁ cos θ + u₂ sin θ`` and
    ``ω = (u₂ cos θ − u₁ sin θ)/ξ``.  Singular at ξ = 0: guard ξ with :func:`singularity_guard`.
    """
    sys = unicycle()
    q = sys.x
    dfl = dynamic_feedback_linearisation(sys, q[0:2], extend=[0], degrees=(2, 2))
    xi = dfl.xi
    xi_dot = ca.simplify(dfl.xi_dot)
    w = ca.simplify(dfl.w)
    return ca.Function("dfl_compensator", [q, xi, dfl.u], [xi_dot, w[0], w[1]],
                       ["q", "xi", "u"], ["xi_dot", "v", "omega"])


@lru_cache(maxsize=None)
def dfl_decoupling() -> ca.Function:
    """``(q[3], ξ) -> E`` of (169) (for tests and documentation)."""
    sys = unicycle()
    dfl = dynamic_feedback_linearisation(sys, sys.x[0:2], extend=[0], degrees=(2, 2))
    return ca.Function("dfl_E", [sys.x, dfl.xi], [dfl.decoupling.E], ["q", "xi"], ["E"])


def pd_law(eta, eta_dot, ref, ref_dot, ref_ddot, kp, kd):
    """(172): ``u = ẍ_d + k_p ∘ (x_d − η) + k_d ∘ (ẋ_d − η̇)`` (per-axis gains)."""
    kp, kd = ca.DM(list(kp)), ca.DM(list(kd))
    return ref_ddot + kp * (ref - eta) + kd * (ref_dot - eta_dot)


def singularity_guard(xi, xi_min: float = XI_MIN):
    """(178): ξ if |ξ| ≥ ξ_min, else ξ_min with the sign of ξ (+ for ξ = 0)."""
    return ca.if_else(ca.fabs(xi) < xi_min, ca.if_else(xi < 0, -xi_min, xi_min), xi)


def reachable_speed(servo, radii, U_max: float) -> float:
    """The anti-windup bound on the compensator's ξ: the largest speed the robot holds at the
    voltage limit ``U_max`` driving straight,

    .. math:: v_{max} = \\min_{w \\in \\{R, L\\}} R_w \\, (a_{1,w} U_{max} - a_{3,w}) / a_{2,w},

    i.e. (157) at steady state (``ω̇ = 0``: :func:`~workbench.models.servo.steady_speed`) per wheel,
    through (154) with ω = 0 (both wheels at the same rim speed).  ``servo`` is (157)'s
    ``(a1_R, a2_R, a3_R, a1_L, a2_L, a3_L)``, ``radii`` ``(R_R, R_L)``; ``inf`` for ``U_max = inf``.
    A turning robot's outer wheel needs more, so at ``v_max`` it cannot also turn at full rate.
    """
    a1R, a2R, a3R, a1L, a2L, a3L = (float(a) for a in servo)
    R_R, R_L = (float(r) for r in radii)
    return min(R_R * steady_speed(U_max, a1R, a2R, a3R), R_L * steady_speed(U_max, a1L, a2L, a3L))


def anti_windup(xi, v_max: float):
    """ξ held within ``[−v_max, v_max]`` (:func:`reachable_speed`); ξ itself for ``v_max = inf``."""
    if math.isinf(v_max):
        return xi
    return ca.fmin(ca.fmax(xi, -v_max), v_max)


def dfl_law(q, xi, ref, ref_dot, ref_ddot, *, kp, kd, v_robot=None, d=0, v_max: float = math.inf,
            xi_min: float = XI_MIN):
    """One robot's DFL (172)-(173) fed back from the robot: ``(ξ̇, v, ω)``.

    ``q`` is the pose the controller sees (true or the camera's), ``xi`` the compensator's state
    (168), ``v_robot`` the robot's measured speed (``None``: the kinematic unicycle (165), whose
    speed *is* the command ``ξ_g`` below -- the thesis's law).  The PD law (172) uses
    ``η̇ = v_robot (cos θ, sin θ)``; ``d`` enters as ``η̈ = u + d`` (ERRATA 10).  The compensator
    (173) divides by ``ξ_g = guard(clamp(ξ))``: clamped to ``±v_max`` (:func:`anti_windup`), then
    the guard (178).  Anti-windup by conditional integration: ``ξ̇ = 0`` while ξ is at a bound and
    ``ã`` pushes it further out (the speed command stops growing where the servos cannot follow).
    ``v = ξ_g`` is the speed command.
    """
    xi_g = singularity_guard(anti_windup(xi, v_max), xi_min)
    eta_dot = (xi_g if v_robot is None else v_robot) * ca.vertcat(ca.cos(q[2]), ca.sin(q[2]))
    u = pd_law(q[0:2], eta_dot, ref, ref_dot, ref_ddot, kp, kd) + d
    xi_dot, v, om = dfl_compensator()(q, xi_g, u)
    if not math.isinf(v_max):
        out = ca.logic_or(ca.logic_and(xi >= v_max, xi_dot > 0), ca.logic_and(xi <= -v_max, xi_dot < 0))
        xi_dot = ca.if_else(out, 0, xi_dot)
    return xi_dot, v, om


@lru_cache(maxsize=None)
def point_ahead_law() -> ca.Function:
    """``(q[3], D, ẏ_r[2], e[2], K₁[2]) -> (v, ω)``: (75)-(76) for the tip of (74).

    The decoupling matrix ``E = ∂y/∂q · G`` of the tip (relative degree (1, 1)) is derived from
    the unicycle by Lie derivatives: ``E = [[cos θ, −D sin θ], [sin θ, D cos θ]]``.
    """
    sys = unicycle()
    q = sys.x
    D = ca.SX.sym("D")
    tip = point_ahead_output(q, D)[0:2]
    dec = decoupling_matrix(tip, sys.f, sys.columns(), q, (1, 1))
    yr_dot, e, K1 = ca.SX.sym("yr_dot", 2), ca.SX.sym("e", 2), ca.SX.sym("K1", 2)
    v_tilde = yr_dot + K1 * e  # (76)
    w = ca.simplify(io_linearising_feedback(dec, v_tilde))  # (75)
    return ca.Function("point_ahead", [q, D, yr_dot, e, K1], [w[0], w[1]],
                       ["q", "D", "yr_dot", "e", "K1"], ["v", "omega"])


@lru_cache(maxsize=None)
def tip_function() -> ca.Function:
    """``(q[3], D) -> (x + D cos θ, y + D sin θ)``, the tip output of (74)."""
    q, D = ca.SX.sym("q", 3), ca.SX.sym("D")
    return ca.Function("tip", [q, D], [point_ahead_output(q, D)[0:2]], ["q", "D"], ["tip"])
