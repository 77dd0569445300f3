"""The tables of an energetic-swarm scenario (Chapter 3), each a frozen settings dataclass whose
fields declare their settings (:mod:`workbench.config.schema`), and the loader of each table.

``[interaction]`` (:class:`InteractionSettings`), ``[agents]`` (:class:`AgentSettings`),
``[targets]``, ``[sliding]``, ``[allocation]``, ``[simulation]`` (every kind's) and ``[safety]``;
the scenario that holds them is :class:`workbench.config.scenario.Scenario`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from workbench.config import validate as V
from workbench.config.expressions import TimeExpression
from workbench.config.limits import MAX_INPUT_BOUND
from workbench.config.schema import Setting, Table, choice, matrix, number, setting, vector
from workbench.config.settings import AllocationMethod, AllocationStrategy, Compile, Integrator, InteractionKind, \
    QPSolver, Switching
from workbench.errors import InputError

#: ``minimum=0, strict=True``: a value > 0
POSITIVE = dict(minimum=0, strict=True)
_POSITIVE = number(**POSITIVE)


# --------------------------------------------------------------------------- [interaction]
def _skin(value, key, got):
    skin = V.number(value, key, **POSITIVE)
    if got["cutoff"] is None:
        raise InputError(key, "needs interaction.cutoff")
    return skin


def _neighbour_cap(cap, key, got):
    if isinstance(cap, bool) or not isinstance(cap, int) or cap < 1:
        raise InputError(key, f"must be a whole number >= 1, got {cap!r}")
    return cap


@dataclass(frozen=True)
class InteractionSettings:
    """The g_a, g_r family of (92) and its parameters (Section 3.4: A = B = 0.2).

    ``cutoff`` (optional): pairs farther apart than this do not interact; the swarm is then
    simulated with neighbour lists (O(M) work per step), refreshed with a Verlet ``skin``, each
    agent holding at most ``max_neighbours``.  ``values``: the family's parameters
    (:data:`INTERACTION_PARAMETERS`) as (name, value) pairs.
    """

    family: InteractionKind = setting(InteractionKind.INVERSE_POWER, check=choice(InteractionKind),
                                      doc="the g_a, g_r family of (92)")
    values: tuple[tuple[str, float], ...] = dataclasses.field(kw_only=True)
    cutoff: float | None = setting(None, check=_POSITIVE, unit="m", doc="no interaction beyond (neighbour lists)")
    skin: float | None = setting(None, check=_skin, unit="m", doc="Verlet skin of the neighbour lists")
    max_neighbours: int = setting(64, check=_neighbour_cap, doc="the capacity of each agent's neighbour list")

    @property
    def parameters(self) -> dict[str, float]:
        return dict(self.values)


#: the parameters of each interaction family, each > 0 and required
INTERACTION_PARAMETERS = {
    InteractionKind.INVERSE_POWER: (Setting("A", check=_POSITIVE, doc="attraction (93)"),
                                    Setting("B", check=_POSITIVE, doc="repulsion (94)")),
    InteractionKind.GAUSSIAN: (Setting("a", check=_POSITIVE), Setting("b", check=_POSITIVE),
                               Setting("c", check=_POSITIVE, unit="m²")),
}
INTERACTION = Table.of("interaction", InteractionSettings)


def interaction_settings(r: dict) -> InteractionSettings:
    """The ``[interaction]`` table: its family first (the family decides its parameters)."""
    family = INTERACTION.value(r, "family")
    params = INTERACTION_PARAMETERS[family]
    table = INTERACTION.with_settings(*params, after="family")
    v = table.read(r)
    return table.make(InteractionSettings, v, values=tuple((s.key, v[s.key]) for s in params))


# --------------------------------------------------------------------------- [agents]
def draw_points(spec, key: str, n: int, M: int, rng) -> list[list[float]]:
    """M points in R^n drawn with ``rng`` from ``{box = [[lo, hi], ...]}`` (uniform) or ``{disc =
    {centre, radius}}`` (uniform in the n-ball): the ``agents.x0``/``v0`` of a scenario with
    ``agents.count`` (``key`` names the setting in errors)."""
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in ("box", "disc"):
        raise InputError(key, "with agents.count, expected {box = [[lo, hi], ...]} or {disc = {centre = [...], radius = r}}")
    kind, value = next(iter(spec.items()))
    if kind == "box":
        box = V.matrix(value, f"{key}.box", n, 2)
        lo, hi = np.array(box).T
        if np.any(hi < lo):
            raise InputError(f"{key}.box", "every [lo, hi] needs lo <= hi")
        return (lo + (hi - lo) * rng.random((M, n))).tolist()
    disc = dataclasses.replace(DISC, name=f"{key}.disc")
    value = V.table(value, disc.name)
    disc.check_keys(value)
    centre = np.array(disc.value(value, "centre", {"n": n}))
    radius = V.number(value.get("radius"), disc.dotted("radius"), **POSITIVE)  # missing: "expected a number, got None"
    direction = rng.normal(size=(M, n))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return (centre + radius * direction * rng.random((M, 1)) ** (1.0 / n)).tolist()


#: ``{disc = {centre, radius}}`` of :func:`draw_points`
DISC = Table("disc", (Setting("centre", 0.0, check=vector("n"), unit="m"), Setting("radius", unit="m")))


def disturbance_table(dist, key: str, M: int, n: int,
                      horizon: np.ndarray | None = None) -> tuple[tuple[TimeExpression, ...], ...]:
    """Per-agent, per-axis expressions of t: ``n`` expressions (the same for every agent) or M lists
    of n.  With ``horizon`` (times), each distinct expression must be finite there."""
    if isinstance(dist, list) and dist and not isinstance(dist[0], list):
        dist = [dist] * M
    if not isinstance(dist, list) or len(dist) != M or any(not isinstance(row, list) or len(row) != n for row in dist):
        raise InputError(key, f"expected {n} expressions (one per axis), or {M} such lists")
    table = tuple(tuple(TimeExpression.of(e, f"{key}[{i + 1}][{j + 1}]") for j, e in enumerate(row))
                  for i, row in enumerate(dist))
    if horizon is not None:
        checked = set()
        for row in table:
            for e in row:
                if e.text not in checked:  # a broadcast disturbance is checked once
                    e.check_finite(t=horizon)
                    checked.add(e.text)
    return table


def _disturbance(value, key, got):
    return disturbance_table(value, key, got["M"], got["n"], horizon(got["sim"]))


@dataclass(frozen=True)
class AgentSettings:
    """Per-agent initial states and coefficients of (88)-(101) (Table 11)."""

    x0: tuple[tuple[float, ...], ...] = setting(check=matrix("M", "n"), unit="m")
    v0: tuple[tuple[float, ...], ...] = setting(check=matrix("M", "n"), unit="m/s")
    m: tuple[float, ...] = setting(check=vector("M", **POSITIVE), unit="kg")
    h: tuple[float, ...] = setting(check=vector("M", nonzero=True), doc="Assumption 5")
    b: tuple[float, ...] = setting(check=vector("M", minimum=0))
    beta: tuple[float, ...] = setting(check=vector("M", minimum=0))
    omega_bar: tuple[float, ...] = setting(check=vector("M", **POSITIVE))
    omega_tilde: tuple[float, ...] = setting(check=vector("M", **POSITIVE))
    alpha: tuple[float, ...] = setting(check=vector("M", **POSITIVE))
    disturbance: tuple[tuple[TimeExpression, ...], ...] = setting(check=_disturbance, doc="d_i(t) per axis")

    @property
    def M(self) -> int:
        return len(self.x0)

    def coefficient_dict(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("m", "h", "b", "omega_bar", "omega_tilde", "alpha")}


def _seed(seed, key, got):
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(key, f"must be a whole number >= 0, got {seed!r}")
    return seed


#: ``agents.seed``: the seed of the positions drawn with ``agents.count`` (every kind's)
SEED = Setting("seed", 0, check=_seed, doc="the seed of the drawn x0 (and v0)")
AGENTS = Table.of("agents", AgentSettings)
#: the ``[agents]`` table with ``count``: M agents drawn from ``seed``
DRAWN_AGENTS = AGENTS.with_settings(Setting("count", None, check=lambda v, key, got: V.integer(v, key, minimum=2),
                                            doc="M agents drawn from agents.seed"), SEED)
#: the most agents a scenario may draw
MAX_AGENTS = 100_000


def generate_agents(r: dict, n: int, M: int) -> dict:
    """The [agents] table with x0, v0 drawn from ``seed`` (per-agent coefficients broadcast)."""
    DRAWN_AGENTS.check_keys(r)
    seed = DRAWN_AGENTS.value(r, "seed")
    if M > MAX_AGENTS:
        raise InputError("agents.count", f"at most {MAX_AGENTS} agents, got {M}")
    rng = np.random.default_rng(seed)
    out = {k: v for k, v in r.items() if k not in ("count", "seed")}
    out["x0"] = draw_points(r.get("x0"), "agents.x0", n, M, rng)
    out["v0"] = draw_points(r.get("v0"), "agents.v0", n, M, rng) if isinstance(r.get("v0"), dict) else r.get("v0")
    return out


def agent_settings(r: dict, n: int, M: int, sim: SimulationSettings) -> AgentSettings:
    v = AGENTS.read(r, M=M, n=n, sim=sim)
    if len(set(map(tuple, v["x0"]))) < M:
        raise InputError("agents.x0", "two agents start at the same position: the repulsion (94) is singular there")
    return AGENTS.make(AgentSettings, v)


# --------------------------------------------------------------------------- [targets]
def _expression(value, key, got):
    return TimeExpression.of(value, key)


def _centre(centre, key, got):
    if not isinstance(centre, list) or len(centre) != got["n"]:
        raise InputError(key, f"expected {got['n']} expressions of t")
    return tuple(TimeExpression.of(e, f"{key}[{j + 1}]") for j, e in enumerate(centre))


@dataclass(frozen=True)
class TargetSettings:
    """Desired centre x̄_des(t), temperature T_des(t) and potential J_des(t)."""

    centre: tuple[TimeExpression, ...] = setting(check=_centre, unit="m")
    temperature: TimeExpression = setting(check=_expression, key="T_des", doc="(97)")
    potential: TimeExpression = setting(check=_expression, key="J_des", doc="(98)")


TARGETS = Table.of("targets", TargetSettings)


def target_settings(r: dict, n: int, sim: SimulationSettings) -> TargetSettings:
    targets = TARGETS.make(TargetSettings, TARGETS.read(r, n=n))
    centre_t, T, J = targets.centre, targets.temperature, targets.potential
    samples = horizon(sim)
    for e in (*centre_t, T, J):
        e.check_finite(t=samples)
    # the sliding laws (110), (120), (129) use x̄_des', x̄_des'', T_des', J_des', J_des'' exactly
    for e in centre_t:
        e.check_derivatives(2, what="the centre law (110)", t=samples)
    T.check_derivatives(1, what="the temperature law (120)", t=samples)
    J.check_derivatives(2, what="the potential law (129)", t=samples)
    check_positive(T, "targets.T_des", samples)
    check_positive(J, "targets.J_des", samples)
    return targets


def check_positive(expr: TimeExpression, key: str, samples: np.ndarray) -> None:
    """T_des and J_des must be > 0 at every checked step time (a temperature (97) and a potential
    (98) are sums of squares: a target <= 0 cannot be reached); the first offending time is named."""
    vals = expr.values(t=samples)
    bad = np.flatnonzero(~(vals > 0))
    if bad.size:
        i = int(bad[0])
        raise InputError(key, f"must be > 0 at every step of [0, t_final]: {_short_text(expr.text)} = {vals[i]:g} at "
                              f"t = {samples[i]:.6g} (min {np.nanmin(vals):g})")


def _short_text(text: str, width: int = 50) -> str:
    return repr(text) if len(text) <= width else repr(text[: width - 4] + " ...")


#: the most step times at which expressions are checked
HORIZON_SAMPLES = 20001


def horizon(sim: SimulationSettings) -> np.ndarray:
    """The step times at which expressions are checked: every step start k·dt (k = 0 … N) when
    there are at most :data:`HORIZON_SAMPLES`, else that many step times spread evenly over
    [0, t_final] (always including 0 and t_final)."""
    N = sim.n_steps
    steps = np.arange(N + 1) if N + 1 <= HORIZON_SAMPLES else np.unique(np.round(np.linspace(0, N, HORIZON_SAMPLES)))
    return steps * sim.dt


# --------------------------------------------------------------------------- [sliding]
@dataclass(frozen=True)
class SlidingSettings:
    """Sliding-mode parameters of Section 3.2 (Table 12)."""

    lambda_c: tuple[float, ...] = setting(check=vector("n", **POSITIVE), doc="(109)")
    eta_c: float = setting(check=_POSITIVE, doc="(110)")
    eps_c: tuple[float, ...] = setting(check=vector("n", **POSITIVE), doc="boundary layer (112)")
    eta_T: float = setting(check=_POSITIVE, doc="(120)")
    eps_T: float = setting(check=_POSITIVE, doc="boundary layer (122)")
    lambda_J: float = setting(check=_POSITIVE, doc="(127)")
    eta_J: float = setting(check=_POSITIVE, doc="(129)")
    eps_J: float = setting(check=_POSITIVE, doc="boundary layer (131)")
    switching: Switching = setting(Switching.SATURATION, check=choice(Switching), doc="φ: sgn or sat")


SLIDING = Table.of("sliding", SlidingSettings)


def sliding_settings(r: dict, n: int) -> SlidingSettings:
    return SLIDING.make(SlidingSettings, SLIDING.read(r, n=n))


# --------------------------------------------------------------------------- [allocation]
def capped(value: float, key: str) -> float:
    """A finite input bound must be at most :data:`~workbench.config.limits.MAX_INPUT_BOUND`
    (``inf`` is the documented 'no bound')."""
    if math.isfinite(value) and value > MAX_INPUT_BOUND:
        raise InputError(key, f"{value:g} is above the cap {MAX_INPUT_BOUND:g} on input bounds (a bound that large "
                              "never binds: use the pseudo-inverse (145), or inf for no bound)")
    return value


def _transient_bound(value, key, got):
    return capped(V.number(value, key, **POSITIVE, allow_inf=True), key)


def _weights(w, key, got):
    M = got["M"]
    if isinstance(w, bool):
        raise InputError(key, f"expected a number, a list or a matrix, got {w!r}")
    if isinstance(w, (int, float)) or (isinstance(w, list) and w and not isinstance(w[0], list)):
        return V.vector(w, key, M, **POSITIVE)  # w_ii: W diagonal, kept compact
    W = V.matrix(w, key, M, M)
    Wa = np.asarray(W)
    if not np.isfinite(Wa).all() or np.abs(Wa).max() > 1e150:
        raise InputError(key, "entries must be finite and below 1e150")
    if not np.allclose(Wa, Wa.T) or np.linalg.eigvalsh(0.5 * (Wa + Wa.T)).min() <= 0:
        raise InputError(key, "W of (144) must be symmetric positive definite")
    return W


@dataclass(frozen=True)
class AllocationSettings:
    """Allocation (145)/(146): method, bounds, weights W (144) and solver.

    The bounds of (146): ``u_max`` is the symmetric ±u_max of the thesis when the file gives one
    number and no ``u_min``.  When it gives ``u_min`` or an array (per agent or per input),
    ``lower``/``upper`` hold the box per input (N = n·M values, agent-major) and ``u_max`` is
    max(upper) (for messages only: the box is ``lower ≤ u ≤ upper``).  ``u_max_transient`` (if set,
    symmetric) applies for ``t < t_transient``, the box afterwards (Fig. 14).
    """

    method: AllocationMethod = setting(AllocationMethod.PSEUDO_INVERSE, check=choice(AllocationMethod),
                                       doc="pinv (145) or saturated (146)")
    u_max: float = setting(math.inf, doc="±u_max of (146), or the box's upper side (validated with u_min)")
    u_max_transient: float | None = setting(None, check=_transient_bound, doc="the bound for t < t_transient")
    t_transient: float | None = setting(None, check=number(minimum=0), unit="s")
    solver: QPSolver = setting(QPSolver.DUAL, check=choice(QPSolver), doc="the solver of (146)")
    weights: tuple = setting(1.0, check=_weights, bare=True, doc="(M,) diagonal w_ii, or M × M: W of (144)")
    lower: tuple[float, ...] | None = None  # per input, when the box is not ±u_max
    upper: tuple[float, ...] | None = None

    @property
    def shaped(self) -> bool:
        """Whether the box is per input (u_min given, or u_max an array) rather than ±u_max."""
        return self.upper is not None

    def box(self, N: int) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) per input after t_transient."""
        if self.shaped:
            return np.asarray(self.lower, float), np.asarray(self.upper, float)
        return np.full(N, -self.u_max), np.full(N, self.u_max)

    @property
    def strategy(self) -> AllocationStrategy:
        return AllocationStrategy.of(self.method, self.solver)

    @property
    def unapplied_bound(self) -> str | None:
        """The bound key that (145) would ignore (``u_max`` or ``u_max_transient`` set with the
        pseudo-inverse), else None.  Library callers may keep a bound beside (145) (e.g. to check
        that u stayed inside it); the CLI refuses it as a contradiction."""
        if self.method is AllocationMethod.PSEUDO_INVERSE:
            if self.shaped and any(math.isfinite(v) for v in self.lower + self.upper):
                return "u_max" if any(math.isfinite(v) for v in self.upper) else "u_min"
            for k, v in (("u_max", self.u_max), ("u_max_transient", self.u_max_transient)):
                if v is not None and math.isfinite(v):
                    return k
        return None

    def bound_at(self, t: float) -> float:
        if self.u_max_transient is not None and t < self.transient_end:
            return self.u_max_transient
        return self.u_max

    @property
    def transient_end(self) -> float:
        return 0.0 if self.t_transient is None else self.t_transient


