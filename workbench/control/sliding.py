"""Sliding-mode virtual controllers, Section 3.2, eqs. (102)-(131).

Each controlled output ``y`` (centre x̄, temperature T, potential J, or one a user adds) has a
desired signal ``y_des(t)`` and a sliding surface

- relative degree 2 (x̄ (103), J (123)): ``s = (ẏ - ẏ_des) + λ (y - y_des)``;
- relative degree 1 (T (113)):           ``s = y - y_des``.

With ``y^{(r)} = drift + B u + D d`` from :mod:`workbench.control.effectiveness`, the virtual input
``ν = B u`` is chosen to cancel the drift and to reach the surface:

- r = 2: ``ν = -(drift + λ (ẏ - ẏ_des)) + ÿ_des - k ∘ φ(s/ε)``   ((107)/(112), (128)/(131));
- r = 1: ``ν = -drift + ẏ_des - k ∘ φ(s/ε)``                      ((118)/(122)),

where φ is ``sgn`` or the boundary-layer ``sat``.  For constant J_des the potential law reduces to
(131) exactly; the thesis's ``ẍ̃_des`` is the desired acceleration ``ẍ_des`` (ERRATA 3) and the
boundary layer acts per axis, ``sat(s̄_j/ε_j)`` (ERRATA 4).

The gains follow (111), (121) and (130) for the three thesis outputs.  An output without a closed
form gets the Cauchy-Schwarz bound ``k = Σ_i β_i ‖D_i‖ + η`` (D_i the block of D acting on d_i),
which the thesis's triangle-inequality gains dominate.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from workbench.config.settings import Switching
from workbench.control.effectiveness import OutputDerivatives, differentiate_output
from workbench.models.swarm import SwarmModel

__all__ = ["Switching", "SlidingOutput", "switching_function", "cauchy_schwarz_bound",
           "centre_output", "temperature_output", "potential_output", "custom_output"]


def switching_function(kind: Switching, s, eps):
    """``sgn(s)`` or ``sat(s/ε)`` elementwise."""
    if kind is Switching.SIGN:
        return ca.sign(s)
    return ca.fmin(1, ca.fmax(-1, s / eps))


@dataclass(frozen=True)
class SlidingOutput:
    """One controlled macroscopic output and its sliding-mode law.

    Attributes
    ----------
    name : str
    derivatives : OutputDerivatives
        ``y``, ``ẏ``, drift, B and D, from :func:`differentiate_output`.
    target : casadi.SX
        ``y_des(t)`` as an expression of the time symbol, shape (k, 1).
    lam : casadi.DM
        λ per component (used for relative degree 2), shape (k, 1).
    eta : casadi.DM
        η per component, shape (k, 1).
    eps : casadi.DM
        Boundary-layer thickness ε per component, shape (k, 1).
    bound : casadi.SX
        The disturbance bound that the gain must dominate, so ``k = bound + η``, shape (k, 1).
    """

    name: str
    derivatives: OutputDerivatives
    target: ca.SX
    lam: ca.DM
    eta: ca.DM
    eps: ca.DM
    bound: ca.SX

    @property
    def dimension(self) -> int:
        return self.derivatives.value.numel()

    @property
    def gain(self) -> ca.SX:
        """The switching gain k = bound + η ((111), (121), (130))."""
        return self.bound + self.eta

    def surface_and_input(self, t, switching: Switching):
        """Return ``(s, ν)`` of this output as expressions of the state, parameters and t."""
        der = self.derivatives
        e = der.value - self.target
        e_dot = der.rate - ca.jacobian(self.target, t)
        if der.relative_degree == 2:
            s = e_dot + self.lam * e
            target_dd = ca.jacobian(ca.jacobian(self.target, t), t)
            nu = -(der.drift + self.lam * e_dot) + target_dd
        else:
            s = e
            nu = -der.drift + ca.jacobian(self.target, t)
        nu = nu - self.gain * switching_function(switching, s, self.eps)
        return s, nu


def cauchy_schwarz_bound(model: SwarmModel, D, beta) -> ca.SX:
    """``Σ_i β_i ‖D_i‖`` per row of D, with D_i the n columns acting on d_i."""
    n, M = model.n, model.M
    rows = []
    for r in range(D.size1()):
        total = 0
        for i in range(M):
            total = total + beta[i] * ca.norm_2(D[r, i * n : (i + 1) * n].T)
        rows.append(total)
    return ca.vertcat(*rows)


def _col(values, k: int) -> ca.DM:
    dm = ca.DM(values)
    if dm.numel() == 1:
        dm = ca.repmat(dm, k, 1)
    return ca.reshape(dm, k, 1)


def centre_output(model: SwarmModel, target, beta, lam, eta, eps) -> SlidingOutput:
    """Centre tracking, (102)-(112), with gain (111): ``k_jc = Σ ω̄_i β_i/m_i / Σ ω̄_i + η_c``."""
    a = model.agent
    der = differentiate_output(model, model.centre, 2)
    bound = ca.sum2(a["omega_bar"] * ca.DM(beta).T / a["m"]) / ca.sum2(a["omega_bar"])
    return SlidingOutput("centre", der, target, _col(lam, model.n), _col(eta, model.n), _col(eps, model.n),
                         ca.repmat(bound, model.n, 1))


def temperature_output(model: SwarmModel, target, beta, eta, eps) -> SlidingOutput:
    """Temperature tracking, (113)-(122), with the state-dependent gain k_T(v) of (121)."""
    a = model.agent
    M = model.M
    der = differentiate_output(model, model.temperature, 1)
    b = ca.DM(beta).T
    speeds = ca.sqrt(ca.sum1(model.v**2))
    varpi = ca.sum2(a["omega_tilde"]) / ca.sum2(a["omega_bar"])  # (115)
    bound = (ca.sum2(b * a["omega_tilde"] / a["m"] * speeds)
             + varpi * ca.norm_2(model.centre_velocity) * ca.sum2(b * a["omega_bar"] / a["m"])) / M
    return SlidingOutput("temperature", der, target, _col(0, 1), _col(eta, 1), _col(eps, 1), bound)


def potential_output(model: SwarmModel, target, beta, lam, eta, eps) -> SlidingOutput:
    """Potential tracking, (123)-(131), with the state-dependent gain k_J of (130)."""
    a = model.agent
    der = differentiate_output(model, model.potential, 2)
    b = ca.DM(beta).T
    dist = ca.sqrt(ca.sum1((model.x - ca.repmat(model.centre, 1, model.M)) ** 2))
    spread = ca.sum2(a["alpha"] * dist) / ca.sum2(a["omega_bar"])
    bound = ca.sum2(b * (a["alpha"] / a["m"] * dist + a["omega_bar"] / a["m"] * spread))
    return SlidingOutput("potential", der, target, _col(lam, 1), _col(eta, 1), _col(eps, 1), bound)


def custom_output(model: SwarmModel, name: str, y, relative_degree: int, target, beta, lam, eta, eps) -> SlidingOutput:
    """A user-defined output: derivatives by AD, gain by :func:`cauchy_schwarz_bound`."""
    der = differentiate_output(model, y, relative_degree)
    k = der.value.numel()
    return SlidingOutput(name, der, ca.reshape(target, k, 1), _col(lam, k), _col(eta, k), _col(eps, k),
                         cauchy_schwarz_bound(model, der.D, beta))
