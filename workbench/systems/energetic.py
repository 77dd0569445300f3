"""The energetic swarm of Chapter 3 as an engine :class:`~workbench.simulation.engine.System`.

State ``z = [vec(x); vec(v)]`` (positions then velocities, one column an agent, as (132));
dynamics (88) with u^ext held over the step and d(t), u^in evaluated inside the integrator;
allocation problem ``Bu = ν`` from the virtual controllers (139)-(142).

Constant targets T_des and J_des enter as *parameters* (p), not as constants baked into the
expressions: every point of the feasibility map then shares one step Function, and so one compiled
library.  The agent and interaction parameters, fixed for a scenario, are folded into the graphs
as constants (:func:`_fold_constants`): CasADi then drops the products and divisions by unit
masses and gains and computes the sums of weights once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from workbench.config.scenario import Scenario
from workbench.config.settings import Compile
from workbench.control.virtual import VirtualController, build_virtual_controller, model_for, parameter_vector, \
    thesis_outputs
from workbench.models.swarm import SwarmModel
from workbench.simulation.engine import AllocationProblem, Auxiliary, AuxiliaryFull, BoundSchedule, System
from workbench.simulation.separation import closest_pair_all_mx, closest_pair_neighbours, closest_pair_sx, \
    separation_function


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
    target_slots : dict
        Where constant targets sit in p (``"T_des"``, ``"J_des"`` -> index): one system then
        serves every (T_des, J_des) of the feasibility map.
    """

    system: System
    model: SwarmModel
    controller: VirtualController
    outputs: ca.Function
    z0: np.ndarray
    target_slots: dict = field(default_factory=dict)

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
    """The scenario's box of (146): ±u_max, or u_min ≤ u ≤ u_max per input (asymmetric, per
    agent); and ±u_max_transient before t_transient (Fig. 14)."""
    a = scenario.allocation
    N = scenario.dimension * scenario.M
    if not a.shaped:
        return BoundSchedule.symmetric(a.u_max, N, a.u_max_transient, a.transient_end)
    lo, hi = a.box(N)
    if a.u_max_transient is None:
        return BoundSchedule(lo, hi)
    tr = np.full(N, a.u_max_transient)
    return BoundSchedule(lo, hi, -tr, tr, a.transient_end)


#: from this many agents on, u^in is computed outside the scalar graph (MX), so that the graph
#: and its build time do not grow as M²
LARGE_SWARM = 40


def large(scenario: Scenario) -> bool:
    """Whether the scenario runs in the large-swarm form (MX interaction, O(1) graph size)."""
    return scenario.M >= LARGE_SWARM or scenario.interaction.cutoff is not None


def _thesis_controller(model: SwarmModel, scenario: Scenario, t):
    """The thesis's three outputs with constant targets as parameter symbols (appended to p).

    Returns ``(controller, p_value, target_slots, T_des, J_des)`` -- the targets as expressions
    of t and p, for the outputs Function.
    """
    tg = scenario.targets
    extra, values, targets = [], [], {}
    for name, expr in (("T_des", tg.temperature), ("J_des", tg.potential)):
        const = expr.constant_value()
        targets[name] = None if const is None else ca.SX.sym(name)
        if const is not None:
            extra.append(targets[name])
            values.append(const)
    outputs = thesis_outputs(model, scenario, t, targets["T_des"], targets["J_des"])
    controller = build_virtual_controller(scenario, model, outputs, t, ca.vertcat(*extra) if extra else None)
    base = parameter_vector(model, scenario)
    p_value = np.concatenate([base, np.asarray(values, float)])
    slots = {name: base.size + i for i, name in enumerate(n for n in ("T_des", "J_des") if targets[n] is not None)}
    T_des = targets["T_des"] if targets["T_des"] is not None else tg.temperature.symbolic(t)
    J_des = targets["J_des"] if targets["J_des"] is not None else tg.potential.symbolic(t)
    return controller, p_value, slots, T_des, J_des


