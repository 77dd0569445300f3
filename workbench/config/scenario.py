"""Scenarios: frozen, validated settings of one energetic-swarm run, loaded from TOML.

A scenario file has the sections ``[interaction]``, ``[agents]``, ``[targets]``, ``[sliding]``,
``[allocation]`` and ``[simulation]``; every parameter is explicit and the file names the thesis
tables it comes from (``source``).  Built-in scenarios live in ``workbench/config/scenarios/``
(``data/scenarios/`` links there).  ``--set KEY=VALUE`` overrides use dotted keys
(``targets.T_des``) or the short aliases of :data:`ALIASES` (``T_des``, ``dt``, ``A`` ...).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from workbench._toml import tomllib
from workbench.config import validate as V
from workbench.config.limits import MAX_INPUT_BOUND, check_run_size, check_swarm_memory, run_memory_bytes, \
    swarm_memory_parts
from workbench.config.expressions import TimeExpression
from workbench.config.settings import (AllocationMethod, AllocationStrategy, Compile, Integrator, InteractionKind, QPSolver,
                                       Switching)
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
    "u_min": "allocation.u_min",
    "u_max_transient": "allocation.u_max_transient",
    "allocation": "allocation.method",
    "switching": "sliding.switching",
    "T_swarm": "sync.T_swarm",  # wmr-swarm scenarios (Section 5.3)
}

INTERACTION_PARAMETERS = {InteractionKind.INVERSE_POWER: ("A", "B"), InteractionKind.GAUSSIAN: ("a", "b", "c")}


@dataclass(frozen=True)
class InteractionSettings:
    """The g_a, g_r family of (92) and its parameters (Section 3.4: A = B = 0.2).

    ``cutoff`` (optional): pairs farther apart than this do not interact; the swarm is then
    simulated with neighbour lists (O(M) work per step), refreshed with a Verlet ``skin``, each
    agent holding at most ``max_neighbours``.
    """

    family: InteractionKind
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
    """Allocation (145)/(146): method, bounds, weights W (144) and solver.

    The bounds of (146): ``u_max`` is the symmetric ±u_max of the thesis when the file gives one
    number and no ``u_min``.  When it gives ``u_min`` or an array (per agent or per input),
    ``lower``/``upper`` hold the box per input (N = n·M values, agent-major) and ``u_max`` is
    max(upper) (for messages only: the box is ``lower ≤ u ≤ upper``).  ``u_max_transient`` (if set,
    symmetric) applies for ``t < t_transient``, the box afterwards (Fig. 14).
    """

    method: AllocationMethod = AllocationMethod.PSEUDO_INVERSE
    u_max: float = math.inf
    u_max_transient: float | None = None
    t_transient: float | None = None
    solver: QPSolver = QPSolver.DUAL
    weights: tuple = ()  # (M,) diagonal w_ii, or M × M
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


@dataclass(frozen=True)
class SimulationSettings:
    """Fixed-step integration settings (RK4, dt = 1e-3 by default)."""

    t_final: float
    dt: float = 1e-3
    output_every: int = 10
    integrator: Integrator = Integrator.RK4
    steady_state_fraction: float = 0.5
    compile: Compile = Compile.AUTO

    @property
    def n_steps(self) -> int:
        """N with N·dt = t_final (validated to 1e-9)."""
        return int(round(self.t_final / self.dt))

    @property
    def steady_state_start(self) -> float:
        return self.steady_state_fraction * self.t_final


@dataclass(frozen=True)
class SafetySettings:
    """What counts as a near-collision: two members closer than ``threshold``.

    The default is half the balance distance δ of the interaction family (g_a(δ) = g_r(δ);
    δ = B/A for (93)-(94)); ``[safety] threshold = ...`` sets it explicitly.
    """

    threshold: float
    balance_distance: float | None = None


#: the most integration steps a scenario may ask for (t_final/dt)
MAX_STEPS = 10**8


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
    safety: SafetySettings = SafetySettings(0.5)
    raw: dict = field(default_factory=dict, repr=False, compare=False)
    #: where it came from: a built-in name, or the path of the TOML file as given
    origin: str = field(default="", compare=False)
    #: the dotted-key overrides applied to ``origin``, in order
    overrides: tuple[tuple[str, Any], ...] = field(default=(), repr=False, compare=False)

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
        s = from_dict(apply_overrides(self.raw, overrides), name=self.name)
        return replace(s, origin=self.origin, overrides=self.overrides + _items(overrides))

    def to_toml(self) -> str:
        """The resolved scenario (overrides applied) as a TOML file that loads to the same scenario."""
        import tomli_w

        return tomli_w.dumps(self.raw)

    def with_allocation(self, **changes) -> "Scenario":
        return replace(self, allocation=replace(self.allocation, **changes))


# --------------------------------------------------------------------------- loading
def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


@dataclass(frozen=True)
class BuiltinScenario:
    """One built-in scenario as ``workbench scenarios`` lists it."""

    name: str
    #: the model kind it names (``kind = ...``; default :data:`DEFAULT_KIND`)
    kind: str
    #: the file's leading comment up to its ``# Command:`` line, as one line
    description: str
    path: Path


def describe_builtin(name: str) -> BuiltinScenario:
    """The :class:`BuiltinScenario` of a built-in name (an :class:`InputError` naming the known ones
    for any other name)."""
    from workbench.readers import read_text

    if name not in builtin_names():
        raise InputError("scenario", f"{name!r} is not a built-in scenario (built-in: {', '.join(builtin_names())})")
    path = BUILTIN_DIR / f"{name}.toml"
    words = []
    for line in read_text(path, name, what="scenario file", max_bytes=MAX_FILE_BYTES).splitlines():
        if not line.startswith("#"):
            break
        text = line.lstrip("#").strip()
        if not text or text.startswith("Command:"):
            break
        words.append(text)
    raw, _ = read_scenario(name)
    return BuiltinScenario(name, scenario_kind(raw), " ".join(words).rstrip("."), path)


def builtin_scenarios() -> tuple[BuiltinScenario, ...]:
    """Every built-in scenario (:func:`builtin_names` order)."""
    return tuple(describe_builtin(name) for name in builtin_names())


class _ReadRecorder(dict):
    """A scenario table that records what a loader reads with ``.get(key, default)`` and does not
    find: the dotted key and the default it falls back on (a table default is recorded too, and
    what is read from it).  Nested tables are recorders of their own."""

    def __init__(self, table: dict, prefix: str, log: dict):
        super().__init__({k: _ReadRecorder(v, f"{prefix}{k}.", log) if isinstance(v, dict) else v
                          for k, v in table.items()})
        self._prefix = prefix
        self._log = log

    def get(self, key, default=None):
        if key in self:
            return self[key]
        name = f"{self._prefix}{key}"
        if isinstance(default, dict):
            self._log.setdefault(name, {})
            return _ReadRecorder(default, name + ".", self._log)
        self._log.setdefault(name, _deepcopy(default))
        return default


def table_without(table: dict, keys) -> dict:
    """``table`` without ``keys``, as a copy of its kind: a loader that hands part of a scenario to
    another loader (the WMR swarm's swarm part to :func:`from_dict`) keeps what that one reads
    recorded for :func:`defaults_read` (a plain dict copy lost the tables it falls back on, such
    as ``[safety]``)."""
    kept = {k: v for k, v in table.items() if k not in keys}
    if isinstance(table, _ReadRecorder):
        out = _ReadRecorder({}, table._prefix, table._log)
        dict.update(out, kept)  # the nested tables are recorders already
        return out
    return kept


def defaults_read(raw: dict, load: Callable[[dict], Any]) -> dict[str, Any]:
    """The keys a scenario leaves out and its loader falls back on: dotted key -> the default
    ``load(raw)`` used (``None``: an optional key without a value, e.g. ``allocation.u_min``; an
    empty dict: a table left out).  ``load`` is the kind's loader (:func:`from_dict` for the
    energetic swarm, ``workbench.systems.<kind>.load`` for the others); the defaults are exactly
    those of the loader's ``.get(key, default)`` reads (so they never drift from it), computed
    for this file (e.g. a gain derived from other values).  Errors are the loader's."""
    log: dict[str, Any] = {}
    load(_ReadRecorder(raw, "", log))
    return log


