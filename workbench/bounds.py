"""Analytic bounds of the classic swarm models, Section 2.1: (6), (7), (15), (16), (22), (31), (32), (40).

Plain numbers in, plain numbers out; the simulations (:mod:`workbench.systems.classic`) report
each next to what they measure.  Where the printed formula is not what its own argument gives,
both are here and the docs say which one the summaries compare with (see :func:`reaching_time`
and :func:`sliding_gain`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["aggregation_radius", "aggregation_time", "gaussian_repulsion_bound", "bounded_repulsion_error",
           "bounded_repulsion_time", "rms_error_bound", "sliding_gain", "sliding_gain_31", "reaching_time",
           "reaching_time_32", "foraging_radius"]


def aggregation_radius(a: float, b: float, c: float) -> float:
    """r̄ of (6): ``(b/a) sqrt(c/2) exp(-1/2)``, the radius of the ball (5) around x̄ that every
    agent of (1)-(2) enters in finite time."""
    return b / a * math.sqrt(c / 2) * math.exp(-0.5)


def aggregation_time(a: float, r_bar: float, e0_norms) -> float:
    """t̄ of (7): ``max_i -1/(2a) ln(r̄² / ‖x_i(0) - x̄‖²)``; 0 if every agent starts inside r̄.

    The same formula with ε and ``2V_i(0) = ‖e_i(0)‖²`` is (16).
    """
    e0 = np.asarray(e0_norms, float)
    with np.errstate(divide="ignore"):
        times = -np.log(r_bar**2 / np.maximum(e0**2, 1e-300)) / (2 * a)
    return float(max(0.0, np.max(times))) if times.size else 0.0


def gaussian_repulsion_bound(b: float, c: float) -> float:
    """``sup_r g_r(r) r`` for the Gaussian repulsion ``g_r = b exp(-r²/c)``: ``b sqrt(c/2) e^{-1/2}``
    (at ``r = sqrt(c/2)``); the constant b of (15) for the function (2)."""
    return b * math.sqrt(c / 2) * math.exp(-0.5)


def bounded_repulsion_error(a: float, b_bound: float, M: int) -> tuple[float, float]:
    """(15): ``‖e_i‖ ≤ b(M-1)/(aM) < b/a = ε`` for ``g_a = a`` and ``g_r(r) r ≤ b``.

    Returns ``(b(M-1)/(aM), ε)``.  With the Gaussian's ``b`` (:func:`gaussian_repulsion_bound`)
    ε is r̄ of (6).
    """
    return b_bound * (M - 1) / (a * M), b_bound / a


def bounded_repulsion_time(a: float, eps: float, e0_norms) -> float:
    """t̄ of (16): ``max_i -1/(2a) ln(ε² / (2 V_i(0)))`` with ``V_i = ½ ‖e_i‖²`` (17)."""
    return aggregation_time(a, eps, e0_norms)


def rms_error_bound(a: float, b: float) -> float:
    """(22): ``e_rms ≤ sqrt(b/(2a))`` for ``g_a ≥ a`` (18) and ``g_r ≤ b/r²`` (19)."""
    return math.sqrt(b / (2 * a))


def sliding_gain_31(M_lower: float, M_upper: float, f_bar: float, J_bar: float, eta: float) -> float:
    """The gain bound of (31) as printed: ``k > (M̄ f̄ + J̄ + η) / M̲``."""
    return (M_upper * f_bar + J_bar + eta) / M_lower


def sliding_gain(M_upper: float, f_bar: float, J_bar: float, eta: float) -> float:
    """The gain the sliding condition needs for ``M_i = m_i I``, ``m_i ≤ M̄``: ``k > f̄ + M̄ (J̄ + η)``.

    From ``s_j ṡ_j = -(k/m)|s_j| - s_j f^u_j/m + s_j (d/dt ∇J)_j ≤ |s_j| (-k/m + f̄/m + J̄)``
    ≤ ``-η |s_j|``.  It equals (31) when ``M̲ = M̄ = 1``; the formation scenario uses the larger.
    """
    return f_bar + M_upper * (J_bar + eta)


def reaching_time_32(s0_norms, eta) -> float:
    """t̄ of (32) as printed: ``max_i 2 V_i(0)/η_i`` with ``V_i = ½ ‖s_i‖²`` (33), i.e. ``‖s_i(0)‖²/η_i``."""
    s0 = np.asarray(s0_norms, float)
    return float(np.max(s0**2 / np.broadcast_to(eta, s0.shape)))


def reaching_time(s0_norms, eta) -> float:
    """The reaching time the sliding condition gives: ``max_i sqrt(2 V_i(0))/η_i = ‖s_i(0)‖/η_i``.

    From ``V̇_i ≤ -η_i ‖s_i‖_1 ≤ -η_i ‖s_i‖_2 = -η_i sqrt(2 V_i)``, so ``d sqrt(V_i)/dt ≤ -η_i/√2``.
    (32) prints ``2V_i(0)/η_i`` (no square root): dimensionally inconsistent, and smaller than
    this bound whenever ``‖s_i(0)‖ < 1``.  The summaries report both and test this one.
    """
    s0 = np.asarray(s0_norms, float)
    return float(np.max(s0 / np.broadcast_to(eta, s0.shape)))


def foraging_radius(a: float, b: float, c: float, M: int, A_sigma: float, lam: float) -> float:
    """r_1 of (40): ``b(M-1)/(aM + A_σ - λ) sqrt(c/2) exp(-1/2)`` for the quadratic profile (38)
    and any small λ > 0 (needs ``aM + A_σ > λ``)."""
    den = a * M + A_sigma - lam
    if den <= 0:
        return math.inf
    return b * (M - 1) / den * math.sqrt(c / 2) * math.exp(-0.5)