ALLOCATION = Table.of("allocation", AllocationSettings,
                      Setting("u_min", None, doc="the box's lower side (default -u_max; validated with u_max)"),
                      optional=True)


def _bounds(r: dict, M: int, n: int):
    """``u_max`` (and ``u_min``): (u_max scalar, lower, upper); lower/upper per input or None (±u_max).

    One number and no u_min: the symmetric ±u_max (inf: no bound).  Otherwise each key is 1, M
    (per agent) or n·M (per input) finite numbers, u_min defaulting to −u_max, and
    u_min ≤ u_max input by input."""
    raw_max, raw_min = ALLOCATION.raw(r, "u_max"), ALLOCATION.raw(r, "u_min")
    scalar = isinstance(raw_max, (int, float)) and not isinstance(raw_max, bool)
    if raw_min is None and scalar:
        u_max = V.number(raw_max, "allocation.u_max", **POSITIVE, allow_inf=True)
        return capped(u_max, "allocation.u_max"), None, None
    if "u_max" not in r:
        raise InputError("allocation.u_max", "required with allocation.u_min (the box is u_min ≤ u ≤ u_max)")
    upper = V.per_input(raw_max, "allocation.u_max", M, n)
    lower = tuple(-v for v in upper) if raw_min is None else V.per_input(raw_min, "allocation.u_min", M, n)
    for key, values in (("allocation.u_max", upper), ("allocation.u_min", lower)):
        for v in values:
            capped(abs(v), key)
    for i, (lo, hi) in enumerate(zip(lower, upper)):
        agent, axis = divmod(i, n)
        if lo > hi:
            raise InputError("allocation.u_min", f"u_min > u_max at input {i + 1} (agent {agent + 1}, axis "
                                                 f"{axis + 1}): {lo:g} > {hi:g}")
        if lo == hi:
            raise InputError("allocation.u_min", f"u_min = u_max = {lo:g} at input {i + 1} (agent {agent + 1}, axis "
                                                 f"{axis + 1}): the box needs u_min < u_max")
    return max(upper), lower, upper