#: largest scenario file read
MAX_FILE_BYTES = 1 << 20
#: the model kind of a scenario file without a ``kind`` key
DEFAULT_KIND = "energetic-swarm"


def _locate(name_or_path) -> tuple[Path, str, bool]:
    """(path, label as given, is a built-in) of a scenario name or path."""
    if not isinstance(name_or_path, (str, Path)) or not str(name_or_path):
        raise InputError("scenario", f"expected a built-in name or a TOML path, got {name_or_path!r}")
    builtin = str(name_or_path) in builtin_names()
    path = BUILTIN_DIR / f"{name_or_path}.toml" if builtin else Path(name_or_path)
    return path, str(name_or_path), builtin


def read_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> tuple[dict, str]:
    """The raw tables of a built-in scenario (by name) or a TOML file (by path), with dotted-key
    overrides applied, and the scenario's name.  Any model kind (see :func:`scenario_kind`).

    Every problem with the file (missing, a folder, unreadable, not UTF-8, not TOML) is an
    :class:`InputError` naming the file.
    """
    from workbench.readers import read_toml

    path, label, builtin = _locate(name_or_path)
    if not builtin and not os.path.lexists(path):
        raise InputError("scenario", f"{label!r} is neither a built-in ({', '.join(builtin_names())}) nor a file")
    try:
        raw = read_toml(path, label, what="scenario file", max_bytes=MAX_FILE_BYTES)
    except InputError:
        raise
    except ValueError as exc:  # e.g. an integer literal beyond Python's int-string limit (4300 digits)
        raise InputError(label, f"not valid TOML: {exc}") from None
    V.check_integers(raw, "")
    raw = apply_overrides(raw, dict(overrides or {}))
    name = raw.get("name", path.stem)
    return raw, name if isinstance(name, str) else path.stem


