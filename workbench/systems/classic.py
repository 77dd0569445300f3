"""The classic swarm models of Section 2.1 as engine systems: kinds ``aggregation``, ``formation``
and ``foraging`` (registered in :data:`workbench.systems.KINDS`).

- ``aggregation`` (1)-(22): state ``z = vec(x)`` (n·M), ``u`` of size 0, ``ż`` = (1) with the
  Gaussian (2) (bounds (6), (7), (15)) or the unbounded-repulsion class (18)-(19) (bound (22)).
- ``foraging`` (35)-(41): ``ż`` = (35) with a profile ``plane`` (37), ``quadratic`` (38),
  ``gaussian`` (41) or ``expression`` (σ(y) as text in ``y1 … yn``, parsed safely); bounds (6)-(7)
  for the plane (a uniform field leaves the errors ``x_i - x̄`` unchanged), r_1 (40) for the
  quadratic.
- ``formation`` (23)-(34): ``z = [vec(x); vec(ẋ)]``, the sliding-mode law (30) evaluated inside
  the dynamics (continuous feedback, no allocator); reaching time (32).

Every run is one :meth:`~workbench.simulation.engine.Engine.run_window`.  :class:`ClassicLoop` sets
the engine up once, so many initial conditions (the bound checks over random starts) share one
step Function.  Results: :class:`ClassicResult` writes ``agents.csv`` (long format), ``swarm.csv``
and ``summary.json`` with ``"bounds"``: each analytic bound next to the value measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path

import casadi as ca
import numpy as np

from workbench import bounds as Bd
from workbench.config import validate as V
from workbench.config.expressions import TimeExpression, parse_expression
from workbench.config.sections import SimulationSettings, disturbance_table, draw_points, simulation_settings
from workbench.config.settings import Compile, Switching
from workbench.control.formation import formation_input, sliding_surface
from workbench.errors import InputError
from workbench.io import atomic_write_csv, atomic_write_json
from workbench.results import agents_long_frame, axis_names, format_number, html_table, text_summary
from workbench.models import classic as C
from workbench.simulation.engine import BoundSchedule, Engine, EngineOptions, System
from workbench.simulation.jit_policy import for_run
from workbench.simulation.separation import closest_pair_sx, separation_function
from workbench.status import RunStatus

__all__ = ["ClassicKind", "ProfileKind", "ClassicInteraction", "ProfileSettings", "FormationSettings",
           "ClassicScenario", "ClassicLoop", "ClassicResult", "load", "simulate", "initial_conditions",
           "profile_values", "build", "measure_bounds", "safety_threshold"]


class ClassicKind(str, Enum):
    AGGREGATION = "aggregation"
    FORAGING = "foraging"
    FORMATION = "formation"


class ProfileKind(str, Enum):
    PLANE = "plane"  # (37)
    QUADRATIC = "quadratic"  # (38)
    GAUSSIAN = "gaussian"  # (41)
    EXPRESSION = "expression"  # σ(y) given as text


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class ClassicInteraction:
    """``g`` of (1)/(35): family ``gaussian`` (2) with a, b, c, or ``linear-unbounded`` (18)-(19) with a, b, c1."""

    family: str
    values: tuple[tuple[str, float], ...]

    @property
    def parameters(self) -> dict[str, float]:
        return dict(self.values)

    def model(self):
        return C.CLASSIC_FAMILIES[self.family]()


@dataclass(frozen=True)
class ProfileSettings:
    """σ̄ of (35): kind and its numbers (see :class:`workbench.models.classic.Profile` subclasses).

    ``a_sigma`` (plane); ``A_sigma``, ``c_sigma`` (quadratic); ``components`` of
    ``(A^k, c^k, l^k)`` (gaussian); ``expression`` (expression); ``b_sigma`` for all but the
    expression; ``lam`` is the λ > 0 of (40).
    """

    kind: ProfileKind
    b_sigma: float = 0.0
    a_sigma: tuple[float, ...] = ()
    A_sigma: float = 0.0
    c_sigma: tuple[float, ...] = ()
    components: tuple[tuple[float, tuple[float, ...], float], ...] = ()
    expression: str = ""
    lam: float = 1e-3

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


@dataclass(frozen=True)
class FormationSettings:
    """Formation (23)-(34): desired distances, pair potentials, plant and sliding-mode law.

    Attributes
    ----------
    d : tuple of tuples
        Desired distances d_ij (34), symmetric M × M.
    a, b : float
        Pair potentials ``J^ij`` (:class:`workbench.models.classic.FormationPotential`), b > a > 0.
    mass : tuple[float, ...]
        ``M_i = m_i I`` of (23), bounds (26): ``M̲ = min m``, ``M̄ = max m``.
    damping : float
        Known part ``f^k = damping · ẋ`` (24).
    disturbance : tuple of tuples of TimeExpression
        Unknown part ``f^u(t)`` per agent and axis (24), bounded by ``f_bar`` (25).
    f_bar, J_bar, eta : float
        (25), the bound on ``‖d/dt ∇J‖`` and η of the sliding condition.
    k : float
        Switching gain of (30); default ``1.05 · max(k of (31), f̄ + M̄(J̄ + η))``.
    switching : Switching
    eps : float
        Boundary-layer width for ``sat`` (and the reaching tolerance).
    """

    d: tuple[tuple[float, ...], ...]
    a: float
    b: float
    mass: tuple[float, ...]
    damping: float
    disturbance: tuple[tuple[TimeExpression, ...], ...]
    f_bar: float
    J_bar: float
    eta: float
    k: float
    switching: Switching
    eps: float

    def widths(self) -> list[float]:
        """``c_ij = d_ij² / ln(b/a)`` for i < j: the balance distance (3) of each pair is d_ij."""
        M = len(self.d)
        return [self.d[i][j] ** 2 / math.log(self.b / self.a) for i in range(M) for j in range(i + 1, M)]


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


# --------------------------------------------------------------------------- loading
_FAMILY_KEYS = {"gaussian": ("a", "b", "c"), "linear-unbounded": ("a", "b", "c1")}


def load(raw: dict, name: str) -> ClassicScenario:
    """Validate the raw tables of an ``aggregation``, ``foraging`` or ``formation`` scenario."""
    V.check_integers(raw, "")
    kind = V.choice(raw.get("kind"), "kind", ClassicKind)
    sections = {"aggregation": {"interaction"}, "foraging": {"interaction", "profile"}, "formation": {"formation"}}[kind.value]
    V.no_unknown_keys(raw, {"name", "kind", "source", "dimension", "agents", "simulation", *sections}, "")
    for s in ("agents", "simulation", *sections):
        if s not in raw:
            raise InputError(s, "missing section")
    agents = V.table(raw["agents"], "agents")
    x0, n, draw = _positions(agents, raw)
    M = len(x0)
    v0 = None
    if kind is ClassicKind.FORMATION:
        v0 = V.matrix(agents.get("v0", [[0.0] * n] * M), "agents.v0", M, n)
    elif "v0" in agents:
        raise InputError("agents.v0", f"the {kind.value} model (1)/(35) is first order: no velocities")
    sim = simulation_settings(V.table(raw["simulation"], "simulation"))
    interaction = _interaction(V.table(raw["interaction"], "interaction")) if "interaction" in sections else None
    profile = _profile(V.table(raw["profile"], "profile"), n) if "profile" in sections else None
    formation = _formation(V.table(raw["formation"], "formation"), agents, n, M, sim.dt) \
        if kind is ClassicKind.FORMATION else None
    if interaction is not None and interaction.family == "linear-unbounded":
        X = np.asarray(x0)
        gap = np.linalg.norm(X[:, None] - X[None], axis=2)[np.triu_indices(M, 1)].min()
        if not gap > interaction.parameters["c1"]:
            raise InputError("agents.x0", f"two agents start {gap:.3g} apart, inside the private area c1 = "
                                          f"{interaction.parameters['c1']:g} of (18)-(19)")
    return ClassicScenario(V.string(raw.get("name", name), "name"), kind, V.string(raw.get("source", ""), "source"), n,
                           x0, v0, interaction, profile, formation, sim, draw)


#: the dimensions a classic scenario may have: the models of Section 2.1 hold in any n ≥ 1; the
#: cap keeps a typo (``dimension = 1e6``) from building a graph of millions of states
MAX_DIMENSION = 3


def _dimension(raw: dict, default) -> int:
    """``dimension``: a whole number 1 … :data:`MAX_DIMENSION` (as Chapter 3's scenarios: 2.5 is
    an error, not 2)."""
    return V.integer(raw.get("dimension", default), "dimension", minimum=1, maximum=MAX_DIMENSION)


def _positions(agents: dict, raw: dict):
    allowed = {"x0", "v0", "count", "seed", "mass"}
    V.no_unknown_keys(agents, allowed, "agents")
    if "x0" not in agents:
        raise InputError("agents.x0", "missing")
    if "count" in agents:
        M = agents["count"]
        if isinstance(M, bool) or not isinstance(M, int) or not 2 <= M <= 200:
            raise InputError("agents.count", f"must be a whole number in [2, 200], got {M!r}")
        seed = agents.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError("agents.seed", f"must be a whole number >= 0, got {seed!r}")
        n = _dimension(raw, 2)
        pts = draw_points(agents["x0"], "agents.x0", n, M, np.random.default_rng(seed))
        return V.matrix(pts, "agents.x0", M, n), n, {"spec": agents["x0"], "seed": seed}
    x0 = agents["x0"]
    if not isinstance(x0, list) or not x0 or not isinstance(x0[0], list):
        raise InputError("agents.x0", "expected a list of M positions (or agents.count with a box/disc)")
    n = _dimension(raw, len(x0[0]))
    if len(x0) < 2:
        raise InputError("agents.x0", f"a swarm needs M >= 2 agents, got M = {len(x0)}")
    pts = V.matrix(x0, "agents.x0", len(x0), n)
    arr = np.asarray(pts)
    box = [[float(lo), float(hi)] for lo, hi in zip(arr.min(axis=0), arr.max(axis=0))]
    return pts, n, {"spec": {"box": box}, "seed": 0}


def _interaction(r: dict) -> ClassicInteraction:
    family = V.string(r.get("family", "gaussian"), "interaction.family", allowed=tuple(_FAMILY_KEYS))
    names = _FAMILY_KEYS[family]
    V.no_unknown_keys(r, {"family", *names}, "interaction")
    values = {}
    for k in names:
        if k not in r:
            raise InputError(f"interaction.{k}", "missing")
        values[k] = V.number(r[k], f"interaction.{k}", minimum=0, strict=k != "c1")
    if family == "gaussian" and not values["b"] > values["a"]:
        raise InputError("interaction.b", f"must exceed a = {values['a']:g} (got {values['b']:g}): with b <= a, "
                                          "(2) has no balance distance delta = sqrt(c ln(b/a)) (3)")
    return ClassicInteraction(family, tuple(values.items()))


_PROFILE_KEYS = {"plane": {"a_sigma", "b_sigma"}, "quadratic": {"A_sigma", "c_sigma", "b_sigma", "lambda"},
                 "gaussian": {"A_sigma", "c_sigma", "l_sigma", "b_sigma"}, "expression": {"sigma"}}


def _profile(r: dict, n: int) -> ProfileSettings:
    if "kind" not in r:
        raise InputError("profile.kind", f"missing; known: {', '.join(_PROFILE_KEYS)}")
    kind = V.string(r["kind"], "profile.kind", allowed=tuple(_PROFILE_KEYS))
    V.no_unknown_keys(r, {"kind", *_PROFILE_KEYS[kind]}, "profile")
    b = V.number(r.get("b_sigma", 0.0), "profile.b_sigma")

    def need(key: str):
        if key not in r:
            raise InputError(f"profile.{key}", "missing")
        return r[key]

    if kind == "plane":
        return ProfileSettings(ProfileKind.PLANE, b, a_sigma=V.vector(need("a_sigma"), "profile.a_sigma", n))
    if kind == "quadratic":
        lam = V.number(r.get("lambda", 1e-3), "profile.lambda", minimum=0, strict=True)
        return ProfileSettings(ProfileKind.QUADRATIC, b, A_sigma=V.number(need("A_sigma"), "profile.A_sigma", nonzero=True),
                               c_sigma=V.vector(need("c_sigma"), "profile.c_sigma", n), lam=lam)
    if kind == "gaussian":
        A = need("A_sigma")
        K = len(A) if isinstance(A, list) else 0
        if K < 1:
            raise InputError("profile.A_sigma", "expected a list of K amplitudes, one per component of (41)")
        A = V.vector(A, "profile.A_sigma", K)
        c = V.matrix(need("c_sigma"), "profile.c_sigma", K, n)
        l = V.vector(need("l_sigma"), "profile.l_sigma", K, minimum=0, strict=True)  # noqa: E741
        return ProfileSettings(ProfileKind.GAUSSIAN, b, components=tuple(zip(A, c, l)))
    settings = ProfileSettings(ProfileKind.EXPRESSION, expression=need("sigma"))
    settings.model(n)  # parse now: an unknown name is an error at load time
    return settings


def _formation(r: dict, agents: dict, n: int, M: int, raw_dt) -> FormationSettings:
    V.no_unknown_keys(r, {"d", "shape", "a", "b", "damping", "disturbance", "f_bar", "J_bar", "eta", "k", "switching",
                          "eps"}, "formation")
    if ("d" in r) == ("shape" in r):
        raise InputError("formation", "give exactly one of d (M x M desired distances) or shape (M desired positions)")
    if "shape" in r:
        P = np.asarray(V.matrix(r["shape"], "formation.shape", M, n))
        d = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
        key = "formation.shape"
    else:
        d = np.asarray(V.matrix(r["d"], "formation.d", M, M))
        key = "formation.d"
        if not np.allclose(d, d.T):
            raise InputError("formation.d", "must be symmetric (d_ij = d_ji)")
    off = d[~np.eye(M, dtype=bool)]
    if np.any(off <= 0):
        raise InputError(key, "every desired distance d_ij (i != j) must be > 0")
    a = V.number(r.get("a", 1.0), "formation.a", minimum=0, strict=True)
    b = V.number(r.get("b", math.e), "formation.b", minimum=0, strict=True)
    if not b > a:
        raise InputError("formation.b", f"must exceed a = {a:g}: the pair potentials need a balance distance (3)")
    mass = V.vector(agents.get("mass", 1.0), "agents.mass", M, minimum=0, strict=True)
    dist = disturbance_table(r.get("disturbance", ["0"] * n), "formation.disturbance", M, n)
    f_bar = V.number(r.get("f_bar", 0.0), "formation.f_bar", minimum=0)
    J_bar = V.number(r.get("J_bar", 0.0), "formation.J_bar", minimum=0)
    eta = V.number(r.get("eta", 1.0), "formation.eta", minimum=0, strict=True)
    k_min = max(Bd.sliding_gain_31(min(mass), max(mass), f_bar, J_bar, eta), Bd.sliding_gain(max(mass), f_bar, J_bar, eta))
    k = V.number(r.get("k", 1.05 * k_min), "formation.k", minimum=0, strict=True)
    switching = V.choice(r.get("switching", "sat"), "formation.switching", Switching)
    eps = V.number(r.get("eps", 1e-2), "formation.eps", minimum=0, strict=True)
    dt = V.number(raw_dt, "simulation.dt", minimum=0, strict=True)
    if switching is Switching.SATURATION and k * dt / (min(mass) * eps) > 2.5:
        raise InputError("formation.eps", f"boundary layer too thin for dt = {dt:g}: inside it s' = -k/(m eps) s, and "
                                          f"k dt/(m eps) = {k * dt / (min(mass) * eps):.3g} > 2.5 makes the fixed-step "
                                          f"integrator unstable; use eps >= {k * dt / (2.5 * min(mass)):.3g}")
    return FormationSettings(tuple(map(tuple, d.tolist())), a, b, mass, V.number(r.get("damping", 0.0), "formation.damping",
                                                                                minimum=0),
                             dist, f_bar, J_bar, eta, k, switching, eps)


# --------------------------------------------------------------------------- systems
@dataclass(frozen=True)
class ClassicSystem:
    """A classic scenario as an engine System, with the Functions its measurements need.

    ``outputs(z, t, p)`` gives ``(centre, e_norms, extra)`` where ``extra`` is the centre velocity
    (36) for foraging, and ``‖s_i‖_∞`` per agent for the formation, empty otherwise.
    """

    system: System
    outputs: ca.Function
    z0: np.ndarray
    n: int
    M: int
    order: int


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
    extra = ca.SX.zeros(0, 1)
    if sc.kind is ClassicKind.AGGREGATION:
        xdot = C.aggregation_velocity(x, fam, [fp[i] for i in range(len(names))])
        p = fp
    else:
        prof, prof_vals = sc.profile.model(n)
        pp = ca.SX.sym("sigma", len(prof_vals))
        xdot = C.foraging_velocity(x, prof, pp, fam, [fp[i] for i in range(len(names))])
        extra = -ca.sum2(C.profile_gradients(x, prof, pp)) / M  # (36)
        p = ca.vertcat(fp, pp)
        p_vals = p_vals + list(prof_vals)
    dyn = ca.Function("classic_dynamics", [z, u, t, p], [ca.vec(xdot)], ["z", "u", "t", "p"], ["zdot"])
    xb = C.centre(x)
    e = ca.sqrt(ca.sum1((x - xb) ** 2)).T
    outputs = ca.Function("outputs", [z, t, p], [xb, e, extra], ["z", "t", "p"], ["centre", "e", "extra"])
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
    # measurements: centre, ‖x_i - x̄‖, max_j |s_ij| per agent, then ‖d/dt ∇_{x_i} J‖ and ‖f^u_i‖
    xb = C.centre(x)
    e = ca.sqrt(ca.sum1((x - xb) ** 2)).T
    s_inf = ca.vertcat(*[ca.mmax(ca.fabs(s[:, i])) for i in range(M)])
    grad_dot = ca.reshape(ca.mtimes(ca.jacobian(ca.vec(grad), z[: n * M]), ca.vec(v)), n, M)
    extra = ca.vertcat(s_inf, ca.sqrt(ca.sum1(grad_dot**2)).T, ca.sqrt(ca.sum1(fu**2)).T,
                       ca.sqrt(ca.sum1(s**2)).T)
    outputs = ca.Function("outputs", [z, t, p], [xb, e, extra], ["z", "t", "p"], ["centre", "e", "extra"])
    z0 = np.concatenate([np.asarray(sc.x0, float).ravel(), np.asarray(sc.v0, float).ravel()])
    return ClassicSystem(System(sc.name, dyn, np.asarray(p_vals, float), separation=_separation(z, p, n, M)),
                         outputs, z0, n, M, 2)


def _separation(z, p, n: int, M: int):
    """The closest approach of the agents (positions: the first n·M states) for the step's log."""
    return separation_function(ca.SX, z.numel(), p.numel(), [lambda zz, pp: closest_pair_sx(ca.reshape(zz[: n * M], n, M))])


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ClassicResult:
    """One run of a classic model.

    Attributes
    ----------
    t : ndarray (K,)
    x : ndarray (K, M, n)
    v : ndarray (K, M, n) or None
        Velocities (formation only).
    centre : ndarray (K, n)
    e : ndarray (K, M)
        ``‖x_i - x̄‖``.
    extra : ndarray (K, ·)
        Model-specific rows of :class:`ClassicSystem` ``outputs``.
    bounds : dict
        Each analytic bound next to its measured value (see :meth:`summary`).
    step_t, step_min_distance, step_min_pair : ndarray (n_steps,), (n_steps,), (n_steps, 2), optional
        The closest approach of two agents at every step (the step log's reduction) and its pair.
    """

    scenario: str
    kind: ClassicKind
    n: int
    M: int
    dt: float
    t_final: float
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray | None
    centre: np.ndarray
    e: np.ndarray
    extra: np.ndarray
    bounds: dict
    status: RunStatus
    message: str
    wall_time_s: float
    settings: ClassicScenario = field(repr=False)
    step_t: np.ndarray | None = field(default=None, repr=False)
    step_min_distance: np.ndarray | None = field(default=None, repr=False)
    step_min_pair: np.ndarray | None = field(default=None, repr=False)

    @property
    def completed(self) -> bool:
        return self.status.finished

    def _headline(self) -> list[tuple[str, str]]:
        """(name, value) rows for the repr and the HTML table: status, sizes, closest approach and
        each analytic bound's numbers."""
        rows = [("status", self.status.value + (f" ({self.message[:120]})" if self.message else "")),
                ("agents", f"M = {self.M}, n = {self.n}"),
                ("run", f"t_final = {format_number(self.t_final)} s, dt = {format_number(self.dt)} s, "
                        f"{len(self.t)} rows, wall {format_number(self.wall_time_s, '.3g')} s")]
        if self.step_min_distance is not None and np.size(self.step_min_distance):
            k = int(np.nanargmin(self.step_min_distance))
            rows.append(("closest approach", f"{format_number(self.step_min_distance[k])} at t = "
                                             f"{format_number(self.step_t[k])} s"))
        for name, value in self.bounds.items():
            if isinstance(value, dict):
                value = ", ".join(f"{k} {format_number(v)}" for k, v in value.items()
                                  if isinstance(v, (int, float, np.floating)) and not isinstance(v, bool))
            elif isinstance(value, (float, np.floating)):
                value = format_number(value)
            rows.append((name, str(value)[:160]))
        return rows

    def __repr__(self) -> str:
        return text_summary(f"ClassicResult {self.scenario} ({self.kind.value})",
                            [f"{name}: {value}" for name, value in self._headline()])

    def _repr_html_(self) -> str:
        return html_table(self._headline(), header=("", "value"),
                          caption=f"ClassicResult {self.scenario} ({self.kind.value})")

    def safety(self):
        """The closest approach at every step (:func:`workbench.diagnostics.full_rate_safety`) at
        :func:`safety_threshold`."""
        from workbench.diagnostics import full_rate_safety, safety_report

        if not len(self.t):
            return None
        th = safety_threshold(self.settings)
        if self.step_min_distance is not None and np.isfinite(self.step_min_distance).any():
            return full_rate_safety(self.step_t, self.step_min_distance, self.step_min_pair, self.t, self.x, th)
        return safety_report(self.t, self.x, th)

    def warnings(self) -> list:
        """INCOMPLETE (the run did not reach t_final) and NEAR_COLLISION (two agents closer than
        :func:`safety_threshold`), as :class:`~workbench.run_warnings.RunWarning`."""
        from workbench.run_warnings import RunWarning, WarningCode

        out = []
        if not self.completed:
            out.append(RunWarning(WarningCode.INCOMPLETE, f"run {self.status.value}: {self.message}"))
        rep = self.safety()
        w = rep.warning("agents") if rep is not None else None
        if w is not None:
            out.append(w)
        return out

    @property
    def radius(self) -> np.ndarray:
        """``max_i ‖x_i - x̄‖`` per row (the size of the ball (5) the swarm occupies)."""
        return self.e.max(axis=1)

    @property
    def e_rms(self) -> np.ndarray:
        """``sqrt(1/M Σ ‖e_i‖²)`` per row, as in (22)."""
        return np.sqrt(np.mean(self.e**2, axis=1))

    def distances(self) -> np.ndarray:
        """Pair distances ``‖x_i - x_j‖`` (K, M, M)."""
        return np.linalg.norm(self.x[:, :, None, :] - self.x[:, None, :, :], axis=3)

    @property
    def distance_error(self) -> np.ndarray:
        """``max_{i<j} |‖x_i - x_j‖ - d_ij| / d_ij`` per row: the relative error of the desired
        distances (34) of a formation run."""
        if self.settings.formation is None:
            raise ValueError(f"the distance error (34) is a formation's, not a {self.kind.value} run's")
        d = np.asarray(self.settings.formation.d, float)
        iu = np.triu_indices(d.shape[0], 1)
        return np.max(np.abs(self.distances()[:, iu[0], iu[1]] - d[iu]) / d[iu], axis=1)

    @property
    def s_inf(self) -> np.ndarray:
        """``max_ij |s_ij|`` per row: the largest component of the sliding variables (27) of a
        formation run (the first M rows of ``extra``)."""
        if self.settings.formation is None:
            raise ValueError(f"the sliding variables (27) are a formation's, not a {self.kind.value} run's")
        return self.extra[:, : self.M].max(axis=1)

    def profile_field(self, resolution: int = 120, margin: float = 1.0):
        """σ̄ of a foraging run's profile (35) on a ``resolution`` × ``resolution`` grid of the plane
        over every position of the run, widened by ``margin`` on each side: ``(gx, gy, sigma)``,
        the data of the contour plot (the first two coordinates; :func:`profile_values`)."""
        if self.settings.profile is None:
            raise ValueError(f"a {self.kind.value} run has no profile σ̄ (35)")
        lo = self.x[..., :2].reshape(-1, 2).min(axis=0) - margin
        hi = self.x[..., :2].reshape(-1, 2).max(axis=0) + margin
        gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], resolution), np.linspace(lo[1], hi[1], resolution))
        sigma = profile_values(self.settings, np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
        return gx, gy, sigma

    def summary(self, provenance: dict | None = None) -> dict:
        """``summary.json``: the run, ``bounds``, ``safety`` (closest approach at every step),
        ``warnings``, and the ``provenance`` given (:func:`workbench.provenance.source_provenance`;
        the version always)."""
        from workbench import __version__
        from workbench.run_warnings import warnings_document

        rep = self.safety()
        out = {"scenario": self.scenario, "kind": self.kind.value, "M": self.M, "n": self.n, "dt": self.dt,
               "t_final": self.t_final, "status": self.status.value, "message": self.message,
               "bounds": _clean(self.bounds), "centre_final": self.centre[-1].tolist(),
               "wall_time_s": self.wall_time_s, "safety": None if rep is None else _clean(rep.to_dict()),
               "warnings": warnings_document(self.warnings()), "workbench_version": __version__}
        out.update(provenance or {})
        return out

    def swarm_frame(self):
        import pandas as pd

        axes = axis_names(self.n)
        data = {"t": self.t}
        for j, a in enumerate(axes):
            data[f"{a}bar"] = self.centre[:, j]
        data["radius"] = self.radius
        data["e_rms"] = self.e_rms
        if self.kind is ClassicKind.FORAGING:
            for j, a in enumerate(axes):
                data[f"v{a}bar_36"] = self.extra[:, j]
        if self.kind is ClassicKind.FORMATION:
            M = self.M
            data["s_inf"] = self.s_inf
            data["grad_J_dot_max"] = self.extra[:, M : 2 * M].max(axis=1)
            data["distance_error_rel_max"] = self.distance_error
        return pd.DataFrame(data)

    def agents_frame(self):
        return agents_long_frame(self.t, self.x, self.v)

    def write(self, folder: str | Path, provenance: dict | None = None) -> None:
        """``agents.csv`` (long: t, agent, positions[, velocities]), ``swarm.csv``, ``summary.json``."""
        folder = Path(folder)
        atomic_write_csv(folder / "swarm.csv", self.swarm_frame())
        atomic_write_csv(folder / "agents.csv", self.agents_frame())
        atomic_write_json(folder / "summary.json", self.summary(provenance))


def safety_threshold(sc: ClassicScenario) -> float:
    """The distance under which two agents of a Chapter 2 scenario count as a near collision (the
    ``safety.threshold`` of ``summary.json``), as Chapter 3's default: half the balance distance δ
    of the pair interaction, ``g_a(δ) = g_r(δ)`` -- δ = sqrt(c ln(b/a)) for the Gaussian (2)-(3),
    δ = c1 + sqrt(b/a) for (18)-(19) -- and never less than the private-area radius c1 of
    (18)-(19); for the formation, half the smallest desired distance d_ij (34), the balance
    distance of its pair potentials."""
    if sc.kind is ClassicKind.FORMATION:
        d = np.asarray(sc.formation.d, float)
        return 0.5 * float(d[~np.eye(len(d), dtype=bool)].min())
    g = sc.interaction.parameters
    delta = float(sc.interaction.model().balance_distance(g))
    return max(0.5 * delta, float(g.get("c1", 0.0)))


def _clean(d):
    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_clean(v) for v in d]
    if isinstance(d, (float, np.floating)):
        return float(d) if np.isfinite(d) else None
    if isinstance(d, np.integer):
        return int(d)
    return d