def allocation_settings(r: dict, M: int, sim: SimulationSettings, n: int = 2) -> AllocationSettings:
    """The ``[allocation]`` table, read in the order its checks depend on (the box, then the
    transient bound and its window, then W and the solver)."""
    ALLOCATION.check_keys(r)
    method = ALLOCATION.value(r, "method")
    u_max, lower, upper = _bounds(r, M, n)
    u_tr = ALLOCATION.value(r, "u_max_transient")
    t_tr = ALLOCATION.value(r, "t_transient")
    if u_tr is not None and t_tr is None:
        raise InputError("allocation.t_transient", "required when u_max_transient is set")
    if t_tr is not None and u_tr is None:
        raise InputError("allocation.t_transient", "has no effect without allocation.u_max_transient")
    if t_tr is not None and t_tr > sim.t_final:
        raise InputError("allocation.t_transient", f"{t_tr:g} is after t_final = {sim.t_final:g}")
    W = ALLOCATION.value(r, "weights", {"M": M})
    return AllocationSettings(method, u_max, u_tr, t_tr, ALLOCATION.value(r, "solver"), lower, upper, weights=W)


# --------------------------------------------------------------------------- [simulation]
#: the most integration steps a scenario may ask for (t_final/dt)
MAX_STEPS = 10**8