def scenario_kind(raw: dict) -> str:
    """The model kind a scenario names (``kind = "..."``; default the energetic swarm of Ch. 3)."""
    kind = raw.get("kind", DEFAULT_KIND)
    if not isinstance(kind, str):
        raise InputError("kind", f"expected a name, got {kind!r}")
    return kind


def load_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load an energetic-swarm scenario (built-in name or TOML path) and apply overrides.

    The scenario records where it came from (``origin``) and the overrides (provenance)."""
    overrides = dict(overrides or {})
    raw, name = read_scenario(name_or_path, overrides)
    path, label, builtin = _locate(name_or_path)
    scenario = from_dict(raw, name=name)
    return replace(scenario, origin=label if builtin else str(path), overrides=_items(overrides))


def _items(overrides: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple((ALIASES.get(k, k), v) for k, v in overrides.items())


def parse_set_options(items: list[str] | None, option: str = "--set") -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; VALUE is read as a TOML value (numbers, nan, inf, lists,
    strings) or else kept as text (an expression such as ``5*cos(t)``)."""
    result: dict[str, Any] = {}
    for item in items or []:
        if not isinstance(item, str) or "=" not in item:
            raise InputError(option, f"expected KEY=VALUE, got {item!r}")
        key, text = (s.strip() for s in item.split("=", 1))
        if not key:
            raise InputError(option, f"empty key in {item!r}")
        if not all(part.isidentifier() for part in key.split(".")):
            raise InputError(option, f"{key!r} is not a dotted scenario key")
        if any(c in text for c in "\n\r\x00"):
            raise InputError(ALIASES.get(key, key), "the value spans lines or holds a NUL character")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except (tomllib.TOMLDecodeError, RecursionError, MemoryError):
            value = text
        except ValueError:  # e.g. an integer beyond Python's int-string limit: refused as an expression
            value = text
        V.check_integers(value, ALIASES.get(key, key))
        result[ALIASES.get(key, key)] = value
    return result


def apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """Copy of ``raw`` with dotted keys set; an unknown key is an error naming it."""
    if not isinstance(raw, dict):
        raise InputError("scenario", "expected a table of sections")
    out = _deepcopy(raw)
    for dotted, value in overrides.items():
        if not isinstance(dotted, str) or not dotted:
            raise InputError("--set", f"bad key {dotted!r}")
        key = ALIASES.get(dotted, dotted)
        V.check_integers(value, key)
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            if p not in node and f"{p}" in _OPTIONAL_SECTIONS:
                node[p] = {}
            if not isinstance(node.get(p), dict):
                raise InputError(dotted, "unknown key")
            node = node[p]
        if parts[-1] not in node and not _optional_key(key):
            raise InputError(dotted, "unknown key")
        node[parts[-1]] = _deepcopy(value)
    return out


_OPTIONAL = {"allocation.u_max", "allocation.u_min", "allocation.u_max_transient", "allocation.t_transient", "allocation.solver",
             "allocation.method", "allocation.weights", "simulation.output_every", "simulation.integrator",
             "simulation.dt", "sliding.switching", "simulation.steady_state_fraction", "safety.threshold",
             "simulation.compile", "interaction.cutoff", "interaction.skin", "interaction.max_neighbours",
             "agents.count", "agents.seed", "name", "source", "dimension", "kind"}
