"""Assembly of the virtual-input vector ν = [ν_c; ν_T; ν_J] and of B = [B_c; B_T; B_J], (139)-(142).

:func:`build_virtual_controller` runs once per scenario (the setup step): it makes the symbolic
model, derives every output's drift and effectiveness rows by AD, and returns one
``casadi.Function`` ``(x, v, t, p) -> (B, nu, s, k)``.  Nothing symbolic is built per time step.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from workbench.config.scenario import Scenario
from workbench.config.settings import Switching
from workbench.control.sliding import SlidingOutput, centre_output, potential_output, temperature_output
from workbench.models.interaction import FAMILIES
from workbench.models.swarm import SwarmModel


def model_for(scenario: Scenario, interaction_input: bool = False) -> SwarmModel:
    """The symbolic swarm model of a scenario (dimension, M and interaction family)."""
    return SwarmModel(scenario.dimension, scenario.M, FAMILIES[scenario.interaction.family.value](), interaction_input)


def parameter_vector(model: SwarmModel, scenario: Scenario):
    """Numeric parameter column of ``model`` for ``scenario``."""
    return model.parameter_vector(scenario.agents.coefficient_dict(), scenario.interaction.parameters)


def thesis_outputs(model: SwarmModel, scenario: Scenario, t, T_des=None, J_des=None) -> tuple[SlidingOutput, ...]:
    """The centre, temperature and potential outputs of Section 3.2 with the scenario's targets.

    ``T_des`` and ``J_des`` may replace the scenario's targets by other expressions (e.g. parameter
    symbols, so that one compiled step serves every point of the feasibility map).
    """
    sl, tg, beta = scenario.sliding, scenario.targets, scenario.agents.beta
    centre_des = ca.vertcat(*[e.symbolic(t) for e in tg.centre])
    T_des = tg.temperature.symbolic(t) if T_des is None else T_des
    J_des = tg.potential.symbolic(t) if J_des is None else J_des
    return (
        centre_output(model, centre_des, beta, sl.lambda_c, sl.eta_c, sl.eps_c),
        temperature_output(model, T_des, beta, sl.eta_T, sl.eps_T),
        potential_output(model, J_des, beta, sl.lambda_J, sl.eta_J, sl.eps_J),
    )


@dataclass(frozen=True)
class VirtualController:
    """The stacked sliding-mode law of one scenario.

    Attributes
    ----------
    model : SwarmModel
    outputs : tuple of SlidingOutput
        In the order of the rows of B and ν.
    function : casadi.Function
        ``(x, v, t, p) -> (B, nu, s, k)`` with B of shape (Σk_j, nM); p is :attr:`parameters`.
    time : casadi.SX
    parameters : casadi.SX
        The model's parameters, then any extra parameters of the outputs (e.g. constant targets).
    """

    model: SwarmModel
    outputs: tuple[SlidingOutput, ...]
    function: ca.Function
    time: ca.SX
    parameters: ca.SX

    @property
    def n_virtual(self) -> int:
        return sum(o.dimension for o in self.outputs)


def build_virtual_controller(scenario: Scenario, model: SwarmModel | None = None,
                             outputs: tuple[SlidingOutput, ...] | None = None,
                             t: ca.SX | None = None, extra_parameters: ca.SX | None = None) -> VirtualController:
    """Build the virtual controller Function once for a scenario.

    ``outputs`` may replace the thesis's three outputs (e.g. to add a user-defined one made with
    :func:`workbench.control.sliding.custom_output`); ``t`` must then be their time symbol, and
    ``extra_parameters`` any further symbols their expressions use (appended to p).
    """
    model = model or model_for(scenario)
    t = ca.SX.sym("t") if t is None else t
    outputs = outputs or thesis_outputs(model, scenario, t)
    switching: Switching = scenario.sliding.switching
    s_parts, nu_parts = zip(*(o.surface_and_input(t, switching) for o in outputs))
    B = ca.vertcat(*[o.derivatives.B for o in outputs])
    params = model.parameters if extra_parameters is None else ca.vertcat(model.parameters, extra_parameters)
    inputs, names = [model.x, model.v, t, params], ["x", "v", "t", "p"]
    if model.interaction_input:  # u^in is an input (large swarms: computed outside the scalar graph)
        inputs, names = inputs + [model.u_in], names + ["u_in"]
    fn = ca.Function(
        "virtual_controller", inputs,
        [B, ca.vertcat(*nu_parts), ca.vertcat(*s_parts), ca.vertcat(*[o.gain for o in outputs])],
        names, ["B", "nu", "s", "k"],
    )
    return VirtualController(model, tuple(outputs), fn, t, params)
