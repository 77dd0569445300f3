"""The settings of a classic (Chapter 2) scenario, declared once (:mod:`workbench.config.schema`),
and :func:`load`, which validates a file's tables into a :class:`ClassicScenario`.

The tables: the top level (``name``, ``kind``, ``source``, ``dimension``), ``[agents]``
(:data:`AGENTS`), ``[simulation]`` (every kind's, :data:`workbench.config.sections.SIMULATION`),
``[interaction]`` (:data:`INTERACTION`, aggregation and foraging), ``[profile]`` (foraging;
its keys per :class:`ProfileKind`: :data:`PROFILE_SETTINGS`) and ``[formation]``
(:data:`FORMATION`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import casadi as ca
import numpy as np

from workbench import bounds as Bd
from workbench.config import validate as V
from workbench.config.expressions import TimeExpression, parse_expression
from workbench.config.scenario import NAME, SOURCE
from workbench.config.schema import Derived, Setting, Table, choice, matrix, number, setting, vector
from workbench.config.sections import POSITIVE, SEED, SIMULATION, SimulationSettings, disturbance_table, \
    draw_points, simulation_settings
from workbench.config.settings import Switching
from workbench.errors import InputError
from workbench.models import classic as C


class ClassicKind(str, Enum):
    """The classic model a scenario names (``kind = ...``)."""

    AGGREGATION = "aggregation"  # (1)-(22)
    FORAGING = "foraging"  # (35)-(41)
    FORMATION = "formation"  # (23)-(34)


class ClassicFamily(str, Enum):
    """``g`` of (1)/(35) (``interaction.family``; the models: :data:`workbench.models.classic.CLASSIC_FAMILIES`)."""

    GAUSSIAN = "gaussian"  # (2), bounded repulsion
    LINEAR_UNBOUNDED = "linear-unbounded"  # (18)-(19), unbounded repulsion


class ProfileKind(str, Enum):
    PLANE = "plane"  # (37)
    QUADRATIC = "quadratic"  # (38)
    GAUSSIAN = "gaussian"  # (41)
    EXPRESSION = "expression"  # σ(y) given as text


def named(enum_type):
    """A check: one of ``enum_type``'s spellings, as a string (``expected a string`` for another type)."""
    return lambda value, key, got: enum_type(V.string(value, key, allowed=tuple(m.value for m in enum_type)))


# --------------------------------------------------------------------------- [interaction]
@dataclass(frozen=True)
class ClassicInteraction:
    """``g`` of (1)/(35): family ``gaussian`` (2) with a, b, c, or ``linear-unbounded`` (18)-(19) with a, b, c1."""

    family: ClassicFamily = setting(ClassicFamily.GAUSSIAN, check=named(ClassicFamily), doc="g of (1)/(35)")
    values: tuple[tuple[str, float], ...] = field(kw_only=True)

    @property
    def parameters(self) -> dict[str, float]:
        return dict(self.values)

    def model(self):
        return C.CLASSIC_FAMILIES[self.family.value]()


_POSITIVE = number(**POSITIVE)
#: the parameters of each family: a, b, c > 0 of (2); a, b > 0 and c1 >= 0 (the private area) of (18)-(19)
FAMILY_PARAMETERS = {
    ClassicFamily.GAUSSIAN: (Setting("a", check=_POSITIVE), Setting("b", check=_POSITIVE),
                             Setting("c", check=_POSITIVE, unit="m²")),
    ClassicFamily.LINEAR_UNBOUNDED: (Setting("a", check=_POSITIVE), Setting("b", check=_POSITIVE),
                                     Setting("c1", check=number(minimum=0), unit="m", doc="private area (18)")),
}
INTERACTION = Table.of("interaction", ClassicInteraction)


def interaction_settings(r: dict) -> ClassicInteraction:
    family = INTERACTION.value(r, "family")
    params = FAMILY_PARAMETERS[family]
    table = INTERACTION.with_settings(*params, after="family")
    table.check_keys(r)
    values = {}
    for s in params:
        values[s.key] = table.value(r, s.key)
    if family is ClassicFamily.GAUSSIAN and not values["b"] > values["a"]:
        raise InputError("interaction.b", f"must exceed a = {values['a']:g} (got {values['b']:g}): with b <= a, "
                                          "(2) has no balance distance delta = sqrt(c ln(b/a)) (3)")
    return ClassicInteraction(family, values=tuple(values.items()))