_OPTIONAL_SECTIONS = {"allocation", "safety"}


def _optional_key(key: str) -> bool:
    return key in _OPTIONAL


def _deepcopy(d):
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


# --------------------------------------------------------------------------- validation
#: the dimensions the models, figures and thesis runs use (planar or spatial swarms)
DIMENSIONS = (2, 3)


def from_dict(raw: dict, name: str = "scenario") -> Scenario:
    """Validate raw TOML tables into a :class:`Scenario`; errors name the offending key."""
    if not isinstance(raw, dict):
        raise InputError("scenario", "expected a table of sections")
    V.check_integers(raw, "")
    if scenario_kind(raw) != DEFAULT_KIND:
        raise InputError("kind", f"this is a {scenario_kind(raw)!r} scenario, not an {DEFAULT_KIND!r} one")
    V.no_unknown_keys(raw, {"name", "kind", "source", "dimension", "interaction", "agents", "targets", "sliding",
                            "allocation", "simulation", "safety"}, "")
    for section in ("interaction", "agents", "targets", "sliding", "simulation"):
        if section not in raw:
            raise InputError(section, "missing section")
    agents_raw = V.table(raw["agents"], "agents")
    if "x0" not in agents_raw:
        raise InputError("agents.x0", "missing")
    x0 = agents_raw["x0"]
    if "count" in agents_raw:  # the generator: M agents drawn from a seed
        M = V.integer(agents_raw["count"], "agents.count", minimum=2)
        n = V.integer(raw.get("dimension", 2), "dimension")
        if n not in DIMENSIONS:
            raise InputError("dimension", f"must be 2 or 3, got {n}")
        agents_raw = _generate_agents(agents_raw, n, M)
    else:
        if not isinstance(x0, list) or not x0 or not isinstance(x0[0], list):
            raise InputError("agents.x0", "expected a list of M positions (or a table with agents.count)")
        n = V.integer(raw.get("dimension", len(x0[0])), "dimension")
        if n not in DIMENSIONS:
            raise InputError("dimension", f"must be 2 or 3, got {n}")
        M = len(x0)
        if M < 2:
            raise InputError("agents.x0", f"a swarm needs M >= 2 agents, got M = {M}")
    simulation = simulation_settings(V.table(raw["simulation"], "simulation"))
    check_run_size(simulation, M, n)
    interaction = _interaction(V.table(raw["interaction"], "interaction"))
    allocation = _allocation(V.table(raw.get("allocation", {}), "allocation"), M, simulation, n)
    parts = swarm_memory_parts(M, n, all_pairs=interaction.cutoff is None,
                               neighbours=interaction.max_neighbours if interaction.cutoff is not None else None,
                               reference_qp=allocation.strategy in (AllocationStrategy.QPOASES, AllocationStrategy.IPOPT),
                               full_weights=np.ndim(allocation.weights) == 2)
    check_swarm_memory(parts, run_memory_bytes(simulation.n_steps, simulation.output_every, M, n), M, n,
                       "agents.count" if "count" in agents_raw or "count" in V.table(raw["agents"], "agents")
                       else "agents.x0")
    scenario = Scenario(
        name=V.string(raw.get("name", name), "name"),
        source=V.string(raw.get("source", ""), "source"),
        dimension=n,
        interaction=interaction,
        agents=_agents(agents_raw, n, M, simulation),
        targets=_targets(V.table(raw["targets"], "targets"), n, simulation),
        sliding=_sliding(V.table(raw["sliding"], "sliding"), n),
        allocation=allocation,
        simulation=simulation,
        safety=_safety(V.table(raw.get("safety", {}), "safety"), interaction),
        raw=_deepcopy(raw),
    )
    return scenario


def _safety(r: dict, interaction: InteractionSettings) -> SafetySettings:
    V.no_unknown_keys(r, {"threshold"}, "safety")
    threshold = r.get("threshold")  # (read with .get: an optional key without a value, for defaults_read)
    if "threshold" in r:
        return SafetySettings(V.number(threshold, "safety.threshold", minimum=0, strict=True))
    from workbench.models.interaction import FAMILIES

    try:
        delta = FAMILIES[interaction.family.value]().balance_distance(interaction.parameters)
    except (ValueError, ZeroDivisionError):
        delta = math.nan
    if not (math.isfinite(delta) and delta > 0):
        raise InputError("safety.threshold", f"the {interaction.family.value} interaction has no balance distance "
                                             "(g_a = g_r nowhere); set safety.threshold")
    return SafetySettings(0.5 * delta, balance_distance=delta)