def _settle_time(t: np.ndarray, ok: np.ndarray) -> float | None:
    """The first row time from which ``ok`` holds to the end (None if it does not hold at the end)."""
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[0]) if bad.size == 0 else float(t[bad[-1] + 1])


# --------------------------------------------------------------------------- the loop
class ClassicLoop:
    """Setup (once) of a classic scenario's engine; :meth:`run` simulates from any start."""

    def __init__(self, scenario: ClassicScenario, compile: Compile | None = None):
        self.scenario = scenario
        self.built = build(scenario)
        sim = scenario.simulation
        self.engine = Engine(self.built.system, EngineOptions(
            dt=sim.dt, integrator=sim.integrator, compile=for_run(sim.compile if compile is None else compile,
                                                                  sim.n_steps),  # AUTO: jit_policy.resolve
            output_every=sim.output_every))
        self.engine.prepare()
        self.p = self.engine.p
        self._outputs = None

    def run(self, x0: np.ndarray | None = None, progress=None) -> ClassicResult:
        """Simulate ``[0, t_final]`` from the scenario's start or from positions ``x0`` (M × n)."""
        sc, b = self.scenario, self.built
        sim = sc.simulation
        z0 = b.z0.copy()
        if x0 is not None:
            z0[: b.n * b.M] = np.asarray(x0, float).reshape(-1)
        cb = None if progress is None else (lambda k, k1: progress(k * sim.dt, sim.t_final))
        traj = self.engine.run_window(self.engine.initial_state(z0), 0, sim.n_steps, BoundSchedule.unbounded(0),
                                      progress=cb)
        Z, T = traj.z, traj.t
        K = len(T)
        outs = b.outputs.map(K)(Z.T, T.reshape(1, -1), self.p)
        centre, e, extra = (np.asarray(o).T for o in outs)
        N = b.n * b.M
        x = Z[:, :N].reshape(K, b.M, b.n)
        v = Z[:, N:].reshape(K, b.M, b.n) if b.order == 2 else None
        log = traj.log
        partial = ClassicResult(sc.name, sc.kind, b.n, b.M, sim.dt, sim.t_final, T, x, v, centre, e,
                                extra.reshape(K, -1), {}, traj.status, traj.message, traj.wall_time_s, sc,
                                step_t=log.t, step_min_distance=log.min_distance, step_min_pair=log.min_pair)
        return replace(partial, bounds=measure_bounds(partial))