def _step(value, key, got):
    """dt: > 0, at most t_final, and t_final a whole number (at most :data:`MAX_STEPS`) of steps."""
    dt = V.number(value, key, **POSITIVE)
    t_final = got["t_final"]
    if dt > t_final:
        raise InputError(key, f"must not exceed t_final = {t_final:g}")
    steps = t_final / dt
    if not math.isfinite(steps) or steps > MAX_STEPS:
        raise InputError("simulation.t_final", f"t_final/dt = {steps:.3g} steps; at most {MAX_STEPS:.0e} are accepted")
    N = round(steps)
    if abs(N * dt - t_final) > 1e-9 * max(1.0, t_final):
        lo, hi = math.floor(steps) * dt, math.ceil(steps) * dt
        raise InputError("simulation.t_final", f"{t_final:g} is not a multiple of dt = {dt:g} "
                                               f"({steps:.6g} steps); use t_final = {lo:.10g} or {hi:.10g}")
    return dt


def _stride(value, key, got):
    every = V.integer(value, key, minimum=1)
    N = round(got["t_final"] / got["dt"])
    if every > N:
        raise InputError(key, f"{every} is more than the {N} steps of the run")
    return every


def _fraction(value, key, got):
    frac = V.number(value, key, minimum=0)
    if frac >= 1:
        raise InputError(key, "must be < 1")
    return frac


