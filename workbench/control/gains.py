"""Gains of the low-level PD law (172) by pole placement or LQR with python-control.

After dynamic feedback linearisation each axis of a WMR is the double integrator (171),
``η̈ = u``.  With (172), ``u = ẍ_d + k_p e + k_d ė``, the error obeys

.. math:: \\ddot e + k_d \\dot e + k_p e = 0,

i.e. ``ẋ_e = (A - B K) x_e`` with ``A = [[0, 1], [0, 0]]``, ``B = [0, 1]ᵀ`` and ``K = [k_p, k_d]``.
:func:`design_gains` computes K per axis:

- ``PLACE``: the closed-loop poles asked for.  ``control.place`` (Tits-Yang) cannot place a pole
  of multiplicity larger than rank B = 1, so repeated poles use ``control.acker`` (Ackermann's
  formula, exact for this single-input pair).  (177), k_p = k_d = 4, is the double pole -2.
- ``LQR``: ``control.lqr(A, B, Q, R)``.  For this pair ``k_p = √(q₁/r)``, ``k_d = √(q₂/r + 2k_p)``;
  ``Q = diag(16, 8)``, ``R = 1`` gives (177) exactly.
- ``DIRECT``: k_p, k_d as given (the thesis's (177)).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

#: the double integrator (171), one axis
A_AXIS = np.array([[0.0, 1.0], [0.0, 0.0]])
B_AXIS = np.array([[0.0], [1.0]])


class GainMethod(str, Enum):
    DIRECT = "direct"
    PLACE = "place"
    LQR = "lqr"


@dataclass(frozen=True)
class GainDesign:
    """How the PD gains (172) are obtained (the same for both axes; (177) by default).

    Attributes
    ----------
    method : GainMethod
    kp, kd : float
        ``DIRECT``: the gains themselves (177).
    poles : tuple of complex
        ``PLACE``: the two closed-loop poles of one axis (default the double pole -2 of (177)).
    Q : tuple of float, R : float
        ``LQR``: diagonal state weight and input weight (default diag(16, 8), 1: (177)).
    """

    method: GainMethod = GainMethod.DIRECT
    kp: float = 4.0
    kd: float = 4.0
    poles: tuple = (-2.0, -2.0)
    Q: tuple = (16.0, 8.0)
    R: float = 1.0


@dataclass(frozen=True)
class PDGains:
    """``k_p = [k_p1, k_p2]``, ``k_d = [k_d1, k_d2]`` of (172) and the closed-loop poles per axis."""

    kp: tuple
    kd: tuple
    poles: tuple

    @property
    def decay_rate(self) -> float:
        """The slowest closed-loop rate ``min_i -Re(λ_i)`` over the axes (1/s)."""
        return float(min(-np.real(p) for axis in self.poles for p in axis))


def _axis_gain(design: GainDesign) -> np.ndarray:
    if design.method is GainMethod.DIRECT:
        return np.array([design.kp, design.kd], float)
    import control  # (imported only when needed: it pulls in scipy.signal, seconds to import)

    if design.method is GainMethod.PLACE:
        poles = np.asarray(design.poles, complex)
        if poles.size != 2:
            raise ValueError("two poles per axis: the double integrator (171) is of order 2")
        if np.any(np.real(poles) >= 0):
            raise ValueError(f"poles must lie in the open left half-plane, got {design.poles}")
        if np.isclose(poles[0], poles[1]):
            K = control.acker(A_AXIS, B_AXIS, poles)
        else:
            K = control.place(A_AXIS, B_AXIS, poles)
        return np.real(np.asarray(K, complex)).ravel()
    Q = np.diag(np.asarray(design.Q, float))
    K, _, _ = control.lqr(A_AXIS, B_AXIS, Q, np.array([[float(design.R)]]))
    return np.asarray(K, float).ravel()


def design_gains(design: GainDesign = GainDesign()) -> PDGains:
    """The gains (172) of both axes for ``design`` (defaults: (177))."""
    K = _axis_gain(design)
    if not np.all(K > 0):
        raise ValueError(f"(172) needs k_p > 0 and k_d > 0, got {K}")
    poles = tuple(np.linalg.eigvals(A_AXIS - B_AXIS @ K[None, :]))
    return PDGains(kp=(float(K[0]),) * 2, kd=(float(K[1]),) * 2, poles=(poles, poles))
