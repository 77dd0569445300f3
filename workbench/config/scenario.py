"""Scenarios: frozen, validated settings of one energetic-swarm run, loaded from TOML.

A scenario file has the sections ``[interaction]``, ``[agents]``, ``[targets]``, ``[sliding]``,
``[allocation]`` and ``[simulation]``; every parameter is explicit and the file names the thesis
tables it comes from (``source``).  Built-in scenarios live in ``workbench/config/scenarios/``
(``data/scenarios/`` links there).  ``--set KEY=VALUE`` overrides use dotted keys
(``targets.T_des``) or the short aliases of :data:`ALIASES` (``T_des``, ``dt``, ``A`` ...).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from workbench.config import validate as V
from workbench.config.expressions import TimeExpression
from workbench.config.settings import AllocationMethod, AllocationStrategy, Compile, Integrator, QPSolver, Switching
from workbench.errors import InputError

BUILTIN_DIR = Path(__file__).with_name("scenarios")

#: short ``--set`` names -> dotted keys
ALIASES = {
    "T_des": "targets.T_des",
    "J_des": "targets.J_des",
    "t_final": "simulation.t_final",
    "dt": "simulation.dt",
    "output_every": "simulation.output_every",
    "A": "interaction.A",
    "B": "interaction.B",
    "u_max": "allocation.u_max",
    "u_max_transient": "allocation.u_max_transient",
    "allocation": "allocation.method",
    "switching": "sliding.switching",
    "T_swarm": "sync.T_swarm",  # wmr-swarm scenarios (Section 5.3)
}

INTERACTION_PARAMETERS = {"inverse-power": ("A", "B"), "gaussian": ("a", "b", "c")}


@dataclass(frozen=True)
class InteractionSettings:
    """The g_a, g_r family of (92) and its parameters (Section 3.4: A = B = 0.2).

    ``cutoff`` (optional): pairs farther apart than this do not interact; the swarm is then
    simulated with neighbour lists (O(M) work per step), refreshed with a Verlet ``skin``, each
    agent holding at most ``max_neighbours``.
    """

    family: str
    values: tuple[tuple[str, float], ...]
    cutoff: float | None = None
    skin: float | None = None
    max_neighbours: int = 64

    @property
    def parameters(self) -> dict[str, float]:
        return dict(self.values)


@dataclass(frozen=True)
class AgentSettings:
    """Per-agent initial states and coefficients of (88)-(101) (Table 11)."""

    x0: tuple[tuple[float, ...], ...]
    v0: tuple[tuple[float, ...], ...]
    m: tuple[float, ...]
    h: tuple[float, ...]
    b: tuple[float, ...]
    beta: tuple[float, ...]
    omega_bar: tuple[float, ...]
    omega_tilde: tuple[float, ...]
    alpha: tuple[float, ...]
    disturbance: tuple[tuple[TimeExpression, ...], ...]

    @property
    def M(self) -> int:
        return len(self.x0)

    def coefficient_dict(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("m", "h", "b", "omega_bar", "omega_tilde", "alpha")}


@dataclass(frozen=True)
class TargetSettings:
    """Desired centre x̄_des(t), temperature T_des(t) and potential J_des(t)."""

    centre: tuple[TimeExpression, ...]
    temperature: TimeExpression
    potential: TimeExpression


@dataclass(frozen=True)
class SlidingSettings:
    """Sliding-mode parameters of Section 3.2 (Table 12)."""

    lambda_c: tuple[float, ...]
    eta_c: float
    eps_c: tuple[float, ...]
    eta_T: float
    eps_T: float
    lambda_J: float
    eta_J: float
    eps_J: float
    switching: Switching = Switching.SATURATION


@dataclass(frozen=True)
class AllocationSettings:
    """Allocation (145)/(146): method, symmetric bounds ±u_max, weights W (144) and solver.

    ``u_max_transient`` (if set) applies for ``t < t_transient``, ``u_max`` afterwards (Fig. 14).
    """

    method: AllocationMethod = AllocationMethod.PSEUDO_INVERSE
    u_max: float = math.inf
    u_max_transient: float | None = None
    t_transient: float | None = None
    solver: QPSolver = QPSolver.DUAL
    weights: tuple = ()  # (M,) diagonal w_ii, or M × M

    @property
    def strategy(self) -> AllocationStrategy:
        return AllocationStrategy.of(self.method, self.solver)

    def bound_at(self, t: float) -> float:
        if self.u_max_transient is not None and t < self.transient_end:
            return self.u_max_transient
        return self.u_max

    @property
    def transient_end(self) -> float:
        return 0.0 if self.t_transient is None else self.t_transient


@dataclass(frozen=True)
class SimulationSettings:
    """Fixed-step integration settings (RK4, dt = 1e-3 by default)."""

    t_final: float
    dt: float = 1e-3
    output_every: int = 10
    integrator: Integrator = Integrator.RK4
    steady_state_fraction: float = 0.5
    compile: Compile = Compile.NONE

    @property
    def n_steps(self) -> int:
        return int(round(self.t_final / self.dt))

    @property
    def steady_state_start(self) -> float:
        return self.steady_state_fraction * self.t_final


@dataclass(frozen=True)
class Scenario:
    """One energetic-swarm scenario: everything a run needs, validated."""

    name: str
    source: str
    dimension: int
    interaction: InteractionSettings
    agents: AgentSettings
    targets: TargetSettings
    sliding: SlidingSettings
    allocation: AllocationSettings
    simulation: SimulationSettings
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def M(self) -> int:
        return self.agents.M

    def weight_matrix(self) -> np.ndarray:
        """The nM × nM weighting W of (144): blocks w_ij I_n."""
        w = np.asarray(self.allocation.weights, float)
        return np.kron(np.diag(w) if w.ndim == 1 else w, np.eye(self.dimension))

    def weights(self) -> np.ndarray:
        """W of (144) for the engine: its diagonal (nM,) when W is diagonal, else the full matrix."""
        w = np.asarray(self.allocation.weights, float)
        if w.ndim == 1:
            return np.repeat(w, self.dimension)
        return self.weight_matrix()

    def with_overrides(self, overrides: dict[str, Any]) -> "Scenario":
        """A new validated scenario with dotted-key overrides applied to the raw tables."""
        return from_dict(apply_overrides(self.raw, overrides), name=self.name)

    def with_allocation(self, **changes) -> "Scenario":
        return replace(self, allocation=replace(self.allocation, **changes))


# --------------------------------------------------------------------------- loading
def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


#: the model kind of a scenario file without a ``kind`` key
DEFAULT_KIND = "energetic-swarm"


def read_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> tuple[dict, str]:
    """The raw tables of a built-in scenario (by name) or a TOML file (by path), with dotted-key
    overrides applied, and the scenario's name.  Any model kind (see :func:`scenario_kind`)."""
    path = Path(name_or_path)
    if str(name_or_path) in builtin_names():
        path = BUILTIN_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise InputError("scenario", f"{str(name_or_path)!r} is neither a built-in ({', '.join(builtin_names())}) nor a file")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(path), f"not valid TOML: {exc}") from None
    raw = apply_overrides(raw, overrides or {})
    return raw, str(raw.get("name", path.stem))