def energetic_swarm(scenario: Scenario, controller: VirtualController | None = None,
                    compile: Compile | None = None) -> EnergeticSwarm:
    """Build the engine system of a scenario (once; do-mpc's setup step).

    ``controller`` may replace the thesis's three sliding-mode outputs (Section 3.2) by others
    (:func:`workbench.control.virtual.build_virtual_controller` with ``outputs=``).

    Small swarms are one scalar (SX) graph.  From :data:`LARGE_SWARM` agents on, or with an
    interaction cut-off, u^in (91) is a matrix (MX) expression -- all pairs, or neighbour lists
    refreshed between chunks (:class:`NeighbourLists`) -- and the controllers take it as an input.
    """
    if controller is None and large(scenario):
        return _large_swarm(scenario, scenario.simulation.compile if compile is None else compile)
    if controller is None:
        model = model_for(scenario)
        t = ca.SX.sym("t")
        controller, p_value, slots, T_des, J_des = _thesis_controller(model, scenario, t)
    else:
        model = controller.model
        t = controller.time
        p_value = parameter_vector(model, scenario)
        if controller.parameters.numel() != p_value.size:
            raise ValueError("a custom controller with extra parameters needs their values: build the system by hand")
        T_des, J_des = scenario.targets.temperature.symbolic(t), scenario.targets.potential.symbolic(t)
        slots = {}
    n, M = model.n, model.M
    p = controller.parameters
    z = ca.SX.sym("z", 2 * n * M)
    u = ca.SX.sym("u", n * M)
    x_of = ca.reshape(z[: n * M], n, M)
    v_of = ca.reshape(z[n * M :], n, M)
    d = _disturbance(scenario, t)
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
    (dynamics, virtual, outputs), p_value, slots = _fold_constants((dynamics, virtual, outputs), p_value, slots)
    separation = separation_function(ca.SX, 2 * n * M, p_value.size,
                                     [lambda zz, pp: closest_pair_sx(ca.reshape(zz[: n * M], n, M))])
    system = System(name=scenario.name, dynamics=dynamics, parameters=p_value,
                    allocation=AllocationProblem(virtual, scenario.weights()), separation=separation)
    ag = scenario.agents
    z0 = _initial_state(scenario)
    return EnergeticSwarm(system, model, controller, outputs, z0, slots)


def _fold_constants(functions, p_value: np.ndarray, slots: dict, cse: bool = True):
    """The scenario's agent and interaction parameters (88)-(94) as constants of the graphs; p keeps
    only the entries that change between runs of one system (the constant targets, ``slots``).

    CasADi folds the constants: terms such as ``h_i (u^in + u) / m_i`` with h = m = 1 lose their
    products and divisions, and sums such as Σ ω̄_i are computed once -- about a fifth fewer
    operations per step for thesis-3.4, and a faster compiled step.  A scenario with other
    parameter values builds (and compiles) its own step.  ``cse=False`` skips the common
    subexpressions (large swarms: at M = 1000 the controller has 94 000 operations without them and
    74 000 with, interpreted equally fast, but the search took 2 s)
    """
    keep = sorted(slots.values())
    p_run = ca.SX.sym("p", len(keep))
    full = ca.SX(ca.DM(p_value))
    for j, i in enumerate(keep):
        full[i] = p_run[j]
    folded = []
    for fn in functions:
        args = fn.sx_in()
        outs = fn(*args[:-1], full)
        outs = outs if isinstance(outs, (list, tuple)) else [outs]
        outs = ca.cse(list(outs)) if cse else list(outs)
        folded.append(ca.Function(fn.name(), [*args[:-1], p_run], outs, fn.name_in(), fn.name_out()))
    new_slots = {name: keep.index(i) for name, i in slots.items()}
    return tuple(folded), np.asarray(p_value, float)[keep], new_slots