def _interaction(r: dict) -> InteractionSettings:
    family = V.choice(r.get("family", InteractionKind.INVERSE_POWER.value), "interaction.family", InteractionKind)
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
    out["x0"] = draw_points(r.get("x0"), "agents.x0", n, M, rng)
    out["v0"] = draw_points(r.get("v0"), "agents.v0", n, M, rng) if isinstance(r.get("v0"), dict) else r.get("v0")
    return out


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


def _agents(r: dict, n: int, M: int, sim: SimulationSettings) -> AgentSettings:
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
    disturbance = disturbance_table(r["disturbance"], "agents.disturbance", M, n, _horizon(sim))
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
    samples = _horizon(sim)
    for e in (*centre_t, T, J):
        e.check_finite(t=samples)
    # the sliding laws (110), (120), (129) use x̄_des', x̄_des'', T_des', J_des', J_des'' exactly
    for e in centre_t:
        e.check_derivatives(2, what="the centre law (110)", t=samples)
    T.check_derivatives(1, what="the temperature law (120)", t=samples)
    J.check_derivatives(2, what="the potential law (129)", t=samples)
    check_positive(T, "targets.T_des", samples)
    check_positive(J, "targets.J_des", samples)
    return TargetSettings(centre_t, T, J)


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


def _horizon(sim: SimulationSettings) -> np.ndarray:
    """The step times at which expressions are checked: every step start k·dt (k = 0 … N) when
    there are at most :data:`HORIZON_SAMPLES`, else that many step times spread evenly over
    [0, t_final] (always including 0 and t_final)."""
    N = sim.n_steps
    steps = np.arange(N + 1) if N + 1 <= HORIZON_SAMPLES else np.unique(np.round(np.linspace(0, N, HORIZON_SAMPLES)))
    return steps * sim.dt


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


def _bounds(r: dict, M: int, n: int):
    """``u_max`` (and ``u_min``): (u_max scalar, lower, upper); lower/upper per input or None (±u_max).

    One number and no u_min: the symmetric ±u_max (inf: no bound).  Otherwise each key is 1, M
    (per agent) or n·M (per input) finite numbers, u_min defaulting to −u_max, and
    u_min ≤ u_max input by input."""
    raw_max, raw_min = r.get("u_max", math.inf), r.get("u_min")
    scalar = isinstance(raw_max, (int, float)) and not isinstance(raw_max, bool)
    if raw_min is None and scalar:
        u_max = V.number(raw_max, "allocation.u_max", minimum=0, strict=True, allow_inf=True)
        return _capped(u_max, "allocation.u_max"), None, None
    if "u_max" not in r:
        raise InputError("allocation.u_max", "required with allocation.u_min (the box is u_min ≤ u ≤ u_max)")
    upper = V.per_input(raw_max, "allocation.u_max", M, n)
    lower = tuple(-v for v in upper) if raw_min is None else V.per_input(raw_min, "allocation.u_min", M, n)
    for key, values in (("allocation.u_max", upper), ("allocation.u_min", lower)):
        for v in values:
            _capped(abs(v), key)
    for i, (lo, hi) in enumerate(zip(lower, upper)):
        agent, axis = divmod(i, n)
        if lo > hi:
            raise InputError("allocation.u_min", f"u_min > u_max at input {i + 1} (agent {agent + 1}, axis "
                                                 f"{axis + 1}): {lo:g} > {hi:g}")
        if lo == hi:
            raise InputError("allocation.u_min", f"u_min = u_max = {lo:g} at input {i + 1} (agent {agent + 1}, axis "
                                                 f"{axis + 1}): the box needs u_min < u_max")
    return max(upper), lower, upper


def _capped(value: float, key: str) -> float:
    """A finite input bound must be at most :data:`~workbench.config.limits.MAX_INPUT_BOUND`
    (``inf`` is the documented 'no bound')."""
    if math.isfinite(value) and value > MAX_INPUT_BOUND:
        raise InputError(key, f"{value:g} is above the cap {MAX_INPUT_BOUND:g} on input bounds (a bound that large "
                              "never binds: use the pseudo-inverse (145), or inf for no bound)")
    return value