def measure_bounds(r: ClassicResult) -> dict:
    """Each analytic bound of the scenario's model next to the value measured on ``r``."""
    sc = r.settings
    if not r.completed:
        return {}
    if sc.kind is ClassicKind.FORMATION:
        return _formation_bounds(r)
    g = sc.interaction.parameters
    out: dict = {}
    if sc.interaction.family == "gaussian":
        b_eff = Bd.gaussian_repulsion_bound(g["b"], g["c"])
        uniform_field = sc.kind is ClassicKind.AGGREGATION or sc.profile.kind is ProfileKind.PLANE
        if uniform_field:
            out.update(_aggregation_bounds(r, g, b_eff))
        if sc.kind is ClassicKind.FORAGING and sc.profile.kind is ProfileKind.QUADRATIC:
            out.update(_quadratic_bounds(r, g))
    else:
        out.update(_rms_bounds(r, g))
    if sc.kind is ClassicKind.FORAGING:
        out.update(_centre_velocity(r))
    return out


def _aggregation_bounds(r: ClassicResult, g: dict, b_eff: float) -> dict:
    """(6), (7), (15): r̄, t̄, ``b(M-1)/(aM)``; measured: sup of max_i ‖e_i‖ over t ≥ t̄, the time from
    which every agent stays in the ball (5), and the final size."""
    a = g["a"]
    r_bar = Bd.aggregation_radius(a, g["b"], g["c"])
    t_bar = Bd.aggregation_time(a, r_bar, r.e[0])
    e15, eps = Bd.bounded_repulsion_error(a, b_eff, r.M)
    radius = r.radius
    after = r.t >= min(t_bar, r.t[-1]) - 1e-12
    measured = float(radius[after].max())
    t_in = _settle_time(r.t, radius <= r_bar)
    final = float(radius[-1])
    return {"r_bar": r_bar, "measured_radius": measured, "t_bar": t_bar, "measured_time": t_in,
            "final_radius": final, "r_bar_over_final_radius": r_bar / final if final > 0 else None,
            "e_bound_15": e15, "eps_15": eps, "measured_max_error_final": final,
            "measured_radius_is_sup_over_t_ge": min(t_bar, float(r.t[-1]))}


