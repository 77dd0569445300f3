"""Energetic swarm of point masses, eq. (88), and its macroscopic outputs (95)-(101).

Every quantity is a symbolic CasADi expression of

- positions ``x`` and velocities ``v`` (n × M: one column an agent),
- external inputs ``u`` = u^ext (n × M) and disturbances ``d`` (n × M),
- the agent parameters ``m, h, b, ω̄, ω̃, α`` (each a length-M symbol, so heterogeneous swarms
  need nothing special) and the interaction family's parameters.

No number is baked in: :attr:`SwarmModel.parameters` lists the symbols, in the order of
:meth:`SwarmModel.parameter_vector`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca

from workbench.models.interaction import InteractionFamily, internal_inputs

AGENT_PARAMETERS = ("m", "h", "b", "omega_bar", "omega_tilde", "alpha")


@dataclass(frozen=True)
class SwarmModel:
    """Symbolic energetic-swarm model with ``M`` agents in ``n`` dimensions.

    Parameters
    ----------
    n : int
        Space dimension.
    M : int
        Number of agents.
    interaction : InteractionFamily
        The g_a, g_r family of (92).
    interaction_input : bool
        If True, u^in is the free symbol :attr:`u_in` (n × M) instead of the pairwise sum (91):
        the controllers' drift terms then take u^in as an input, and a large swarm computes it
        once per evaluation outside the scalar graph (neighbour lists, MX), so that the graph does
        not grow as M².
    """

    n: int
    M: int
    interaction: InteractionFamily
    interaction_input: bool = False
    x: ca.SX = field(init=False, repr=False)
    v: ca.SX = field(init=False, repr=False)
    u: ca.SX = field(init=False, repr=False)
    d: ca.SX = field(init=False, repr=False)
    u_in: ca.SX = field(init=False, repr=False)
    agent: dict = field(init=False, repr=False)
    interaction_params: tuple = field(init=False, repr=False)

    def __post_init__(self):
        if self.n < 1 or self.M < 2:
            raise ValueError("a swarm needs n >= 1 and M >= 2")
        set_ = lambda k, val: object.__setattr__(self, k, val)  # noqa: E731 - frozen dataclass
        set_("x", ca.SX.sym("x", self.n, self.M))
        set_("v", ca.SX.sym("v", self.n, self.M))
        set_("u", ca.SX.sym("u", self.n, self.M))
        set_("d", ca.SX.sym("d", self.n, self.M))
        set_("u_in", ca.SX.sym("u_in", self.n, self.M))
        set_("agent", {k: ca.SX.sym(k, 1, self.M) for k in AGENT_PARAMETERS})
        set_("interaction_params", tuple(ca.SX.sym(k) for k in self.interaction.parameter_names))

    # ----------------------------------------------------------------- parameters
    @property
    def parameters(self) -> ca.SX:
        """All parameter symbols as one column: agent parameters then interaction parameters."""
        return ca.vertcat(*[ca.vec(self.agent[k]) for k in AGENT_PARAMETERS], *self.interaction_params)

    def parameter_vector(self, agent_values: dict, interaction_values: dict):
        """Numeric parameter column matching :attr:`parameters`."""
        import numpy as np

        parts = [np.broadcast_to(np.asarray(agent_values[k], float), (self.M,)) for k in AGENT_PARAMETERS]
        parts.append(np.array([interaction_values[k] for k in self.interaction.parameter_names], float))
        return np.concatenate(parts)

    # ----------------------------------------------------------------- dynamics (88)-(91)
    @property
    def internal_input(self) -> ca.SX:
        """u^in (91) with ERRATA 2, shape (n, M) (the symbol :attr:`u_in` with ``interaction_input``)."""
        if self.interaction_input:
            return self.u_in
        return internal_inputs(self.x, self.interaction, self.interaction_params)

    def acceleration(self, u_in=None) -> ca.SX:
        """``v̇_i = (h_i (u^in_i + u^ext_i) - b_i v_i + d_i) / m_i``, eqs. (88) and (90)."""
        u_in = self.internal_input if u_in is None else u_in
        return self.acceleration_of(self.v, self.u, self.d, u_in, self.agent)

    def acceleration_of(self, v, u, d, u_in, agent: dict):
        """(88) and (90) of any expressions (SX or MX, n × M) and agent coefficients ``agent``
        (rows 1 × M by name: symbols, or numbers -- a large swarm's MX step, elementwise
        operations on whole matrices instead of a scalar graph of 7 operations an entry)."""
        rep = lambda row: ca.repmat(row, self.n, 1)  # noqa: E731
        return (rep(agent["h"]) * (u_in + u) - rep(agent["b"]) * v + d) / rep(agent["m"])

    # ----------------------------------------------------------------- outputs (95)-(101)
    @property
    def centre(self) -> ca.SX:
        """Weighted swarm centre x̄ (95), shape (n, 1)."""
        w = self.agent["omega_bar"]
        return ca.mtimes(self.x, w.T) / ca.sum2(w)

    @property
    def centre_velocity(self) -> ca.SX:
        """Weighted centre velocity v̄ (96), shape (n, 1)."""
        w = self.agent["omega_bar"]
        return ca.mtimes(self.v, w.T) / ca.sum2(w)

    @property
    def kinetic_energy(self) -> ca.SX:
        """Weighted kinetic energy E_k (98)."""
        return 0.5 * ca.sum2(self.agent["omega_tilde"] * ca.sum1(self.v**2))

    @property
    def bulk_kinetic_energy(self) -> ca.SX:
        """Weighted bulk kinetic energy E_b (99)."""
        return 0.5 * ca.sum2(self.agent["omega_tilde"]) * ca.sumsqr(self.centre_velocity)

    @property
    def temperature(self) -> ca.SX:
        """Swarm temperature T = (E_k - E_b)/M (97)."""
        return (self.kinetic_energy - self.bulk_kinetic_energy) / self.M

    @property
    def potential(self) -> ca.SX:
        """Swarm potential J = ½ Σ α_i ‖x_i - x̄‖² (101)."""
        dev = self.x - ca.repmat(self.centre, 1, self.M)
        return 0.5 * ca.sum2(self.agent["alpha"] * ca.sum1(dev**2))

    @property
    def size(self) -> ca.SX:
        """Swarm size ρ = max_i ‖x_i - x̄‖ (100)."""
        dev = self.x - ca.repmat(self.centre, 1, self.M)
        return ca.mmax(ca.sqrt(ca.sum1(dev**2)))

    # ----------------------------------------------------------------- Functions
    def function(self, name: str, expr) -> ca.Function:
        """A ``casadi.Function`` ``(x, v, p) -> expr``."""
        return ca.Function(name, [self.x, self.v, self.parameters], [expr], ["x", "v", "p"], [name])

    def output_functions(self) -> dict[str, ca.Function]:
        """Centre, centre velocity, temperature, potential and size as Functions of (x, v, p)."""
        return {
            name: self.function(name, getattr(self, name))
            for name in ("centre", "centre_velocity", "temperature", "potential", "size")
        }

    def dynamics_function(self) -> ca.Function:
        """``(x, v, u, d, p) -> (ẋ, v̇)`` of (88)."""
        return ca.Function(
            "swarm_dynamics",
            [self.x, self.v, self.u, self.d, self.parameters],
            [self.v, self.acceleration()],
            ["x", "v", "u", "d", "p"],
            ["xdot", "vdot"],
        )