# ----------------------------------------------------------------------------- large swarms
class NeighbourLists(Auxiliary):
    """Verlet neighbour lists for an interaction cut-off r_c (O(M) work per step).

    Each agent lists the agents within r_c + skin (at most ``capacity``, its closest; an agent with
    more within r_c itself is an error, never a silent truncation).  The lists stay exact while no
    agent has moved more than skin/2 since they were built (with full lists, the skin up to the
    first agent left out: :attr:`held_skin`); the engine refreshes them before every chunk and
    keeps a chunk's rows up to where they went stale (:meth:`tracker`).
    """

    def __init__(self, M: int, n: int, cutoff: float, skin: float, capacity: int, dt: float):
        self.M, self.n, self.cutoff, self.skin, self.K, self.dt = M, n, cutoff, skin, capacity, dt
        self.size = M * capacity
        #: the skin the lists of the last refresh hold for: ``skin``, or less where an agent's list
        #: is full (its closest K; :meth:`refresh`)
        self.held_skin = skin

    def _positions(self, z):
        return np.asarray(z[: self.n * self.M]).reshape(self.M, self.n)

    def _nearest(self, x):
        """``(distances, indices)`` of each agent's K + 2 nearest within r_c + skin, itself among
        them (missing ones come back as distance inf, index M): one query, on every core."""
        from scipy.spatial import cKDTree

        return cKDTree(x).query(x, k=self.K + 2, distance_upper_bound=self.cutoff + self.skin, workers=-1)

    def check_capacity(self, x, nearest=None) -> None:
        """InputError naming ``interaction.max_neighbours`` if an agent has more than ``capacity``
        others within the cut-off r_c itself at positions ``x`` (M × n): the lists would have to
        drop a pair that interacts.  Cheap enough to run on the initial state before anything is
        built; ``nearest`` is :meth:`_nearest` of ``x`` where the caller has it."""
        dist, _ = self._nearest(x) if nearest is None else nearest
        over = dist[:, self.K + 1] <= self.cutoff if dist.shape[0] else np.zeros(0, bool)  # K + 2 within r_c, itself one
        if over.any():
            from scipy.spatial import cKDTree

            i = int(np.argmax(over))
            within = len(cKDTree(x).query_ball_point(x[i], self.cutoff)) - 1  # not itself
            raise AuxiliaryFull("interaction.max_neighbours",
                             f"agent {i + 1} has {within} neighbours within the cut-off, more than "
                             f"{self.K}: raise it (or spread the agents out)")

    def refresh(self, z):
        x = self._positions(z)
        dist, near = nearest = self._nearest(x)
        self.check_capacity(x, nearest)
        # the K + 2 nearest within r_c + skin, itself among them (missing neighbours come back as
        # index M): without itself (or, were it missing, the farthest) the K + 1 closest others,
        # of which the closest K are kept -- every pair within r_c fits (check_capacity)
        me = np.arange(self.M)[:, None]
        near = np.where(near >= self.M, me, near)
        mine = near == me
        drop = np.where(mine.any(axis=1), np.argmax(mine, axis=1), self.K + 1)  # itself, or the farthest
        keep = np.ones_like(near, dtype=bool)
        keep[np.arange(self.M), drop] = False
        idx = near[keep].reshape(self.M, self.K + 1)[:, : self.K].astype(float)
        # an agent with more than K others within r_c + skin lists only its closest K: its own
        # skin is the distance to the first it left out, less r_c (check_capacity: above r_c)
        dropped = dist[:, self.K + 1]
        self.held_skin = float(min(self.skin, (dropped.min(initial=math.inf) - self.cutoff)))
        steps = int(0.5 * self.held_skin / max(self._fastest(z), 1e-9) / self.dt / 2)  # half the allowance: speeds change
        return idx.ravel(), max(1, steps)

    def tracker(self, z_start, steps_per_row):
        """Whether no agent can have moved skin/2 since ``z_start`` by the end of each row: the
        largest displacement at the row ends so far, plus the fastest speed so far (at a row's
        ends) times a row's time -- the motion within a row -- below skin/2.  Its ``another_row()``
        says whether one more row at that speed would likely still hold (else refresh first: a row
        costs more than a refresh), its ``first_held`` whether the first row did."""
        return _ListTracker(self, z_start, steps_per_row * self.dt)

    def _fastest(self, z) -> float:
        v = np.asarray(z[self.n * self.M :]).reshape(self.M, self.n)
        return float(np.linalg.norm(v, axis=1).max(initial=0.0))


class _ListTracker:
    """:meth:`NeighbourLists.tracker`: the running largest displacement and speed since a refresh."""

    def __init__(self, lists: NeighbourLists, z_start, span: float):
        self.lists, self.span, self.x0 = lists, span, lists._positions(z_start)
        self.half_skin = 0.5 * lists.held_skin  # of the refresh at z_start
        self.moved, self.speed = 0.0, lists._fastest(z_start)
        self.rows, self.first_held = 0, True

    def __call__(self, z) -> bool:
        moved = np.linalg.norm(self.lists._positions(z) - self.x0, axis=1)
        self.moved = max(self.moved, float(moved.max(initial=0.0)))
        self.speed = max(self.speed, self.lists._fastest(z))
        held = self.moved + self.speed * self.span < self.half_skin
        self.first_held = self.first_held and (held or self.rows > 0)
        self.rows += 1
        return held

    def another_row(self) -> bool:
        return self.moved + 2 * self.speed * self.span < self.half_skin