def _allocation(r: dict, M: int, sim: SimulationSettings, n: int = 2) -> AllocationSettings:
    V.no_unknown_keys(r, {"method", "u_max", "u_min", "u_max_transient", "t_transient", "solver", "weights"},
                      "allocation")
    method = V.choice(r.get("method", "pinv"), "allocation.method", AllocationMethod)
    u_max, lower, upper = _bounds(r, M, n)
    u_tr = r.get("u_max_transient")
    u_tr = None if u_tr is None else _capped(V.number(u_tr, "allocation.u_max_transient", minimum=0, strict=True,
                                                      allow_inf=True), "allocation.u_max_transient")
    t_tr = r.get("t_transient")
    t_tr = None if t_tr is None else V.number(t_tr, "allocation.t_transient", minimum=0)
    if u_tr is not None and t_tr is None:
        raise InputError("allocation.t_transient", "required when u_max_transient is set")
    if t_tr is not None and u_tr is None:
        raise InputError("allocation.t_transient", "has no effect without allocation.u_max_transient")
    if t_tr is not None and t_tr > sim.t_final:
        raise InputError("allocation.t_transient", f"{t_tr:g} is after t_final = {sim.t_final:g}")
    w = r.get("weights", 1.0)
    if isinstance(w, bool):
        raise InputError("allocation.weights", f"expected a number, a list or a matrix, got {w!r}")
    if isinstance(w, (int, float)) or (isinstance(w, list) and w and not isinstance(w[0], list)):
        W = V.vector(w, "allocation.weights", M, minimum=0, strict=True)  # w_ii: W diagonal, kept compact
    else:
        W = V.matrix(w, "allocation.weights", M, M)
        Wa = np.asarray(W)
        if not np.isfinite(Wa).all() or np.abs(Wa).max() > 1e150:
            raise InputError("allocation.weights", "entries must be finite and below 1e150")
        if not np.allclose(Wa, Wa.T) or np.linalg.eigvalsh(0.5 * (Wa + Wa.T)).min() <= 0:
            raise InputError("allocation.weights", "W of (144) must be symmetric positive definite")
    return AllocationSettings(method, u_max, u_tr, t_tr, V.choice(r.get("solver", "dual"), "allocation.solver", QPSolver), W,
                              lower, upper)


def simulation_settings(r: dict) -> SimulationSettings:
    """The ``[simulation]`` table of a scenario of any kind, validated (t_final a whole number of
    steps dt, the output stride, the integrator, the steady-state fraction, the compile mode)."""
    V.no_unknown_keys(r, {"t_final", "dt", "output_every", "integrator", "steady_state_fraction", "compile"},
                      "simulation")
    if "t_final" not in r:
        raise InputError("simulation.t_final", "missing")
    t_final = V.number(r["t_final"], "simulation.t_final", minimum=0, strict=True)
    dt = V.number(r.get("dt", 1e-3), "simulation.dt", minimum=0, strict=True)
    if dt > t_final:
        raise InputError("simulation.dt", f"must not exceed t_final = {t_final:g}")
    steps = t_final / dt
    if not math.isfinite(steps) or steps > MAX_STEPS:
        raise InputError("simulation.t_final", f"t_final/dt = {steps:.3g} steps; at most {MAX_STEPS:.0e} are accepted")
    N = round(steps)
    if abs(N * dt - t_final) > 1e-9 * max(1.0, t_final):
        lo, hi = math.floor(steps) * dt, math.ceil(steps) * dt
        raise InputError("simulation.t_final", f"{t_final:g} is not a multiple of dt = {dt:g} "
                                               f"({steps:.6g} steps); use t_final = {lo:.10g} or {hi:.10g}")
    every = V.integer(r.get("output_every", 10), "simulation.output_every", minimum=1)
    if every > N:
        raise InputError("simulation.output_every", f"{every} is more than the {N} steps of the run")
    frac = V.number(r.get("steady_state_fraction", 0.5), "simulation.steady_state_fraction", minimum=0)
    if frac >= 1:
        raise InputError("simulation.steady_state_fraction", "must be < 1")
    return SimulationSettings(t_final, dt, every, V.choice(r.get("integrator", "rk4"), "simulation.integrator", Integrator),
                              frac, V.choice(r.get("compile", Compile.AUTO.value), "simulation.compile", Compile))