@dataclass(frozen=True)
class SimulationSettings:
    """Fixed-step integration settings (RK4, dt = 1e-3 by default)."""

    t_final: float = setting(check=_POSITIVE, unit="s")
    dt: float = setting(1e-3, check=_step, unit="s", doc="the fixed step")
    output_every: int = setting(10, check=_stride, unit="steps", doc="one output row every this many steps")
    steady_state_fraction: float = setting(0.5, check=_fraction, doc="the steady state starts at this · t_final")
    integrator: Integrator = setting(Integrator.RK4, check=choice(Integrator))
    compile: Compile = setting(Compile.AUTO, check=choice(Compile), doc="none, jit or auto (JIT where it pays)")

    @property
    def n_steps(self) -> int:
        """N with N·dt = t_final (validated to 1e-9)."""
        return int(round(self.t_final / self.dt))

    @property
    def steady_state_start(self) -> float:
        return self.steady_state_fraction * self.t_final


SIMULATION = Table.of("simulation", SimulationSettings)


def simulation_settings(r: dict) -> SimulationSettings:
    """The ``[simulation]`` table of a scenario of any kind, validated (t_final a whole number of
    steps dt, the output stride, the integrator, the steady-state fraction, the compile mode)."""
    return SIMULATION.make(SimulationSettings, SIMULATION.read(r))


