"""A classic scenario as an engine :class:`~workbench.simulation.engine.System` (u of size 0, every
number in p), with the Function of its measurements, each output named (:data:`OUTPUTS`)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.control.formation import formation_input, sliding_surface
from workbench.models import classic as C
from workbench.simulation.engine import System
from workbench.simulation.separation import closest_pair_sx, separation_function
from workbench.systems.classic.settings import ClassicKind, ClassicScenario

#: the outputs of :attr:`ClassicSystem.outputs` per kind: ``centre`` x̄ (n) and ``e`` ‖x_i - x̄‖ (M)
#: for all; the foraging centre's velocity (36) (n); the formation's ``s_max`` max_j |s_ij|,
#: ``grad_J_dot`` ‖d/dt ∇_{x_i} J‖, ``f_u`` ‖f^u_i‖ (24) and ``s_norm`` ‖s_i‖ (27), M each
OUTPUTS = {ClassicKind.AGGREGATION: ("centre", "e"), ClassicKind.FORAGING: ("centre", "e", "centre_velocity"),
           ClassicKind.FORMATION: ("centre", "e", "s_max", "grad_J_dot", "f_u", "s_norm")}


@dataclass(frozen=True)
class ClassicSystem:
    """A classic scenario as an engine System, with ``outputs(z, t, p)``: the measurements of
    :data:`OUTPUTS` for its kind, by name (``outputs.name_out()``)."""

    system: System
    outputs: ca.Function
    z0: np.ndarray
    n: int
    M: int
    order: int


def _outputs(kind: ClassicKind, z, t, p, values) -> ca.Function:
    return ca.Function("outputs", [z, t, p], list(values), ["z", "t", "p"], list(OUTPUTS[kind]))


def _spread(x):
    """x̄ and ‖x_i - x̄‖ of positions ``x`` (n × M)."""
    xb = C.centre(x)
    return xb, ca.sqrt(ca.sum1((x - xb) ** 2)).T


def build(sc: ClassicScenario) -> ClassicSystem:
    """The engine System of a scenario (u of size 0; all numbers in p)."""
    n, M = sc.dimension, sc.M
    u = ca.SX.sym("u", 0)
    t = ca.SX.sym("t")
    if sc.kind is ClassicKind.FORMATION:
        return _formation_system(sc, u, t)
    fam = sc.interaction.model()
    names = fam.parameter_names
    fp = ca.SX.sym("g", len(names))
    p_vals = [sc.interaction.parameters[k] for k in names]
    z = ca.SX.sym("z", n * M)
    x = ca.reshape(z, n, M)
    extra = []
    if sc.kind is ClassicKind.AGGREGATION:
        xdot = C.aggregation_velocity(x, fam, [fp[i] for i in range(len(names))])
        p = fp
    else:
        prof, prof_vals = sc.profile.model(n)
        pp = ca.SX.sym("sigma", len(prof_vals))
        xdot = C.foraging_velocity(x, prof, pp, fam, [fp[i] for i in range(len(names))])
        extra = [-ca.sum2(C.profile_gradients(x, prof, pp)) / M]  # (36)
        p = ca.vertcat(fp, pp)
        p_vals = p_vals + list(prof_vals)
    dyn = ca.Function("classic_dynamics", [z, u, t, p], [ca.vec(xdot)], ["z", "u", "t", "p"], ["zdot"])
    outputs = _outputs(sc.kind, z, t, p, (*_spread(x), *extra))
    system = System(sc.name, dyn, np.asarray(p_vals, float), separation=_separation(z, p, n, M))
    return ClassicSystem(system, outputs, np.asarray(sc.x0, float).ravel(), n, M, 1)


def _formation_system(sc: ClassicScenario, u, t) -> ClassicSystem:
    f = sc.formation
    n, M = sc.dimension, sc.M
    pot = C.FormationPotential(M)
    npairs = len(pot.pairs)
    pj = ca.SX.sym("J", 2 + npairs)
    k, eps, damp = ca.SX.sym("k"), ca.SX.sym("eps"), ca.SX.sym("damping")
    m = ca.SX.sym("m", M)
    p = ca.vertcat(pj, k, eps, damp, m)
    p_vals = [f.a, f.b, *f.widths(), f.k, f.eps, f.damping, *f.mass]
    z = ca.SX.sym("z", 2 * n * M)
    x = ca.reshape(z[: n * M], n, M)
    v = ca.reshape(z[n * M :], n, M)
    grad = C.formation_gradients(x, pot, pj)
    s = sliding_surface(v, grad)
    fk = damp * v  # known part of f_i (24)
    fu = ca.horzcat(*[ca.vertcat(*[e.symbolic(t) for e in row]) for row in f.disturbance])  # unknown part
    uin = formation_input(s, k, fk, f.switching, eps)  # (30)
    acc = (uin - fk - fu) / ca.repmat(m.T, n, 1)  # (23) with M_i = m_i I
    dyn = ca.Function("formation_dynamics", [z, u, t, p], [ca.vertcat(ca.vec(v), ca.vec(acc))],
                      ["z", "u", "t", "p"], ["zdot"])
    s_max = ca.vertcat(*[ca.mmax(ca.fabs(s[:, i])) for i in range(M)])
    grad_dot = ca.reshape(ca.mtimes(ca.jacobian(ca.vec(grad), z[: n * M]), ca.vec(v)), n, M)
    outputs = _outputs(sc.kind, z, t, p, (*_spread(x), s_max, ca.sqrt(ca.sum1(grad_dot**2)).T,
                                          ca.sqrt(ca.sum1(fu**2)).T, ca.sqrt(ca.sum1(s**2)).T))
    z0 = np.concatenate([np.asarray(sc.x0, float).ravel(), np.asarray(sc.v0, float).ravel()])
    return ClassicSystem(System(sc.name, dyn, np.asarray(p_vals, float), separation=_separation(z, p, n, M)),
                         outputs, z0, n, M, 2)


def _separation(z, p, n: int, M: int):
    """The closest approach of the agents (positions: the first n·M states) for the step's log."""
    return separation_function(ca.SX, z.numel(), p.numel(), [lambda zz, pp: closest_pair_sx(ca.reshape(zz[: n * M], n, M))])


def profile_values(settings: ClassicScenario, points: np.ndarray) -> np.ndarray:
    """σ̄ at ``points`` (P × n) for a foraging scenario's profile (for contour plots)."""
    prof, vals = settings.profile.model(settings.dimension)
    y = ca.SX.sym("y", settings.dimension)
    pp = ca.SX.sym("sigma", len(vals))
    fn = ca.Function("sigma", [y, pp], [prof.value(y, pp)]).map(len(points))
    return np.asarray(fn(np.asarray(points, float).T, np.asarray(vals, float))).ravel()