# --------------------------------------------------------------------------- [profile]
#: ``profile.b_sigma`` (every profile but the expression) and the λ > 0 of (40) (quadratic)
B_SIGMA = Setting("b_sigma", 0.0, check=number(), doc="the offset of σ̄")
LAMBDA = Setting("lambda", 1e-3, check=number(**POSITIVE), doc="λ > 0 of (40)")


def _amplitudes(A, key, got):
    K = len(A) if isinstance(A, list) else 0
    if K < 1:
        raise InputError(key, "expected a list of K amplitudes, one per component of (41)")
    return V.vector(A, key, K)


#: the keys of each profile kind (``kind`` first; missing: ``profile.kind: missing; known: ...``)
PROFILE_SETTINGS = {
    ProfileKind.PLANE: (B_SIGMA, Setting("a_sigma", check=vector("n"), doc="(37)")),
    ProfileKind.QUADRATIC: (B_SIGMA, LAMBDA, Setting("A_sigma", check=number(nonzero=True), doc="(38)"),
                            Setting("c_sigma", check=vector("n"), unit="m")),
    ProfileKind.GAUSSIAN: (B_SIGMA, Setting("A_sigma", check=_amplitudes, doc="A^k of (41)"),
                           Setting("c_sigma", check=lambda v, key, got: V.matrix(v, key, len(got["A_sigma"]), got["n"]),
                                   unit="m"),
                           Setting("l_sigma", check=lambda v, key, got: V.vector(v, key, len(got["A_sigma"]), **POSITIVE))),
    ProfileKind.EXPRESSION: (Setting("sigma", doc="σ(y) in y1 … yn, parsed safely"),),
}
PROFILE_KIND = Setting("kind", check=named(ProfileKind))


@dataclass(frozen=True)
class ProfileSettings:
    """σ̄ of (35): kind and its numbers (see :class:`workbench.models.classic.Profile` subclasses).

    ``a_sigma`` (plane); ``A_sigma``, ``c_sigma`` (quadratic); ``components`` of
    ``(A^k, c^k, l^k)`` (gaussian); ``expression`` (expression); ``b_sigma`` for all but the
    expression; ``lam`` is the λ > 0 of (40).  The keys of each kind: :data:`PROFILE_SETTINGS`.
    """

    kind: ProfileKind
    b_sigma: float = B_SIGMA.default
    a_sigma: tuple[float, ...] = ()
    A_sigma: float = 0.0
    c_sigma: tuple[float, ...] = ()
    components: tuple[tuple[float, tuple[float, ...], float], ...] = ()
    expression: str = ""
    lam: float = LAMBDA.default

    def model(self, n: int):
        """``(Profile, parameter values)``."""
        if self.kind is ProfileKind.PLANE:
            return C.PlaneProfile(n), [*self.a_sigma, self.b_sigma]
        if self.kind is ProfileKind.QUADRATIC:
            return C.QuadraticProfile(n), [self.A_sigma, *self.c_sigma, self.b_sigma]
        if self.kind is ProfileKind.GAUSSIAN:
            vals = [v for A, c, l in self.components for v in (A, *c, l)]
            return C.GaussianProfile(n, len(self.components)), [*vals, self.b_sigma]
        y = ca.SX.sym("y", n)
        sigma = parse_expression(self.expression, profile_variables(y), "profile.sigma")
        return C.ExpressionProfile(y, sigma), []


def profile_variables(y) -> dict:
    """The names an expression profile may use: ``y1 … yn`` (components of the position)."""
    return {f"y{j + 1}": y[j] for j in range(y.shape[0])}