def _quadratic_bounds(r: ClassicResult, g: dict) -> dict:
    """(40): r_1; (39): ``e_σ = x̄ - c_σ``, which obeys ``ė_σ = -A_σ e_σ`` exactly (the pair terms cancel)."""
    prof = r.settings.profile
    r1 = Bd.foraging_radius(g["a"], g["b"], g["c"], r.M, prof.A_sigma, prof.lam)
    e_sigma = np.linalg.norm(r.centre - np.asarray(prof.c_sigma), axis=1)
    return {"r1": r1, "lambda": prof.lam, "measured_radius": float(r.radius[-1]),
            "r1_over_final_radius": r1 / float(r.radius[-1]) if r.radius[-1] > 0 else None,
            "centre_error_initial": float(e_sigma[0]), "centre_error_final": float(e_sigma[-1]),
            "centre_error_closed_form": float(e_sigma[0] * math.exp(-prof.A_sigma * r.t[-1]))}


def _rms_bounds(r: ClassicResult, g: dict) -> dict:
    """(22): ``e_rms ≤ sqrt(b/(2a))`` (only for c1 = 0, where (19) holds); the closest pair vs c1."""
    dist = r.distances()
    iu = np.triu_indices(r.M, 1)
    dmin = float(dist[:, iu[0], iu[1]].min())
    bound = Bd.rms_error_bound(g["a"], g["b"]) if g["c1"] == 0 else None
    e_rms = float(r.e_rms[-1])
    return {"e_rms_bound_22": bound, "measured_e_rms": e_rms,
            "e_rms_bound_over_measured": bound / e_rms if bound is not None and e_rms > 0 else None,
            "c1": g["c1"], "min_pair_distance": dmin}


