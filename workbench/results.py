"""Result objects (they carry time, states, inputs and solver statistics) and their CSV/JSON/MAT
writers, all atomic.

In a notebook every public result shows itself briefly: ``repr()`` is a few lines (status, sizes,
the headline numbers; never the arrays) and ``_repr_html_`` the same as a table.  The helpers
:func:`format_number`, :func:`text_summary` and :func:`html_table` make those for every result
object of the library (simulation, identification, feasibility, experiment design).
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.io import atomic_write_bytes, atomic_write_csv, atomic_write_json, atomic_write_text, check_output_file
from workbench.status import RunStatus

#: longest ``repr()`` of a result object (characters): a few lines, whatever the run's size
REPR_LIMIT = 1000


def format_number(x, spec: str = ".4g", missing: str = "-") -> str:
    """``x`` formatted by ``spec``; ``missing`` for None, NaN or a value that is not a number."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return missing
    if np.isnan(v):
        return missing
    return format(v, spec)


def text_summary(title: str, lines=(), limit: int = REPR_LIMIT) -> str:
    """A result's ``repr()``: the ``title`` line and indented ``lines``, cut to ``limit`` characters."""
    text = "\n".join([title] + [f"  {line}" for line in lines if line])
    return text if len(text) <= limit else text[: limit - 5].rstrip() + " ..."