def profile_settings(r: dict, n: int) -> ProfileSettings:
    if "kind" not in r:
        raise InputError("profile.kind", f"missing; known: {', '.join(k.value for k in ProfileKind)}")
    kind = Table("profile", (PROFILE_KIND,)).value(r, "kind")
    v = Table("profile", (PROFILE_KIND, *PROFILE_SETTINGS[kind])).read(r, n=n)
    if kind is ProfileKind.PLANE:
        return ProfileSettings(kind, v["b_sigma"], a_sigma=v["a_sigma"])
    if kind is ProfileKind.QUADRATIC:
        return ProfileSettings(kind, v["b_sigma"], A_sigma=v["A_sigma"], c_sigma=v["c_sigma"], lam=v["lambda"])
    if kind is ProfileKind.GAUSSIAN:
        return ProfileSettings(kind, v["b_sigma"], components=tuple(zip(v["A_sigma"], v["c_sigma"], v["l_sigma"])))
    settings = ProfileSettings(kind, expression=v["sigma"])
    settings.model(n)  # parse now: an unknown name is an error at load time
    return settings


# --------------------------------------------------------------------------- [formation]
def _off_diagonal_positive(d: np.ndarray, key: str) -> tuple:
    if np.any(d[~np.eye(len(d), dtype=bool)] <= 0):
        raise InputError(key, "every desired distance d_ij (i != j) must be > 0")
    return tuple(map(tuple, d.tolist()))


def _distances(value, key, got):
    d = np.asarray(V.matrix(value, key, got["M"], got["M"]))
    if not np.allclose(d, d.T):
        raise InputError(key, "must be symmetric (d_ij = d_ji)")
    return _off_diagonal_positive(d, key)


def _shape(value, key, got):
    P = np.asarray(V.matrix(value, key, got["M"], got["n"]))
    return _off_diagonal_positive(np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2), key)


def _above_a(value, key, got):
    b = V.number(value, key, **POSITIVE)
    if not b > got["a"]:
        raise InputError(key, f"must exceed a = {got['a']:g}: the pair potentials need a balance distance (3)")
    return b


def _sliding_gain(got) -> float:
    """1.05 · max(k of (31), f̄ + M̄(J̄ + η)): the default switching gain of (30)."""
    mass, f_bar, J_bar, eta = got["mass"], got["f_bar"], got["J_bar"], got["eta"]
    return 1.05 * max(Bd.sliding_gain_31(min(mass), max(mass), f_bar, J_bar, eta),
                      Bd.sliding_gain(max(mass), f_bar, J_bar, eta))


def _layer(value, key, got):
    """eps: > 0 and wide enough for the fixed step (inside the layer s' = -k/(m eps) s)."""
    eps = V.number(value, key, **POSITIVE)
    k, m, dt = got["k"], min(got["mass"]), got["dt"]
    if got["switching"] is Switching.SATURATION and k * dt / (m * eps) > 2.5:
        raise InputError(key, f"boundary layer too thin for dt = {dt:g}: inside it s' = -k/(m eps) s, and "
                              f"k dt/(m eps) = {k * dt / (m * eps):.3g} > 2.5 makes the fixed-step "
                              f"integrator unstable; use eps >= {k * dt / (2.5 * m):.3g}")
    return eps


