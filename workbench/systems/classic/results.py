"""The result of one run of a classic model (:class:`ClassicResult`: its rows by name, the
files it writes) and the analytic bounds of Section 2.1 measured on it (:func:`measure_bounds`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench import bounds as Bd
from workbench.config.settings import Switching
from workbench.io import atomic_write_csv, atomic_write_json
from workbench.results import agents_long_frame, axis_names, format_number, html_table, text_summary
from workbench.status import RunStatus
from workbench.systems.classic.build import profile_values
from workbench.systems.classic.settings import ClassicFamily, ClassicKind, ClassicScenario, ProfileKind


@dataclass(frozen=True)
class SlidingRows:
    """A formation run's measurements per output row, each (K, M): ``s_max`` max_j |s_ij| of the
    sliding variables (27), ``grad_J_dot`` ‖d/dt ∇_{x_i} J‖ (the J̄ assumption), ``f_u`` ‖f^u_i‖
    (24) (against f̄ (25)) and ``s_norm`` ‖s_i‖ (the reaching time (32))."""

    s_max: np.ndarray
    grad_J_dot: np.ndarray
    f_u: np.ndarray
    s_norm: np.ndarray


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
    centre_velocity : ndarray (K, n) or None
        The centre's velocity (36) (foraging only).
    sliding : SlidingRows or None
        The formation's sliding variables and assumptions per row (formation only).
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
    centre_velocity: np.ndarray | None
    sliding: SlidingRows | None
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
        formation run."""
        if self.sliding is None:
            raise ValueError(f"the sliding variables (27) are a formation's, not a {self.kind.value} run's")
        return self.sliding.s_max.max(axis=1)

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
        """``swarm.csv``: t, the centre, radius, e_rms, and the centre velocity (36) (foraging) or
        s_inf, grad_J_dot_max, distance_error_rel_max (formation)."""
        import pandas as pd

        axes = axis_names(self.n)
        data = {"t": self.t, **{f"{a}bar": self.centre[:, j] for j, a in enumerate(axes)},
                "radius": self.radius, "e_rms": self.e_rms}
        if self.kind is ClassicKind.FORAGING:
            data.update({f"v{a}bar_36": self.centre_velocity[:, j] for j, a in enumerate(axes)})
        if self.kind is ClassicKind.FORMATION:
            data["s_inf"] = self.s_inf
            data["grad_J_dot_max"] = self.sliding.grad_J_dot.max(axis=1)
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



def measure_bounds(r: ClassicResult) -> dict:
    """Each analytic bound of the scenario's model next to the value measured on ``r``."""
    sc = r.settings
    if not r.completed:
        return {}
    if sc.kind is ClassicKind.FORMATION:
        return _formation_bounds(r)
    g = sc.interaction.parameters
    out: dict = {}
    if sc.interaction.family is ClassicFamily.GAUSSIAN:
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
    mid = 0.5 * (r.centre_velocity[1:] + r.centre_velocity[:-1])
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
    rows = r.sliding
    grad_dot, fu, s_norm = rows.grad_J_dot, rows.f_u, rows.s_norm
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


