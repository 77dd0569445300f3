"""The energetic swarm of Chapter 3 as an engine :class:`~workbench.simulation.engine.System`.

State ``z = [vec(x); vec(v)]`` (positions then velocities, one column an agent, as (132));
dynamics (88) with u^ext held over the step and d(t), u^in evaluated inside the integrator;
allocation problem ``Bu = ν`` from the virtual controllers (139)-(142).

Constant targets T_des and J_des enter as *parameters* (appended to p), not as constants baked
into the expressions: every point of the feasibility map then shares one step Function, and so
one compiled library.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.config.scenario import Scenario
from workbench.control.virtual import VirtualController, build_virtual_controller, model_for, parameter_vector, \
    thesis_outputs
from workbench.models.swarm import SwarmModel
from workbench.simulation.engine import AllocationProblem, BoundSchedule, System


@dataclass(frozen=True)
class EnergeticSwarm:
    """A scenario's swarm, ready for the engine.

    Attributes
    ----------
    system : System
    model : SwarmModel
    controller : VirtualController
    outputs : casadi.Function
        ``(z, t, p) -> (centre, centre_des, T, T_des, J, J_des, rho)``, (95)-(101) and the targets.
    z0 : ndarray
        Initial state (Table 11 for thesis-3.4).
    """

    system: System
    model: SwarmModel
    controller: VirtualController
    outputs: ca.Function
    z0: np.ndarray

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def M(self) -> int:
        return self.model.M

    def positions(self, z: np.ndarray) -> np.ndarray:
        """Positions (…, M, n) of states (…, 2nM)."""
        z = np.asarray(z)
        return z[..., : self.n * self.M].reshape(*z.shape[:-1], self.M, self.n)

    def velocities(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z)
        return z[..., self.n * self.M :].reshape(*z.shape[:-1], self.M, self.n)


def bound_schedule(scenario: Scenario) -> BoundSchedule:
    """The scenario's bounds ±u_max (and ±u_max_transient before t_transient, Fig. 14)."""
    a = scenario.allocation
    N = scenario.dimension * scenario.M
    return BoundSchedule.symmetric(a.u_max, N, a.u_max_transient, a.transient_end)


def energetic_swarm(scenario: Scenario, controller: VirtualController | None = None) -> EnergeticSwarm:
    """Build the engine system of a scenario (once; do-mpc's setup step).

    ``controller`` may replace the thesis's three sliding-mode outputs (Section 3.2) by others
    (:func:`workbench.control.virtual.build_virtual_controller` with ``outputs=``).
    """
    if controller is None:
        model = model_for(scenario)
        t = ca.SX.sym("t")
        tg = scenario.targets
        extra, values = [], []
        targets = {}
        for name, expr in (("T_des", tg.temperature), ("J_des", tg.potential)):
            const = expr.constant_value()
            if const is None:
                targets[name] = None
            else:
                sym = ca.SX.sym(name)
                targets[name] = sym
                extra.append(sym)
                values.append(const)
        outputs = thesis_outputs(model, scenario, t, targets["T_des"], targets["J_des"])
        controller = build_virtual_controller(scenario, model, outputs, t,
                                              ca.vertcat(*extra) if extra else None)
        p_value = np.concatenate([parameter_vector(model, scenario), np.asarray(values, float)])
        T_des = targets["T_des"] if targets["T_des"] is not None else tg.temperature.symbolic(t)
        J_des = targets["J_des"] if targets["J_des"] is not None else tg.potential.symbolic(t)
    else:
        model = controller.model
        t = controller.time
        p_value = parameter_vector(model, scenario)
        if controller.parameters.numel() != p_value.size:
            raise ValueError("a custom controller with extra parameters needs their values: build the system by hand")
        T_des, J_des = scenario.targets.temperature.symbolic(t), scenario.targets.potential.symbolic(t)
    n, M = model.n, model.M
    p = controller.parameters
    z = ca.SX.sym("z", 2 * n * M)
    u = ca.SX.sym("u", n * M)
    x_of = ca.reshape(z[: n * M], n, M)
    v_of = ca.reshape(z[n * M :], n, M)
    d = ca.horzcat(*[ca.vertcat(*[e.symbolic(t) for e in row]) for row in scenario.agents.disturbance])
    acc = ca.substitute(model.acceleration(), ca.vertcat(ca.vec(model.x), ca.vec(model.v), ca.vec(model.u),
                                                         ca.vec(model.d)),
                        ca.vertcat(z, u, ca.vec(d)))
    dynamics = ca.Function("swarm_dynamics", [z, u, t, p], [ca.vertcat(z[n * M :], ca.vec(acc))],
                           ["z", "u", "t", "p"], ["zdot"])
    B, nu = controller.function(x_of, v_of, t, p)[:2]
    virtual = ca.Function("virtual", [z, t, p], [B, nu], ["z", "t", "p"], ["B", "nu"])
    sub = lambda e: ca.substitute(e, ca.vertcat(ca.vec(model.x), ca.vec(model.v)), z)  # noqa: E731
    tg = scenario.targets
    outputs = ca.Function(
        "outputs", [z, t, p],
        [sub(model.centre), ca.vertcat(*[e.symbolic(t) for e in tg.centre]), sub(model.temperature), T_des,
         sub(model.potential), J_des, sub(model.size)],
        ["z", "t", "p"], ["centre", "centre_des", "T", "T_des", "J", "J_des", "rho"],
    )
    system = System(name=scenario.name, dynamics=dynamics, parameters=p_value,
                    allocation=AllocationProblem(virtual, scenario.weight_matrix()))
    ag = scenario.agents
    z0 = np.concatenate([np.asarray(ag.x0, float).ravel(), np.asarray(ag.v0, float).ravel()])
    return EnergeticSwarm(system, model, controller, outputs, z0)