@dataclass(frozen=True)
class FormationSettings:
    """Formation (23)-(34): desired distances, pair potentials, plant and sliding-mode law.

    Attributes
    ----------
    d : tuple of tuples
        Desired distances d_ij (34), symmetric M × M (``formation.d``, or from ``formation.shape``).
    a, b : float
        Pair potentials ``J^ij`` (:class:`workbench.models.classic.FormationPotential`), b > a > 0.
    mass : tuple[float, ...]
        ``M_i = m_i I`` of (23), bounds (26): ``M̲ = min m``, ``M̄ = max m`` (``agents.mass``).
    disturbance : tuple of tuples of TimeExpression
        Unknown part ``f^u(t)`` per agent and axis (24), bounded by ``f_bar`` (25).
    f_bar, J_bar, eta : float
        (25), the bound on ``‖d/dt ∇J‖`` and η of the sliding condition.
    k : float
        Switching gain of (30); default ``1.05 · max(k of (31), f̄ + M̄(J̄ + η))``.
    switching : Switching
    eps : float
        Boundary-layer width for ``sat`` (and the reaching tolerance).
    damping : float
        Known part ``f^k = damping · ẋ`` (24).
    """

    d: tuple[tuple[float, ...], ...] = setting(None, check=_distances, unit="m", doc="d_ij of (34); or shape")
    a: float = setting(1.0, check=_POSITIVE)
    b: float = setting(math.e, check=_above_a)
    mass: tuple[float, ...] = field(kw_only=True)
    disturbance: tuple[tuple[TimeExpression, ...], ...] = setting(
        Derived(lambda got: ["0"] * got["n"], "no disturbance"),
        check=lambda v, key, got: disturbance_table(v, key, got["M"], got["n"]), doc="f^u(t) of (24)")
    f_bar: float = setting(0.0, check=number(minimum=0), doc="(25)")
    J_bar: float = setting(0.0, check=number(minimum=0), doc="bound on ‖d/dt ∇J‖")
    eta: float = setting(1.0, check=_POSITIVE, doc="η of the sliding condition")
    k: float = setting(Derived(_sliding_gain, "1.05 · max(k of (31), f̄ + M̄(J̄ + η))"), check=_POSITIVE)
    switching: Switching = setting(Switching.SATURATION, check=choice(Switching))
    eps: float = setting(1e-2, check=_layer, doc="the boundary layer of sat")
    damping: float = setting(0.0, check=number(minimum=0), doc="f^k = damping · ẋ (24)")

    def widths(self) -> list[float]:
        """``c_ij = d_ij² / ln(b/a)`` for i < j: the balance distance (3) of each pair is d_ij."""
        M = len(self.d)
        return [self.d[i][j] ** 2 / math.log(self.b / self.a) for i in range(M) for j in range(i + 1, M)]


FORMATION = Table.of("formation", FormationSettings).with_settings(
    Setting("shape", None, check=_shape, unit="m", doc="M desired positions: d_ij their distances"), after="d")


def formation_settings(r: dict, agents: dict, n: int, M: int, dt: float) -> FormationSettings:
    FORMATION.check_keys(r)
    if ("d" in r) == ("shape" in r):
        raise InputError("formation", "give exactly one of d (M x M desired distances) or shape (M desired positions)")
    mass = AGENTS.value(agents, "mass", {"M": M})
    given = "d" if "d" in r else "shape"
    table = FORMATION.without("shape" if given == "d" else "d")  # the one given fills d
    v = table.read(r, M=M, n=n, mass=mass, dt=dt)
    return table.make(FormationSettings, v, mass=mass, **({"d": v["shape"]} if given == "shape" else {}))


# --------------------------------------------------------------------------- the scenario
@dataclass(frozen=True)
class ClassicScenario:
    """One classic-model scenario, validated."""

    name: str
    kind: ClassicKind
    source: str
    dimension: int
    x0: tuple[tuple[float, ...], ...]
    v0: tuple[tuple[float, ...], ...] | None
    interaction: ClassicInteraction | None
    profile: ProfileSettings | None
    formation: FormationSettings | None
    simulation: SimulationSettings
    draw: dict | None = field(default=None, compare=False)  # the x0 spec for drawing more starts

    @property
    def M(self) -> int:
        return len(self.x0)


def _count(M, key, got):
    if isinstance(M, bool) or not isinstance(M, int) or not 2 <= M <= MAX_AGENTS:
        raise InputError(key, f"must be a whole number in [2, {MAX_AGENTS}], got {M!r}")
    return M


#: the most agents of a drawn classic swarm
MAX_AGENTS = 200
#: ``[agents]``: explicit positions x0 (or ``count`` drawn from a box/disc x0 with ``seed``), the
#: formation's velocities v0 and masses
AGENTS = Table("agents", (
    Setting("x0", unit="m", doc="M positions, or {box}/{disc} with count"),
    Setting("v0", Derived(lambda got: [[0.0] * got["n"]] * got["M"], "at rest"), check=matrix("M", "n"), unit="m/s",
            doc="formation only"),
    Setting("count", None, check=_count), SEED,
    Setting("mass", 1.0, check=vector("M", **POSITIVE), unit="kg", doc="m_i of (23), formation only")))
#: the dimensions a classic scenario may have: the models of Section 2.1 hold in any n ≥ 1; the
#: cap keeps a typo (``dimension = 1e6``) from building a graph of millions of states
MAX_DIMENSION = 3
DIMENSION = Setting("dimension", Derived(lambda got: len(got["x0"][0]) if "x0" in got else 2,
                                         "the length of the agents.x0 positions; 2 with agents.count"),
                    check=lambda v, key, got: V.integer(v, key, minimum=1, maximum=MAX_DIMENSION))
