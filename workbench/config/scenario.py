"""Scenarios: frozen, validated settings of one energetic-swarm run, loaded from TOML.

A scenario file has the sections ``[interaction]``, ``[agents]``, ``[targets]``, ``[sliding]``,
``[allocation]`` and ``[simulation]`` (their settings and loaders: :mod:`workbench.config.sections`,
declared once with :mod:`workbench.config.schema`; the whole file: :data:`ENERGETIC`); every
parameter is explicit and the file names the thesis tables it comes from (``source``).  Built-in scenarios live in ``workbench/config/scenarios/``
(``data/scenarios/`` links there).  ``--set KEY=VALUE`` overrides use dotted keys
(``targets.T_des``) or the short aliases of :data:`ALIASES` (``T_des``, ``dt``, ``A`` ...).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from workbench._toml import tomllib
from workbench.config import validate as V
from workbench.config.limits import check_run_size, check_swarm_memory, run_memory_bytes, swarm_memory_parts
from workbench.config.schema import Derived, Setting, Table, text
from workbench.config.sections import (ALLOCATION, DRAWN_AGENTS, INTERACTION, SAFETY, SIMULATION, SLIDING, TARGETS,
                                       AgentSettings, AllocationSettings, InteractionSettings, SafetySettings,
                                       SimulationSettings, SlidingSettings, TargetSettings, agent_settings,
                                       allocation_settings, generate_agents, interaction_settings, safety_settings,
                                       simulation_settings, sliding_settings, target_settings)
from workbench.config.settings import AllocationStrategy, ModelKind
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
    safety: SafetySettings = SafetySettings(threshold=0.5)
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
    kind: ModelKind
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
DEFAULT_KIND = ModelKind.ENERGETIC_SWARM
#: the dimensions the models, figures and thesis runs use (planar or spatial swarms)
DIMENSIONS = (2, 3)


def _kind(kind, key, got):
    if not isinstance(kind, str):
        raise InputError(key, f"expected a name, got {kind!r}")
    known = {k.value: k for k in ModelKind}
    if kind not in known:
        raise InputError(key, f"unknown model kind {kind!r}; known: {', '.join(known)}")
    return known[kind]


def _dimension(value, key, got):
    n = V.integer(value, key)
    if n not in DIMENSIONS:
        raise InputError(key, f"must be 2 or 3, got {n}")
    return n


#: ``kind``: the model kind a scenario file names (every kind's)
KIND = Setting("kind", DEFAULT_KIND, check=_kind, doc="the model kind (systems.KINDS)")
#: ``name`` (default: the name the loader is given, the file's stem) and ``source`` (every kind's)
NAME = Setting("name", Derived(lambda got: got["name"], "the file's stem"), check=text())
SOURCE = Setting("source", "", check=text(), doc="the thesis tables and equations the numbers come from")
#: an energetic-swarm scenario file: its top-level keys and its tables
ENERGETIC = Table("", (NAME, KIND, SOURCE,
                       Setting("dimension", Derived(lambda got: len(got["x0"][0]) if "x0" in got else 2,
                                                    "the length of the agents.x0 positions; 2 with agents.count"),
                               check=_dimension)),
                  tables=(INTERACTION, DRAWN_AGENTS, TARGETS, SLIDING, ALLOCATION, SIMULATION, SAFETY))


def _locate(name_or_path) -> tuple[Path, str, bool]:
    """(path, label as given, is a built-in) of a scenario name or path."""
    if not isinstance(name_or_path, (str, Path)) or not str(name_or_path):
        raise InputError("scenario", f"expected a built-in name or a TOML path, got {name_or_path!r}")
    builtin = str(name_or_path) in builtin_names()
    path = BUILTIN_DIR / f"{name_or_path}.toml" if builtin else Path(name_or_path)
    return path, str(name_or_path), builtin


def read_scenario(name_or_path: str | Path, overrides: dict[str, Any] | None = None,
                  schema: Table | None = None) -> tuple[dict, str]:
    """The raw tables of a built-in scenario (by name) or a TOML file (by path), with dotted-key
    overrides applied (checked against ``schema``: :func:`apply_overrides`), and the scenario's
    name.  Any model kind (see :func:`scenario_kind`).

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
    raw = apply_overrides(raw, dict(overrides or {}), schema)
    name = raw.get("name", path.stem)
    return raw, name if isinstance(name, str) else path.stem


def scenario_kind(raw: dict) -> ModelKind:
    """The model kind a scenario names (``kind = "..."``; default the energetic swarm of Ch. 3)."""
    return ENERGETIC.value(raw, "kind")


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