def scenario_kind(raw: dict) -> str:
    """The model kind a scenario names (``kind = "..."``; default the energetic swarm of Ch. 3)."""
    kind = raw.get("kind", DEFAULT_KIND)
    if not isinstance(kind, str):
        raise InputError("kind", f"expected a name, got {kind!r}")
    return kind


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load an energetic-swarm scenario (built-in name or TOML path) and apply overrides."""
    raw, name = read_scenario(name_or_path, overrides)
    return from_dict(raw, name=name)


def parse_set_options(items: list[str] | None) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; VALUE is read as TOML (numbers, nan, inf, lists) or as text."""
    result: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise InputError("--set", f"expected KEY=VALUE, got {item!r}")
        key, text = (s.strip() for s in item.split("=", 1))
        if not key:
            raise InputError("--set", f"empty key in {item!r}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        result[ALIASES.get(key, key)] = value
    return result


def apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """Copy of ``raw`` with dotted keys set; an unknown key is an error naming it."""
    out = _deepcopy(raw)
    for dotted, value in overrides.items():
        key = ALIASES.get(dotted, dotted)
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise InputError(dotted, "unknown key")
            node = node[p]
        if parts[-1] not in node and not _optional_key(key):
            raise InputError(dotted, "unknown key")
        node[parts[-1]] = value
    return out


_OPTIONAL = {"allocation.u_max", "allocation.u_max_transient", "allocation.t_transient", "allocation.solver",
             "allocation.method", "allocation.weights", "simulation.output_every", "simulation.integrator",
             "simulation.dt", "sliding.switching", "simulation.steady_state_fraction", "simulation.compile",
             "interaction.cutoff", "interaction.skin", "interaction.max_neighbours", "agents.count", "agents.seed"}


def _optional_key(key: str) -> bool:
    return key in _OPTIONAL


def _deepcopy(d):
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


# --------------------------------------------------------------------------- validation
def from_dict(raw: dict, name: str = "scenario") -> Scenario:
    """Validate raw TOML tables into a :class:`Scenario`; errors name the offending key."""
    if scenario_kind(raw) != DEFAULT_KIND:
        raise InputError("kind", f"this is a {scenario_kind(raw)!r} scenario, not an {DEFAULT_KIND!r} one")
    V.no_unknown_keys(raw, {"name", "kind", "source", "dimension", "interaction", "agents", "targets", "sliding",
                            "allocation", "simulation"}, "")
    for section in ("interaction", "agents", "targets", "sliding", "simulation"):
        if section not in raw:
            raise InputError(section, "missing section")
    agents_raw = V.table(raw["agents"], "agents")
    if "x0" not in agents_raw:
        raise InputError("agents.x0", "missing")
    x0 = agents_raw["x0"]
    if "count" in agents_raw:  # the generator: M agents drawn from a seed
        M = agents_raw["count"]
        if isinstance(M, bool) or not isinstance(M, int) or M < 2:
            raise InputError("agents.count", f"must be a whole number >= 2, got {M!r}")
        n = int(V.number(raw.get("dimension", 2), "dimension", minimum=1))
        agents_raw = _generate_agents(agents_raw, n, M)
    else:
        if not isinstance(x0, list) or not x0 or not isinstance(x0[0], list):
            raise InputError("agents.x0", "expected a list of M positions (or a table with agents.count)")
        n = int(V.number(raw.get("dimension", len(x0[0])), "dimension", minimum=1))
        M = len(x0)
        if M < 2:
            raise InputError("agents.x0", f"a swarm needs M >= 2 agents, got M = {M}")
    simulation = _simulation(V.table(raw["simulation"], "simulation"))
    scenario = Scenario(
        name=str(raw.get("name", name)),
        source=str(raw.get("source", "")),
        dimension=n,
        interaction=_interaction(V.table(raw["interaction"], "interaction")),
        agents=_agents(agents_raw, n, M),
        targets=_targets(V.table(raw["targets"], "targets"), n, simulation),
        sliding=_sliding(V.table(raw["sliding"], "sliding"), n),
        allocation=_allocation(V.table(raw.get("allocation", {}), "allocation"), M),
        simulation=simulation,
        raw=_deepcopy(raw),
    )
    return scenario


def _interaction(r: dict) -> InteractionSettings:
    family = r.get("family", "inverse-power")
    if family not in INTERACTION_PARAMETERS:
        raise InputError("interaction.family", f"must be one of {', '.join(INTERACTION_PARAMETERS)}, got {family!r}")
    names = INTERACTION_PARAMETERS[family]
    V.no_unknown_keys(r, {"family", *names, "cutoff", "skin", "max_neighbours"}, "interaction")
    values = []
    for k in names:
        if k not in r:
            raise InputError(f"interaction.{k}", "missing")
        values.append((k, V.number(r[k], f"interaction.{k}", minimum=0, strict=True)))
    cutoff = None if r.get("cutoff") is None else V.number(r["cutoff"], "interaction.cutoff", minimum=0, strict=True)
    skin = None if r.get("skin") is None else V.number(r["skin"], "interaction.skin", minimum=0, strict=True)
    if skin is not None and cutoff is None:
        raise InputError("interaction.skin", "needs interaction.cutoff")
    cap = r.get("max_neighbours", 64)
    if isinstance(cap, bool) or not isinstance(cap, int) or cap < 1:
        raise InputError("interaction.max_neighbours", f"must be a whole number >= 1, got {cap!r}")
    return InteractionSettings(family, tuple(values), cutoff, skin, cap)


def _draw(spec, key: str, n: int, M: int, rng) -> list[list[float]]:
    """M points from ``{box = [[lo, hi], ...]}`` (uniform) or ``{disc = {centre, radius}}``
    (uniform in the n-ball)."""
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in ("box", "disc"):
        raise InputError(key, "with agents.count, expected {box = [[lo, hi], ...]} or {disc = {centre = [...], radius = r}}")
    kind, value = next(iter(spec.items()))
    if kind == "box":
        box = V.matrix(value, f"{key}.box", n, 2)
        lo, hi = np.array(box).T
        if np.any(hi < lo):
            raise InputError(f"{key}.box", "every [lo, hi] needs lo <= hi")
        return (lo + (hi - lo) * rng.random((M, n))).tolist()
    value = V.table(value, f"{key}.disc")
    V.no_unknown_keys(value, {"centre", "radius"}, f"{key}.disc")
    centre = np.array(V.vector(value.get("centre", 0.0), f"{key}.disc.centre", n))
    radius = V.number(value.get("radius"), f"{key}.disc.radius", minimum=0, strict=True)
    direction = rng.normal(size=(M, n))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return (centre + radius * direction * rng.random((M, 1)) ** (1.0 / n)).tolist()


def _generate_agents(r: dict, n: int, M: int) -> dict:
    """The [agents] table with x0, v0 drawn from ``seed`` (per-agent coefficients broadcast)."""
    V.no_unknown_keys(r, {"count", "seed", "x0", "v0", "m", "h", "b", "beta", "omega_bar", "omega_tilde", "alpha",
                          "disturbance"}, "agents")
    seed = r.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("agents.seed", f"must be a whole number >= 0, got {seed!r}")
    if M > 100_000:
        raise InputError("agents.count", f"at most 100000 agents, got {M}")
    rng = np.random.default_rng(seed)
    out = {k: v for k, v in r.items() if k not in ("count", "seed")}
    out["x0"] = _draw(r.get("x0"), "agents.x0", n, M, rng)
    out["v0"] = _draw(r.get("v0"), "agents.v0", n, M, rng) if isinstance(r.get("v0"), dict) else r.get("v0")
    return out


def disturbance_table(dist, key: str, M: int, n: int) -> tuple[tuple[TimeExpression, ...], ...]:
    """Per-agent, per-axis expressions of t: ``n`` expressions (the same for every agent) or M lists of n."""
    if isinstance(dist, list) and dist and not isinstance(dist[0], list):
        dist = [dist] * M
    if not isinstance(dist, list) or len(dist) != M or any(not isinstance(row, list) or len(row) != n for row in dist):
        raise InputError(key, f"expected {n} expressions (one per axis), or {M} such lists")
    return tuple(tuple(TimeExpression.of(e, f"{key}[{i + 1}][{j + 1}]") for j, e in enumerate(row))
                 for i, row in enumerate(dist))


def _agents(r: dict, n: int, M: int) -> AgentSettings:
    allowed = {"x0", "v0", "m", "h", "b", "beta", "omega_bar", "omega_tilde", "alpha", "disturbance"}
    V.no_unknown_keys(r, allowed, "agents")
    for k in allowed:
        if k not in r:
            raise InputError(f"agents.{k}", "missing")
    x0 = V.matrix(r["x0"], "agents.x0", M, n)
    v0 = V.matrix(r["v0"], "agents.v0", M, n)
    m = V.vector(r["m"], "agents.m", M, minimum=0, strict=True)
    h = V.vector(r["h"], "agents.h", M, nonzero=True)  # Assumption 5
    b = V.vector(r["b"], "agents.b", M, minimum=0)
    beta = V.vector(r["beta"], "agents.beta", M, minimum=0)
    w_bar = V.vector(r["omega_bar"], "agents.omega_bar", M, minimum=0, strict=True)
    w_tilde = V.vector(r["omega_tilde"], "agents.omega_tilde", M, minimum=0, strict=True)
    alpha = V.vector(r["alpha"], "agents.alpha", M, minimum=0, strict=True)
    disturbance = disturbance_table(r["disturbance"], "agents.disturbance", M, n)
    if len(set(map(tuple, x0))) < M:
        raise InputError("agents.x0", "two agents start at the same position: the repulsion (94) is singular there")
    return AgentSettings(x0, v0, m, h, b, beta, w_bar, w_tilde, alpha, disturbance)


def _targets(r: dict, n: int, sim: SimulationSettings) -> TargetSettings:
    V.no_unknown_keys(r, {"centre", "T_des", "J_des"}, "targets")
    for k in ("centre", "T_des", "J_des"):
        if k not in r:
            raise InputError(f"targets.{k}", "missing")
    centre = r["centre"]
    if not isinstance(centre, list) or len(centre) != n:
        raise InputError("targets.centre", f"expected {n} expressions of t")
    centre_t = tuple(TimeExpression.of(e, f"targets.centre[{j + 1}]") for j, e in enumerate(centre))
    T = TimeExpression.of(r["T_des"], "targets.T_des")
    J = TimeExpression.of(r["J_des"], "targets.J_des")
    samples = np.linspace(0.0, sim.t_final, 201)
    t_vals = [T(s) for s in samples]
    j_vals = [J(s) for s in samples]
    if not all(math.isfinite(v) and v >= 0 for v in t_vals):
        raise InputError("targets.T_des", f"must be >= 0 on [0, t_final], got min {min(t_vals):g}")
    if not all(math.isfinite(v) and v > 0 for v in j_vals):
        raise InputError("targets.J_des", f"must be > 0 on [0, t_final], got min {min(j_vals):g}")
    for e in centre_t:
        if not all(math.isfinite(e(s)) for s in samples):
            raise InputError(e.key, "not finite on [0, t_final]")
    return TargetSettings(centre_t, T, J)


def _sliding(r: dict, n: int) -> SlidingSettings:
    names = ("lambda_c", "eta_c", "eps_c", "eta_T", "eps_T", "lambda_J", "eta_J", "eps_J")
    V.no_unknown_keys(r, {*names, "switching"}, "sliding")
    for k in names:
        if k not in r:
            raise InputError(f"sliding.{k}", "missing")
    pos = dict(minimum=0, strict=True)
    return SlidingSettings(
        lambda_c=V.vector(r["lambda_c"], "sliding.lambda_c", n, **pos),
        eta_c=V.number(r["eta_c"], "sliding.eta_c", **pos),
        eps_c=V.vector(r["eps_c"], "sliding.eps_c", n, **pos),
        eta_T=V.number(r["eta_T"], "sliding.eta_T", **pos),
        eps_T=V.number(r["eps_T"], "sliding.eps_T", **pos),
        lambda_J=V.number(r["lambda_J"], "sliding.lambda_J", **pos),
        eta_J=V.number(r["eta_J"], "sliding.eta_J", **pos),
        eps_J=V.number(r["eps_J"], "sliding.eps_J", **pos),
        switching=V.choice(r.get("switching", "sat"), "sliding.switching", Switching),
    )


def _allocation(r: dict, M: int) -> AllocationSettings:
    V.no_unknown_keys(r, {"method", "u_max", "u_max_transient", "t_transient", "solver", "weights"}, "allocation")
    method = V.choice(r.get("method", "pinv"), "allocation.method", AllocationMethod)
    u_max = V.number(r.get("u_max", math.inf), "allocation.u_max", minimum=0, strict=True, allow_inf=True)
    u_tr = r.get("u_max_transient")
    u_tr = None if u_tr is None else V.number(u_tr, "allocation.u_max_transient", minimum=0, strict=True, allow_inf=True)
    t_tr = r.get("t_transient")
    t_tr = None if t_tr is None else V.number(t_tr, "allocation.t_transient", minimum=0)
    if u_tr is not None and t_tr is None:
        raise InputError("allocation.t_transient", "required when u_max_transient is set")
    w = r.get("weights", 1.0)
    if (isinstance(w, (int, float)) and not isinstance(w, bool)) or (isinstance(w, list) and w and not isinstance(w[0], list)):
        W = V.vector(w, "allocation.weights", M, minimum=0, strict=True)  # w_ii: W diagonal, kept compact
    else:
        W = V.matrix(w, "allocation.weights", M, M)
        Wa = np.asarray(W)
        if not np.allclose(Wa, Wa.T) or np.linalg.eigvalsh(0.5 * (Wa + Wa.T)).min() <= 0:
            raise InputError("allocation.weights", "W of (144) must be symmetric positive definite")
    return AllocationSettings(method, u_max, u_tr, t_tr, V.choice(r.get("solver", "dual"), "allocation.solver", QPSolver), W)


def _simulation(r: dict) -> SimulationSettings:
    V.no_unknown_keys(r, {"t_final", "dt", "output_every", "integrator", "steady_state_fraction", "compile"},
                      "simulation")
    if "t_final" not in r:
        raise InputError("simulation.t_final", "missing")
    t_final = V.number(r["t_final"], "simulation.t_final", minimum=0, strict=True)
    dt = V.number(r.get("dt", 1e-3), "simulation.dt", minimum=0, strict=True)
    if dt > t_final:
        raise InputError("simulation.dt", f"must not exceed t_final = {t_final:g}")
    every = r.get("output_every", 10)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise InputError("simulation.output_every", f"must be a whole number >= 1, got {every!r}")
    frac = V.number(r.get("steady_state_fraction", 0.5), "simulation.steady_state_fraction", minimum=0)
    if frac >= 1:
        raise InputError("simulation.steady_state_fraction", "must be < 1")
    return SimulationSettings(t_final, dt, every, V.choice(r.get("integrator", "rk4"), "simulation.integrator", Integrator),
                              frac, V.choice(r.get("compile", "none"), "simulation.compile", Compile))