def _centre_velocity(r: ClassicResult) -> dict:
    """(36) against the centre's finite-difference velocity; (37): ``-a_σ`` for the plane."""
    dt_rows = np.diff(r.t)
    fd = np.diff(r.centre, axis=0) / dt_rows[:, None]
    mid = 0.5 * (r.extra[1:, : r.n] + r.extra[:-1, : r.n])
    out = {"centre_velocity_36_max_deviation": float(np.max(np.abs(fd - mid)))}
    prof = r.settings.profile
    if prof.kind is ProfileKind.PLANE:
        out["centre_velocity_37"] = [-a for a in prof.a_sigma]
        out["measured_centre_velocity"] = ((r.centre[-1] - r.centre[0]) / (r.t[-1] - r.t[0])).tolist()
    if prof.kind is ProfileKind.GAUSSIAN:
        cs = np.asarray([c for _, c, _ in prof.components])
        nearest = np.argmin(np.linalg.norm(r.x[-1][:, None, :] - cs[None], axis=2), axis=1)
        out["agents_per_component_final"] = np.bincount(nearest, minlength=len(cs)).tolist()
    return out


def _formation_bounds(r: ClassicResult) -> dict:
    """(32) (as printed, and the square-root form the sliding condition gives), measured reaching
    time to the boundary layer, the assumptions (25) and J̄, and the distances (34)."""
    f = r.settings.formation
    M = r.M
    grad_dot, fu, s_norm = (r.extra[:, i * M : (i + 1) * M] for i in range(1, 4))
    t_reach = Bd.reaching_time(s_norm[0], f.eta)
    t_32 = Bd.reaching_time_32(s_norm[0], f.eta)
    tol = f.eps if f.switching is Switching.SATURATION else f.k * r.dt / min(f.mass)
    reached = r.s_inf <= tol * (1 + 1e-9)
    hit = np.flatnonzero(reached)
    t_meas = float(r.t[hit[0]]) if hit.size else None
    err = r.distance_error
    t_1pct = _settle_time(r.t, err <= 0.01)
    mass = np.asarray(f.mass)
    return {"t_reach_bound": t_reach, "t_reach_32_as_printed": t_32, "measured_reaching_time": t_meas,
            "reaching_tolerance": tol, "stays_in_layer_after_reaching": bool(hit.size and reached[hit[0]:].all()),
            "k": f.k, "k_31": Bd.sliding_gain_31(mass.min(), mass.max(), f.f_bar, f.J_bar, f.eta),
            "k_required": Bd.sliding_gain(mass.max(), f.f_bar, f.J_bar, f.eta),
            "J_bar": f.J_bar, "measured_J_bar": float(grad_dot.max()), "f_bar": f.f_bar, "measured_f_bar": float(fu.max()),
            "distance_error_rel_final": float(err[-1]), "measured_time_within_1pct": t_1pct,
            "sliding_phase_s": None if t_1pct is None or t_meas is None else max(0.0, t_1pct - t_meas)}