def _large_swarm(scenario: Scenario, compile: Compile) -> EnergeticSwarm:
    """The large-swarm form: u^in (91) and the closest pair over neighbour lists (or all pairs) as
    one pair kernel (:func:`_kernels`), the acceleration (88) as MX operations on whole matrices
    with the agents' coefficients as numbers (``SwarmModel.acceleration_of``: the same operations
    an entry as the scalar graph with them folded in, four matrix operations instead of 14 000
    scalar ones at M = 1000), the controller (139)-(142) a scalar (SX) graph with the scenario's
    constants folded in (:func:`_fold_constants`; p keeps the constant targets, then the neighbour
    lists).  The controller's graph grows with M and stays interpreted: compiling it would take the
    C compiler many minutes."""
    inter = scenario.interaction
    n, M = scenario.dimension, scenario.M
    aux = None
    if inter.cutoff is not None:
        skin = inter.skin if inter.skin is not None else 0.3 * inter.cutoff
        aux = NeighbourLists(M, n, inter.cutoff, skin, inter.max_neighbours, scenario.simulation.dt)
        # too many neighbours at t = 0: refused before anything is built
        aux.check_capacity(_initial_state(scenario)[: n * M].reshape(M, n))
    model = model_for(scenario, interaction_input=True)
    t = ca.SX.sym("t")
    tg = scenario.targets
    controller, p_model, slots, T_des, J_des = _thesis_controller(model, scenario, t)
    n_int = len(model.interaction.parameter_names)
    k_int = len(parameter_vector(model, scenario)) - n_int  # interaction parameters follow the agents'
    # scalar (SX) pieces, p last (the controller's parameters: the model's, then the targets)
    pc = controller.parameters
    xs, vs, uis = model.x, model.v, model.u_in
    d_sx = _disturbance(scenario, t)
    disturbance = ca.Function("disturbance", [t], [d_sx])
    numbers = ca.DM(p_model[: k_int + n_int])  # the agents' coefficients, for (88) on whole matrices
    agent = {k: ca.evalf(ca.substitute(row, model.parameters, numbers)) for k, row in model.agent.items()}
    ctrl_fn = ca.Function("virtual_controller", [xs, vs, t, uis, pc], list(controller.function(xs, vs, t, pc, uis)[:2]))
    zs = ca.SX.sym("z", 2 * n * M)
    sub = lambda e: ca.substitute(e, ca.vertcat(ca.vec(model.x), ca.vec(model.v)), zs)  # noqa: E731
    out_fn = ca.Function(
        "outputs", [zs, t, pc],
        [sub(model.centre), ca.vertcat(*[e.symbolic(t) for e in tg.centre]), sub(model.temperature), T_des,
         sub(model.potential), J_des, sub(model.size)],
        ["z", "t", "p"], ["centre", "centre_des", "T", "T_des", "J", "J_des", "rho"],
    )
    interaction_values = ca.DM(p_model[k_int : k_int + n_int])
    (ctrl_fn, out_fn), p_run, slots = _fold_constants((ctrl_fn, out_fn), p_model, slots, cse=False)
    pairs, units = _kernels(scenario, model, aux, compile)
    # matrix (MX) assembly: p = [targets; neighbour lists].  Inlined where called (always_inline),
    # so that the step's graph holds ONE call of the pair kernel at the step's starting state for
    # the controller, RK4's first stage and the closest pair (StepBuilder.fused: common subexpressions)
    inline = {"always_inline": True}
    n_p = p_run.size + (aux.size if aux else 0)
    z, u, tm, p = ca.MX.sym("z", 2 * n * M), ca.MX.sym("u", n * M), ca.MX.sym("t"), ca.MX.sym("p", n_p)
    x_m, v_m = ca.reshape(z[: n * M], n, M), ca.reshape(z[n * M :], n, M)
    lists = p[p_run.size :] if aux else ca.MX(0, 1)
    u_in = pairs(x_m, interaction_values, lists)[0]
    p_ctrl = p[: p_run.size]
    acc = model.acceleration_of(v_m, ca.reshape(u, n, M), disturbance(tm), u_in, agent)  # (88), MX
    dynamics = ca.Function("swarm_dynamics", [z, u, tm, p], [ca.vertcat(z[n * M :], ca.vec(acc))],
                           ["z", "u", "t", "p"], ["zdot"], inline)
    B, nu = ctrl_fn(x_m, v_m, tm, u_in, p_ctrl)
    virtual = ca.Function("virtual", [z, tm, p], [B, nu], ["z", "t", "p"], ["B", "nu"], inline)
    ps = ca.SX.sym("p", n_p)
    zo = ca.SX.sym("z", 2 * n * M)
    out_fn = ca.Function("outputs", [zo, t, ps], out_fn(zo, t, ps[: p_run.size]), out_fn.name_in(), out_fn.name_out())
    p_value = np.concatenate([p_run, np.zeros(aux.size if aux else 0)])
    separation = separation_function(ca.MX, 2 * n * M, n_p, [lambda zz, pp: ca.vertsplit(
        pairs(ca.reshape(zz[: n * M], n, M), interaction_values, pp[p_run.size :] if aux else ca.MX(0, 1))[1])],
        inline=True)
    system = System(name=scenario.name, dynamics=dynamics, parameters=p_value,
                    allocation=AllocationProblem(virtual, scenario.weights()), auxiliary=aux, separation=separation,
                    units=units)
    return EnergeticSwarm(system, model, controller, out_fn, _initial_state(scenario), slots)