def apply_overrides(raw: dict, overrides: dict[str, Any], schema: Table | None = None) -> dict:
    """Copy of ``raw`` with dotted keys set; an unknown key is an error naming it.  A key the file
    leaves out may be set when ``schema`` (default :data:`ENERGETIC`) declares it optional, a table
    it leaves out when the schema declares that table optional."""
    if not isinstance(raw, dict):
        raise InputError("scenario", "expected a table of sections")
    schema = ENERGETIC if schema is None else schema
    optional, optional_tables = schema.optional_keys(), schema.optional_tables()
    out = _deepcopy(raw)
    for dotted, value in overrides.items():
        if not isinstance(dotted, str) or not dotted:
            raise InputError("--set", f"bad key {dotted!r}")
        key = ALIASES.get(dotted, dotted)
        V.check_integers(value, key)
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            if p not in node and p in optional_tables:
                node[p] = {}
            if not isinstance(node.get(p), dict):
                raise InputError(dotted, "unknown key")
            node = node[p]
        if parts[-1] not in node and key not in optional:
            raise InputError(dotted, "unknown key")
        node[parts[-1]] = _deepcopy(value)
    return out


def _deepcopy(d):
    if isinstance(d, dict):
        return {k: _deepcopy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deepcopy(v) for v in d]
    return d


# --------------------------------------------------------------------------- validation
def _section(raw: dict, table: Table) -> dict:
    """The raw table ``table`` of a file (an empty one for an optional table the file leaves out)."""
    return V.table(raw.get(table.name, {}) if table.optional else raw[table.name], table.name)


def _swarm_size(raw: dict, agents_raw: dict) -> tuple[int, int, dict]:
    """(M, n, the [agents] table with x0 and v0 given): drawn with ``agents.count``, or the rows of x0."""
    x0 = agents_raw["x0"]
    if "count" in agents_raw:  # the generator: M agents drawn from a seed
        M = DRAWN_AGENTS.value(agents_raw, "count")
        n = ENERGETIC.value(raw, "dimension")
        return M, n, generate_agents(agents_raw, n, M)
    if not isinstance(x0, list) or not x0 or not isinstance(x0[0], list):
        raise InputError("agents.x0", "expected a list of M positions (or a table with agents.count)")
    n = ENERGETIC.value(raw, "dimension", {"x0": x0})
    M = len(x0)
    if M < 2:
        raise InputError("agents.x0", f"a swarm needs M >= 2 agents, got M = {M}")
    return M, n, agents_raw


def from_dict(raw: dict, name: str = "scenario") -> Scenario:
    """Validate raw TOML tables into a :class:`Scenario`; errors name the offending key."""
    if not isinstance(raw, dict):
        raise InputError("scenario", "expected a table of sections")
    V.check_integers(raw, "")
    kind = scenario_kind(raw)
    if kind is not DEFAULT_KIND:
        raise InputError("kind", f"this is a {kind.value!r} scenario, not an {DEFAULT_KIND.value!r} one")
    ENERGETIC.check_keys(raw)
    for table in ENERGETIC.tables:
        if not table.optional and table.name not in raw:
            raise InputError(table.name, "missing section")
    given_agents = V.table(raw["agents"], "agents")
    if "x0" not in given_agents:
        raise InputError("agents.x0", "missing")
    M, n, agents_raw = _swarm_size(raw, given_agents)
    simulation = simulation_settings(_section(raw, SIMULATION))
    check_run_size(simulation, M, n)
    interaction = interaction_settings(_section(raw, INTERACTION))
    allocation = allocation_settings(_section(raw, ALLOCATION), M, simulation, n)
    parts = swarm_memory_parts(M, n, all_pairs=interaction.cutoff is None,
                               neighbours=interaction.max_neighbours if interaction.cutoff is not None else None,
                               reference_qp=allocation.strategy in (AllocationStrategy.QPOASES, AllocationStrategy.IPOPT),
                               full_weights=np.ndim(allocation.weights) == 2)
    check_swarm_memory(parts, run_memory_bytes(simulation.n_steps, simulation.output_every, M, n), M, n,
                       "agents.count" if "count" in given_agents else "agents.x0")
    return Scenario(
        name=ENERGETIC.value(raw, "name", {"name": name}),
        source=ENERGETIC.value(raw, "source"),
        dimension=n,
        interaction=interaction,
        agents=agent_settings(agents_raw, n, M, simulation),
        targets=target_settings(_section(raw, TARGETS), n, simulation),
        sliding=sliding_settings(_section(raw, SLIDING), n),
        allocation=allocation,
        simulation=simulation,
        safety=safety_settings(_section(raw, SAFETY), interaction),
        raw=_deepcopy(raw),
    )