def html_table(rows, *, header=None, caption: str | None = None) -> str:
    """A small HTML ``<table>`` of ``rows`` (sequences of cells, escaped), for ``_repr_html_``."""
    out = ["<table>"]
    if caption:
        out.append(f"<caption style='text-align:left'><b>{html.escape(str(caption))}</b></caption>")
    if header:
        out.append("<thead><tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr></thead>")
    out.append("<tbody>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a)))) if a.size else float("nan")


@dataclass(frozen=True)
class SimulationResult:
    """One closed-loop run of the energetic swarm.

    Rows are the output time stamps (every ``output_every`` steps); the ``step_*`` arrays hold the
    allocation log of every integration step.

    Attributes
    ----------
    t : ndarray (K,)
    x, v, u : ndarray (K, M, n)
        Positions, velocities and external inputs u^ext (applied on [t_k, t_k + dt)).
    centre, centre_des : ndarray (K, n)
    T, T_des, J, J_des, rho : ndarray (K,)
        Temperature (97), potential (101), size (100) and targets.
    residual : ndarray (K,)
        ‖Bu − ν‖ of the allocation made at each output time stamp.
    step_t, step_residual, step_u_inf, step_active_bounds : ndarray (n_steps,)
        ‖Bu − ν‖, max|u| and the number of active bounds at every step.
    status : RunStatus
        ``completed``, ``completed_best_effort`` (some steps used the best effort of (146)),
        ``diverged`` or ``interrupted``.
    message : str
    wall_time_s : float
        The simulation loop's own time (setup excluded).
    best_effort_steps : int
        Steps of the run at which (146) was infeasible and the best effort was used (from the log).
    step_iterations : ndarray (n_steps,), optional
        Iterations of the allocator at every step (0 for (145) and for (145) kept inside the box).
    step_min_distance : ndarray (n_steps,), optional
        The closest approach of two members at every step (the step log's reduction at the state
        the step starts from; NaN after a run that stopped), see :mod:`workbench.diagnostics`.
    step_min_pair : ndarray (n_steps, 2), optional
        Its pair (0-based).
    exact_below : float, optional
        With neighbour lists: the cut-off below which ``step_min_distance`` is exact.
    """

    scenario: str
    n: int
    M: int
    dt: float
    t_final: float
    steady_state_start: float
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray
    centre: np.ndarray
    centre_des: np.ndarray
    T: np.ndarray
    T_des: np.ndarray
    J: np.ndarray
    J_des: np.ndarray
    rho: np.ndarray
    residual: np.ndarray
    step_t: np.ndarray
    step_residual: np.ndarray
    step_u_inf: np.ndarray
    step_active_bounds: np.ndarray
    status: RunStatus
    message: str
    wall_time_s: float
    best_effort_steps: int = 0
    step_iterations: np.ndarray | None = None
    step_min_distance: np.ndarray | None = None
    step_min_pair: np.ndarray | None = None
    exact_below: float | None = None
    #: the safety reports already computed, by threshold (:meth:`safety`: summary and warnings both ask)
    _safety_reports: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def completed(self) -> bool:
        """The run reached t_final (possibly with best-effort steps)."""
        return self.status.finished

    @property
    def n_steps(self) -> int:
        return int(round(self.t_final / self.dt))

    # ------------------------------------------------------------------ python-control style
    @property
    def time(self) -> np.ndarray:
        """The saved times (K,), ``t`` (python-control's name)."""
        return self.t

    @property
    def output_labels(self) -> list[str]:
        """Names of the rows of :attr:`outputs`: ``T`` (97), ``J`` (101) and the centre x̄ (95) per
        axis, ``xbar``, ``ybar`` (, ``zbar``)."""
        return ["T", "J"] + [f"{a}bar" for a in axis_names(self.n)]

    @property
    def outputs(self) -> np.ndarray:
        """The swarm's outputs (2 + n, K), rows :attr:`output_labels`: T, J, x̄, ȳ (, z̄)."""
        return np.vstack([self.T.reshape(1, -1), self.J.reshape(1, -1), np.asarray(self.centre).T.reshape(self.n, -1)])

    def _agent_labels(self, prefix: str) -> list[str]:
        return [f"{prefix}_{i + 1}.{a}" for i in range(self.M) for a in axis_names(self.n)]

    def to_timeresponse(self):
        """The run as a :class:`control.TimeResponseData` (python-control), so that its tools apply
        (``resp.time``, ``resp.outputs``, ``t, y = resp``, ``resp.to_pandas()``, ``resp.plot()``).

        * ``time``: :attr:`t`;
        * ``outputs`` (2 + n, K): T (97), J (101), x̄, ȳ (, z̄) (95), labels :attr:`output_labels`;
        * ``inputs`` (M n, K): the allocated external inputs u_i^ext (``u_1.x``, ``u_1.y``, ...);
        * ``states`` (2 M n, K): positions x_i then velocities v_i (``x_1.x``, ..., ``v_1.x``, ...).

        Targets (T_des, J_des, x̄_des) and the step log stay on the result (:meth:`to_dataframe`).
        """
        import control

        K = len(self.t)
        states = np.vstack([np.asarray(self.x).reshape(K, -1).T, np.asarray(self.v).reshape(K, -1).T])
        inputs = np.asarray(self.u).reshape(K, -1).T
        return control.TimeResponseData(
            np.asarray(self.t), self.outputs, states=states, inputs=inputs, issiso=False,
            output_labels=self.output_labels, state_labels=self._agent_labels("x") + self._agent_labels("v"),
            input_labels=self._agent_labels("u"), title=f"swarm {self.scenario}", sysname=self.scenario,
            success=bool(self.completed), message=self.message)

    def to_dataframe(self, agents: bool = False):
        """One row per saved time: the columns of ``swarm.csv`` (:meth:`swarm_frame`: t, x̄, x̄_des,
        T, J, rho, residual, u_inf, T_des, J_des); with ``agents=True`` also every member's position,
        velocity and input in wide form (``x_1.x``, ``v_1.x``, ``u_1.x``, ... as in
        :meth:`to_timeresponse`).  For the long per-agent form see :meth:`agents_frame`."""
        import pandas as pd

        frame = self.swarm_frame()
        if not agents:
            return frame
        K = len(self.t)
        wide = {}
        for prefix, arr in (("x", self.x), ("v", self.v), ("u", self.u)):
            for label, col in zip(self._agent_labels(prefix), np.asarray(arr).reshape(K, -1).T):
                wide[label] = col
        return pd.concat([frame, pd.DataFrame(wide)], axis=1)

    def to_mat(self, path) -> Path:
        """Write the run as a MATLAB ``.mat`` file (``scipy.io.savemat``, atomically): every array
        under its attribute's name (``t``, ``x``, ``v``, ``u`` (K × M × n), ``centre``, ``T``, ``J``,
        ``step_t``, ...), ``output_labels`` and the scenario, status and message as strings.  An
        existing regular file is replaced; a folder, device or unwritable place is an
        :class:`~workbench.errors.InputError` naming ``path``.  Returns the path written."""
        import io

        from scipy.io import savemat

        target = check_output_file(path, force=True, key="path")
        doc = {"scenario": self.scenario, "status": self.status.value,
               "message": self.message, "n": self.n, "M": self.M, "dt": self.dt, "t_final": self.t_final,
               "steady_state_start": self.steady_state_start, "wall_time_s": self.wall_time_s,
               "best_effort_steps": self.best_effort_steps, "output_labels": np.array(self.output_labels, dtype=object)}
        for name in ("t", "x", "v", "u", "centre", "centre_des", "T", "T_des", "J", "J_des", "rho", "residual",
                     "step_t", "step_residual", "step_u_inf", "step_active_bounds", "step_iterations",
                     "step_min_distance", "step_min_pair"):
            value = getattr(self, name)
            if value is not None:
                doc[name] = np.asarray(value)
        if self.exact_below is not None:
            doc["exact_below"] = self.exact_below
        buf = io.BytesIO()
        savemat(buf, doc, do_compression=True)
        return atomic_write_bytes(target, buf.getvalue())

    # ------------------------------------------------------------------ notebook display
    def _headline(self) -> dict:
        """The numbers a reader looks at first (cheap: no safety scan of the rows)."""
        ss = self.steady_state() if self.completed and len(self.t) else None
        d = self.step_min_distance
        closest = None
        if d is not None and np.isfinite(d).any():
            k = int(np.nanargmin(d))
            closest = (float(d[k]), float(self.step_t[k]))
        return {"status": self.status.value, "steady": ss, "closest": closest}

    def __repr__(self) -> str:
        h = self._headline()
        ss = h["steady"]
        lines = []
        if ss is not None:
            lines.append(f"steady state from t={format_number(ss['t_start'])} s: T rms rel. error "
                         f"{format_number(ss['T_rms_rel_error'], '.3g')}, "
                         f"J {format_number(ss['J_rms_rel_error'], '.3g')}, centre rms error "
                         f"{format_number(ss['centre_rms_error'], '.3g')}; max|u| {format_number(ss['u_inf_max'])}, "
                         f"max residual {format_number(ss['residual_max'], '.3g')}")
        elif self.message:
            lines.append(f"message: {self.message[:200]}")
        closest = (f"closest approach {h['closest'][0]:.4g} at t={h['closest'][1]:.4g} s; " if h["closest"] else "")
        lines.append(f"{closest}best-effort steps {self.best_effort_steps}; wall time {self.wall_time_s:.3g} s")
        lines.append(f"arrays: t {np.shape(self.t)}, x/v/u {np.shape(self.x)}, centre {np.shape(self.centre)}, "
                     f"T/J/rho {np.shape(self.T)}, step log {np.shape(self.step_t)}; to_timeresponse(), "
                     f"to_dataframe(), summary()")
        return text_summary(f"SimulationResult {self.scenario!r}: {h['status']} (M={self.M}, n={self.n}, "
                            f"0 to {self.t_final:g} s, dt={self.dt:g} s: {self.n_steps} steps, {len(self.t)} rows)",
                            lines)

    def _repr_html_(self) -> str:
        h = self._headline()
        ss = h["steady"] or {}
        rows = [("scenario", self.scenario), ("status", h["status"]), ("members M, dimension n", f"{self.M}, {self.n}"),
                ("time", f"0 to {self.t_final:g} s, dt {self.dt:g} s ({self.n_steps} steps, {len(self.t)} rows)")]
        if ss:
            rows += [(f"T rms rel. error (t ≥ {format_number(ss['t_start'])} s)",
                      format_number(ss["T_rms_rel_error"], ".3g")),
                     ("J rms rel. error", format_number(ss["J_rms_rel_error"], ".3g")),
                     ("centre rms error", format_number(ss["centre_rms_error"], ".3g")),
                     ("max |u| (steady window)", format_number(ss["u_inf_max"])),
                     ("max residual ‖Bu − ν‖", format_number(ss["residual_max"], ".3g"))]
        if h["closest"]:
            rows.append(("closest approach", f"{h['closest'][0]:.4g} at t = {h['closest'][1]:.4g} s"))
        rows += [("best-effort steps", self.best_effort_steps), ("wall time", f"{self.wall_time_s:.3g} s")]
        if self.message:
            rows.append(("message", self.message))
        return html_table(rows, caption="SimulationResult")

    def safety(self, threshold: float | None = None):
        """The :class:`~workbench.diagnostics.SafetyReport` of the run: from the step log (every
        step) when the run has it, else from the stored rows; None without rows."""
        from workbench.diagnostics import full_rate_safety, safety_report

        if not len(self.t) or self.M < 2:
            return None
        if threshold not in self._safety_reports:  # a scan of every stored row: once per threshold
            if self.step_min_distance is not None and np.isfinite(self.step_min_distance).any():
                report = full_rate_safety(self.step_t, self.step_min_distance, self.step_min_pair, self.t, self.x,
                                          threshold, self.exact_below)
            else:
                report = safety_report(self.t, self.x, threshold)
            self._safety_reports[threshold] = report
        return self._safety_reports[threshold]

    def warnings(self, scenario=None, who: str = "the swarm") -> list:
        """What went wrong in the run, as :class:`~workbench.run_warnings.RunWarning` (one per
        cause): INCOMPLETE (did not reach t_final), BEST_EFFORT (steps at which (146) was
        infeasible), NEAR_COLLISION (closest approach under the scenario's safety threshold),
        REGULATION_MISSED / TRACKING_MISSED (steady T, J or centre error over
        :data:`~workbench.diagnostics.REGULATION_LIMIT` / :data:`~workbench.diagnostics.TRACKING_LIMIT`)."""
        from workbench.diagnostics import regulation_warnings
        from workbench.run_warnings import RunWarning, WarningCode

        out = []
        status = self.status.value
        if not self.completed:
            out.append(RunWarning(WarningCode.INCOMPLETE, f"run {status}: {self.message}"))
        if self.best_effort_steps:
            out.append(RunWarning(WarningCode.BEST_EFFORT,
                                  f"{self.best_effort_steps} of {self.n_steps} steps were best effort: the bound made "
                                  "(146) infeasible there and the virtual inputs were not met (see residual in "
                                  "swarm.csv)"))
        if scenario is not None:
            rep = self.safety(scenario.safety.threshold)
            w = rep.warning("members") if rep is not None else None
            if w is not None:
                out.append(w)
        if self.completed:
            out.extend(regulation_warnings(self.steady_state(), who))
        return out

    def steady_state(self) -> dict:
        """Errors over the window t ≥ ``steady_state_start``.

        ``T_rms_rel_error = rms(T − T_des) / rms(T_des)``, likewise for J; ``centre_rms_error`` is
        ``rms ‖x̄ − x̄_des‖``; ``u_inf_max`` and ``residual_max`` are over every step of the window.
        """
        w = self.t >= self.steady_state_start - 1e-12
        sw = self.step_t >= self.steady_state_start - 1e-12
        rel = lambda a, b: _rms(a[w] - b[w]) / _rms(b[w]) if _rms(b[w]) > 0 else None  # noqa: E731
        def finite_max(a):
            a = a[np.isfinite(a)]
            return float(a.max()) if a.size else None

        return {
            "t_start": self.steady_state_start,
            "T_rms_rel_error": rel(self.T, self.T_des),
            "J_rms_rel_error": rel(self.J, self.J_des),
            "centre_rms_error": _rms(np.linalg.norm(self.centre[w] - self.centre_des[w], axis=1)),
            "u_inf_max": finite_max(self.step_u_inf[sw]),
            "residual_max": finite_max(self.step_residual[sw]),
        }

    def summary(self, scenario=None) -> dict:
        """The content of ``summary.json``: the run, its steady-state errors, ``safety`` (the
        closest approach at every step, :meth:`safety`) and ``warnings`` (:meth:`warnings`).  With
        the ``scenario`` that made the run, the safety diagnostics are at its threshold and the
        provenance (source, overrides, allocation, T_des, J_des, version) is there too."""
        ss = self.steady_state() if self.completed else None
        out = {
            "scenario": self.scenario,
            "M": self.M,
            "dt": self.dt,
            "t_final": self.t_final,
            "status": self.status.value,
            "message": self.message,
            "steady_state": _clean(ss),
            "best_effort_steps": self.best_effort_steps,
            "wall_time_s": self.wall_time_s,
        }
        rep = self.safety(None if scenario is None else scenario.safety.threshold)
        if rep is not None:
            out["safety"] = rep.to_dict()
        from workbench.run_warnings import warnings_document

        out["warnings"] = warnings_document(self.warnings(scenario))
        if scenario is not None:
            from workbench.provenance import scenario_provenance

            out.update(scenario_provenance(scenario))
        return out

    def swarm_frame(self):
        """``swarm.csv``: t, xbar, ybar(, zbar), desired centre, T, J, rho, residual, u_inf, T_des, J_des."""
        import pandas as pd

        axes = axis_names(self.n)
        data = {"t": self.t}
        for j, a in enumerate(axes):
            data[f"{a}bar"] = self.centre[:, j]
        for j, a in enumerate(axes):
            data[f"{a}bar_des"] = self.centre_des[:, j]
        data.update(T=self.T, J=self.J, rho=self.rho, residual=self.residual,
                    u_inf=np.abs(self.u).reshape(len(self.t), -1).max(axis=1, initial=0.0) if len(self.t)
                    else np.zeros(0), T_des=self.T_des, J_des=self.J_des)
        return pd.DataFrame(data)

    def agents_frame(self):
        """``agents.csv`` in long format: t, agent (1..M), positions, velocities, u^ext."""
        return agents_long_frame(self.t, self.x, self.v, self.u)

    def write(self, folder: str | Path, scenario=None) -> None:
        """Write swarm.csv, agents.csv and summary.json (and, given the ``scenario``, the resolved
        scenario.toml) into ``folder``."""
        folder = Path(folder)
        atomic_write_csv(folder / "swarm.csv", self.swarm_frame())
        atomic_write_csv(folder / "agents.csv", self.agents_frame())
        atomic_write_json(folder / "summary.json", self.summary(scenario))
        if scenario is not None:
            atomic_write_text(folder / "scenario.toml", scenario.to_toml())


def agents_long_frame(t, x, v=None, u=None):
    """Per-agent rows in long format: t, agent (1..M), positions (x, y, ...), then velocities
    (vx, ...) and inputs (ux, ...) when given; x, v, u are (K, M, n) arrays."""
    import pandas as pd

    K, M, n = x.shape
    axes = axis_names(n)
    data = {"t": np.repeat(t, M), "agent": np.tile(np.arange(1, M + 1), K)}
    for prefix, arr in (("", x), ("v", v), ("u", u)):
        if arr is not None:
            for j, a in enumerate(axes):
                data[f"{prefix}{a}"] = arr[:, :, j].ravel()
    return pd.DataFrame(data)


def axis_names(n: int) -> list[str]:
    """The names of the n position axes in the CSV columns and the frames: ``x``, ``y``, ``z`` up to
    three dimensions, else ``q1 … qn``."""
    return ["x", "y", "z"][:n] if n <= 3 else [f"q{j + 1}" for j in range(n)]


def _clean(d):
    if d is None:
        return None
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}