#: ``kind`` (a classic file names one of :class:`ClassicKind`)
KIND = Setting("kind", check=choice(ClassicKind))
#: the tables of each kind besides [agents] and [simulation]
KIND_TABLES = {ClassicKind.AGGREGATION: ("interaction",), ClassicKind.FORAGING: ("interaction", "profile"),
               ClassicKind.FORMATION: ("formation",)}
_PROFILE = Table("profile", ())  # its keys depend on its kind: PROFILE_SETTINGS


def file_table(kind: ClassicKind) -> Table:
    """The top level of a ``kind`` scenario file: its keys and its tables."""
    tables = {"interaction": INTERACTION, "profile": _PROFILE, "formation": FORMATION}
    return Table("", (NAME, KIND, SOURCE, DIMENSION),
                 tables=(AGENTS, SIMULATION, *(tables[t] for t in KIND_TABLES[kind])))


def _positions(agents: dict, raw: dict, top: Table):
    AGENTS.check_keys(agents)
    AGENTS.require(agents, ("x0",))
    if "count" in agents:
        M = AGENTS.value(agents, "count")
        seed = AGENTS.value(agents, "seed")
        n = top.value(raw, "dimension")
        pts = draw_points(agents["x0"], "agents.x0", n, M, np.random.default_rng(seed))
        return V.matrix(pts, "agents.x0", M, n), n, {"spec": agents["x0"], "seed": seed}
    x0 = agents["x0"]
    if not isinstance(x0, list) or not x0 or not isinstance(x0[0], list):
        raise InputError("agents.x0", "expected a list of M positions (or agents.count with a box/disc)")
    n = top.value(raw, "dimension", {"x0": x0})
    if len(x0) < 2:
        raise InputError("agents.x0", f"a swarm needs M >= 2 agents, got M = {len(x0)}")
    pts = V.matrix(x0, "agents.x0", len(x0), n)
    arr = np.asarray(pts)
    box = [[float(lo), float(hi)] for lo, hi in zip(arr.min(axis=0), arr.max(axis=0))]
    return pts, n, {"spec": {"box": box}, "seed": 0}


def load(raw: dict, name: str) -> ClassicScenario:
    """Validate the raw tables of an ``aggregation``, ``foraging`` or ``formation`` scenario."""
    V.check_integers(raw, "")
    kind = KIND.check(raw.get("kind"), "kind", {})
    top = file_table(kind)
    top.check_keys(raw)
    for t in top.tables:
        if t.name not in raw:
            raise InputError(t.name, "missing section")
    agents = V.table(raw["agents"], "agents")
    x0, n, draw = _positions(agents, raw, top)
    M = len(x0)
    v0 = None
    if kind is ClassicKind.FORMATION:
        v0 = AGENTS.value(agents, "v0", {"M": M, "n": n})
    elif "v0" in agents:
        raise InputError("agents.v0", f"the {kind.value} model (1)/(35) is first order: no velocities")
    sim = simulation_settings(V.table(raw["simulation"], "simulation"))
    has = KIND_TABLES[kind]
    interaction = interaction_settings(V.table(raw["interaction"], "interaction")) if "interaction" in has else None
    profile = profile_settings(V.table(raw["profile"], "profile"), n) if "profile" in has else None
    formation = formation_settings(V.table(raw["formation"], "formation"), agents, n, M, sim.dt) \
        if "formation" in has else None
    if interaction is not None and interaction.family is ClassicFamily.LINEAR_UNBOUNDED:
        X = np.asarray(x0)
        gap = np.linalg.norm(X[:, None] - X[None], axis=2)[np.triu_indices(M, 1)].min()
        if not gap > interaction.parameters["c1"]:
            raise InputError("agents.x0", f"two agents start {gap:.3g} apart, inside the private area c1 = "
                                          f"{interaction.parameters['c1']:g} of (18)-(19)")
    return ClassicScenario(top.value(raw, "name", {"name": name}), kind, top.value(raw, "source"), n,
                           x0, v0, interaction, profile, formation, sim, draw)