# --------------------------------------------------------------------------- the kind API
def simulate(settings: ClassicScenario, compile: Compile | None = None, progress=None) -> ClassicResult:
    """Set up and run one scenario (the ``workbench simulate`` entry of these kinds)."""
    return ClassicLoop(settings, compile).run(progress=progress)


def initial_conditions(settings: ClassicScenario, count: int, seed: int) -> list[np.ndarray]:
    """``count`` starting positions (M × n each), drawn from ``seed`` with the scenario's own
    ``agents.x0`` spec (box/disc; for explicit positions, their bounding box)."""
    rng = np.random.default_rng(seed)
    spec = settings.draw["spec"]
    return [np.asarray(draw_points(spec, "agents.x0", settings.dimension, settings.M, rng)) for _ in range(count)]


def profile_values(settings: ClassicScenario, points: np.ndarray) -> np.ndarray:
    """σ̄ at ``points`` (P × n) for a foraging scenario's profile (for contour plots)."""
    prof, vals = settings.profile.model(settings.dimension)
    y = ca.SX.sym("y", settings.dimension)
    pp = ca.SX.sym("sigma", len(vals))
    fn = ca.Function("sigma", [y, pp], [prof.value(y, pp)]).map(len(points))
    return np.asarray(fn(np.asarray(points, float).T, np.asarray(vals, float))).ravel()