def _kernels(scenario: Scenario, model: SwarmModel, aux: "NeighbourLists | None", compile: Compile) -> tuple:
    """The O(M·K) (neighbour lists) or O(M²) (all pairs) part of a large swarm's step, one
    Function ``(x, interaction parameters, lists) -> (u^in (91) (n, M), closest pair [d_min; i; j])``
    (:mod:`~workbench.simulation.separation`), with the C units it needs linked in (its own, compiled).  Compiled, it is the C kernel of
    :mod:`workbench.codegen.pairs` (C of a size independent of M: well under a second cold, then
    cached): with ``compile = JIT``, and with ``AUTO`` when the run is long enough
    (:func:`~workbench.simulation.jit_policy.for_kernels`: steps × agents), else where the cache
    holds it.  Interpreted (``NONE``, no compiler), it is the same two quantities as MX
    expressions (:func:`~workbench.models.interaction.internal_inputs_neighbours`,
    :func:`~workbench.simulation.separation.closest_pair_neighbours`, or their all-pairs forms)."""
    from workbench.codegen import pairs
    from workbench.models.interaction import internal_inputs_all_pairs, internal_inputs_neighbours, pair_law
    from workbench.simulation.jit_policy import for_kernels

    n, M = scenario.dimension, scenario.M
    n_int = len(model.interaction.parameter_names)
    compile = for_kernels(compile, scenario.simulation.n_steps, M)
    if compile is not Compile.NONE:
        cutoff = aux.cutoff if aux is not None else math.inf
        compiled = pairs.kernel(pair_law(model.interaction, n_int, cutoff), n, M, aux.K if aux is not None else 0,
                                cached_only=compile is Compile.AUTO)
        if compiled is not None:
            return compiled[0], (compiled[1],)
    xk, pk = ca.MX.sym("x", n, M), ca.MX.sym("p_int", n_int)
    nk = ca.MX.sym("neighbours", aux.size if aux else 0)
    params_k = [pk[i] for i in range(n_int)]
    if aux is not None:
        u_in = internal_inputs_neighbours(xk, model.interaction, params_k, nk, aux.cutoff)
        closest = closest_pair_neighbours(xk, nk)  # O(M·K), exact below the cut-off (simulation/separation.py)
    else:
        u_in = internal_inputs_all_pairs(xk, model.interaction, params_k)
        closest = closest_pair_all_mx(xk)
    return ca.Function("pairs", [xk, pk, nk], [u_in, ca.vertcat(*closest)], ["x", "p_int", "neighbours"],
                       ["u_in", "closest"]), ()


def _disturbance(scenario: Scenario, t) -> ca.SX:
    """d(t) of every agent (n × M) as SX of ``t``: each distinct expression text built once (at
    M = 10 000 the same ``2.0*sin(t)`` parsed 20 000 times took 10 s)."""
    built: dict[str, ca.SX] = {}

    def one(e):
        if e.text not in built:
            built[e.text] = e.symbolic(t)
        return built[e.text]

    return ca.horzcat(*[ca.vertcat(*[one(e) for e in row]) for row in scenario.agents.disturbance])


def _initial_state(scenario: Scenario) -> np.ndarray:
    """z0 = [x0; v0] of the swarm (88), agent-major."""
    ag = scenario.agents
    return np.concatenate([np.asarray(ag.x0, float).ravel(), np.asarray(ag.v0, float).ravel()])
