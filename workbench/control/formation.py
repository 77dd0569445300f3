"""The sliding-mode formation controller of Section 2.1 C, eqs. (27)-(31).

``s_i = ẋ_i + ∇_{x_i} J(x)`` (27) and ``u_i = -diag(k_i) φ(s_i) + f_i^k`` (30), with φ the signum
(the thesis) or the boundary-layer saturation ``sat(s/ε)`` (:func:`workbench.control.sliding.switching_function`).
On ``s_i = 0`` the agent moves along the negative gradient (28), the aggregation law (11).
"""

from __future__ import annotations

from workbench.config.settings import Switching
from workbench.control.sliding import switching_function

__all__ = ["sliding_surface", "formation_input"]


def sliding_surface(v, grad_J):
    """(27): ``s = ẋ + ∇J``, columns per agent (n × M)."""
    return v + grad_J


def formation_input(s, k, known_force, switching: Switching, eps):
    """(30): ``u = -k φ(s) + f^k`` (``k`` scalar or per-axis; φ = sgn or sat(s/ε))."""
    return -k * switching_function(switching, s, eps) + known_force