# --------------------------------------------------------------------------- [safety]
@dataclass(frozen=True)
class SafetySettings:
    """What counts as a near-collision: two members closer than ``threshold``.

    The default is half the balance distance δ of the interaction family (g_a(δ) = g_r(δ);
    δ = B/A for (93)-(94)); ``[safety] threshold = ...`` sets it explicitly.
    """

    threshold: float = setting(None, check=_POSITIVE, bare=True, unit="m",
                               doc="near collision under this distance (default: δ/2)")
    balance_distance: float | None = None


SAFETY = Table.of("safety", SafetySettings, optional=True)


def safety_settings(r: dict, interaction: InteractionSettings) -> SafetySettings:
    SAFETY.check_keys(r)
    threshold = SAFETY.value(r, "threshold")
    if threshold is not None:
        return SafetySettings(threshold=threshold)
    from workbench.models.interaction import FAMILIES

    try:
        delta = FAMILIES[interaction.family.value]().balance_distance(interaction.parameters)
    except (ValueError, ZeroDivisionError):
        delta = math.nan
    if not (math.isfinite(delta) and delta > 0):
        raise InputError("safety.threshold", f"the {interaction.family.value} interaction has no balance distance "
                                             "(g_a = g_r nowhere); set safety.threshold")
    return SafetySettings(threshold=0.5 * delta, balance_distance=delta)
