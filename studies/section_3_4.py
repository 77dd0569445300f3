"""Section 3.4 of the thesis: the energetic swarm under the three controllers (Figs. 1-11).

Runs the base case (T_des = J_des = 5), T_des ∈ {10, 20, 40} with J_des = 5, and J_des ∈
{10, 20, 40} with T_des = 5, on the built-in ``thesis-3.4`` scenario, and writes
``reports/section_3_4/report.md`` with the figures, a table of steady-state errors, swarm
sizes and safety diagnostics (closest approach of two members), and the CSVs behind them.

Then the disturbance rejection that Section 3.4 cannot show: its d_i is the same for every member,
so it moves the centre only and never reaches T (97) or J (101).  The built-in
``thesis-3.4-heterogeneous`` pushes every member differently (unequal amplitudes and phases,
|d_i| < β_i).  The study shows (a) with the controller off (u^ext = 0, open loop (88)) that this
disturbance changes T and J while the homogeneous one does not, (b) T and J regulated against it,
and (c) by halving dt, which part of each error is sampling error (the controller is sampled
and held over dt).

Usage::

    python studies/section_3_4.py                                     # -> runs/study-section_3_4-<timestamp>/
    python studies/section_3_4.py --out reports/section_3_4 --force   # regenerates the committed report
    python studies/section_3_4.py --short                             # 4 s horizon (what the tests run)
    python studies/section_3_4.py --scheduler tcp://host:8786         # the runs on a Dask cluster

``--out`` defaults to a new ``runs/study-section_3_4-<timestamp>/``; an existing non-empty ``--out``
is replaced only with ``--force`` (atomically, and only a folder of files a study writes:
:func:`workbench.io.study_output`).  ``--short`` shortens the horizon to 4 s (steady window
t ≥ 2 s) for a quick check.  The eleven closed-loop runs are jobs on the sweep executor
(``--workers N`` local processes, default all cores, or ``--scheduler ADDRESS``:
:mod:`workbench.executors`); the figures are drawn here.  The simulation is deterministic (no random numbers): the scenario file and the
command reproduce every number.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd

from workbench.config.scenario import load_scenario
from workbench.control.virtual import parameter_vector
from workbench.diagnostics import pairwise_distances, safety_report
from workbench.executors import Job, add_sweep_arguments, parse_workers, run_jobs, sweep_executor
from workbench.io import atomic_write_csv, atomic_write_text, study_output
from workbench.progress import Progress
from workbench.models.interaction import FAMILIES
from workbench.models.swarm import SwarmModel
from workbench.plots import headless_backend, new_figure, save_figure
from workbench.plots import swarm as figs
from workbench.simulation.integrators import STRATEGIES
from workbench.systems.closed_loop import ClosedLoop

CASES = [("base", 5.0, 5.0, "Figs. 1-5"),
         ("T10", 10.0, 5.0, "Fig. 6"), ("T20", 20.0, 5.0, "Fig. 7"), ("T40", 40.0, 5.0, "Fig. 8"),
         ("J10", 5.0, 10.0, "Fig. 9"), ("J20", 5.0, 20.0, "Fig. 10"), ("J40", 5.0, 40.0, "Fig. 11")]


def case_scenario(T_des, J_des, t_final, scenario="thesis-3.4", dt=None):
    """The scenario of one case: ``scenario`` with the targets (and horizon, dt) set."""
    over = {"targets.T_des": T_des, "targets.J_des": J_des}
    if t_final is not None:
        over["simulation.t_final"] = t_final
    if dt is not None:
        over["simulation.dt"] = dt
    return load_scenario(scenario, over)


def run_case(name, T_des, J_des, t_final, scenario="thesis-3.4", dt=None):
    """One case's closed-loop run (a :class:`~workbench.results.SimulationResult`)."""
    return ClosedLoop(case_scenario(T_des, J_des, t_final, scenario, dt)).run()


def open_loop(scenario, disturbance: str = "scenario"):
    """The swarm with the controller off: (88) with u^ext = 0, integrated like the closed loop
    (the scenario's integrator and dt).  ``disturbance``: ``"scenario"`` (the scenario's d_i),
    ``"none"`` (d = 0) or ``"homogeneous"`` (agent 1's d_1 applied to every member).
    Returns (t, T, J) at the scenario's output rows."""
    n, M = scenario.dimension, scenario.M
    model = SwarmModel(n, M, FAMILIES[scenario.interaction.family.value]())
    p = parameter_vector(model, scenario)
    t = ca.SX.sym("t")
    rows = scenario.agents.disturbance
    if disturbance == "none":
        d = ca.SX.zeros(n, M)
    else:
        rows = [rows[0]] * M if disturbance == "homogeneous" else rows
        d = ca.horzcat(*[ca.vertcat(*[e.symbolic(t) for e in row]) for row in rows])
    z = ca.SX.sym("z", 2 * n * M)
    acc = ca.Function("acc", [model.x, model.v, model.u, model.d, model.parameters], [model.acceleration()])
    d_fn = ca.Function("d", [t], [d])

    def rhs(zz, uu, tt):
        xx, vv = ca.reshape(zz[: n * M], n, M), ca.reshape(zz[n * M :], n, M)
        return ca.vertcat(ca.vec(vv), ca.vec(acc(xx, vv, ca.SX.zeros(n, M), d_fn(tt), p)))

    sim = scenario.simulation
    step = ca.Function("step", [z, t], [STRATEGIES[sim.integrator](rhs, z, ca.SX.zeros(n * M), t, sim.dt)])
    xs, vs = ca.vec(model.x), ca.vec(model.v)
    outs = ca.Function("TJ", [z, model.parameters], [ca.substitute(ca.vertcat(model.temperature, model.potential),
                                                                   ca.vertcat(xs, vs), z)])
    every = sim.output_every
    chunk = step.mapaccum("chunk", every)
    ag = scenario.agents
    state = np.concatenate([np.asarray(ag.x0, float).ravel(), np.asarray(ag.v0, float).ravel()])
    ts, TJ = [0.0], [np.asarray(outs(state, p)).ravel()]
    for k in range(0, sim.n_steps, every):
        times = sim.dt * (k + np.arange(every))
        state = np.asarray(chunk(state, times.reshape(1, -1)))[:, -1]
        ts.append(sim.dt * (k + every))
        TJ.append(np.asarray(outs(state, p)).ravel())
    TJ = np.asarray(TJ)
    return np.asarray(ts), TJ[:, 0], TJ[:, 1]


def _case_row(name, fig, T_des, J_des, sc, r):
    ss = r.steady_state()
    w = r.t >= r.steady_state_start
    summary = r.summary(sc)
    safety = summary["safety"]
    return {"case": name, "thesis_figure": fig, "T_des": T_des, "J_des": J_des,
            "T_rms_rel_error": ss["T_rms_rel_error"], "J_rms_rel_error": ss["J_rms_rel_error"],
            "centre_rms_error": ss["centre_rms_error"], "rho_mean": float(r.rho[w].mean()),
            "rho_max": float(r.rho[w].max()), "u_inf_max": ss["u_inf_max"],
            "min_distance": safety["min_distance"], "t_min_distance": safety["t"],
            "pair": "-".join(str(a) for a in safety["pair"]),
            "min_distance_rows": safety_report(r.t, r.x).min_distance,
            "min_distance_median_ss": float(np.median(pairwise_distances(r.x[w]).min(axis=1))),
            "pairs_below": safety["n_pairs_below"], "safety_threshold": safety["threshold"],
            "warnings": " ".join(x["code"] for x in summary["warnings"]) or "-",
            "status": r.status.value}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None,
                    help="report folder (default a new runs/study-section_3_4-<timestamp>/; the committed report: "
                         "--out reports/section_3_4 --force)")
    ap.add_argument("--force", action="store_true", help="replace --out if it exists (a folder of files a study wrote)")
    ap.add_argument("--short", action="store_true", help="4 s horizon, for a quick check")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_sweep_arguments(ap)
    args = ap.parse_args(argv)
    headless_backend()  # figures off-screen (unless MPLBACKEND says otherwise)
    t_final = 4.0 if args.short else None
    jobs = [Job(case_job, (name, fig, T_des, J_des, t_final), name, f"{name} (T_des = {T_des:g}, J_des = {J_des:g})")
            for name, T_des, J_des, fig in CASES]
    jobs += [Job(case_job, (name, "", 5.0, 5.0, t_final, scenario, dt), f"{name} {scenario}", f"{scenario}, dt = {dt:g}")
             for name, scenario, dt in HETERO]
    # the executor first: a bad --workers or an unreachable --scheduler fails before --out is touched
    with sweep_executor(parse_workers(args.workers), args.scheduler) as pool, \
            study_output(args.out, "section_3_4", force=args.force) as folder, folder.staged() as out, \
            Progress(len(jobs), "section 3.4", unit=" runs", enabled=not args.quiet) as bar:
        runs = run_jobs(pool, jobs, bar)
        rows = []
        for (name, T_des, J_des, fig), (row, r) in zip(CASES, runs):
            rows.append(row)
            atomic_write_csv(out / f"{name}_swarm.csv", r.swarm_frame())
            save_figure(figs.trajectories(r, title=f"T_des = {T_des:g}, J_des = {J_des:g} (cf. {fig})"),
                        out / f"{name}_trajectories.png")
            if name == "base":
                save_figure(figs.size(r), out / "base_size.png")
                save_figure(figs.centre_tracking(r), out / "base_centre.png")
                save_figure(figs.temperature(r), out / "base_temperature.png")
                save_figure(figs.potential(r), out / "base_potential.png")
                save_figure(figs.inputs(r), out / "base_inputs.png")
        table = pd.DataFrame(rows)
        atomic_write_csv(out / "steady_state.csv", table)
        hetero, sampling, contrast = _heterogeneous(out, t_final, runs[len(CASES):])
        atomic_write_text(out / "report.md", _report(table, hetero, sampling, contrast, args))
    print(f"wrote {folder.path / 'report.md'}")
    return 0


#: the disturbance-rejection runs: (case, scenario, dt)
HETERO = [("base", "thesis-3.4", 1e-3), ("base_dt/2", "thesis-3.4", 5e-4),
          ("heterogeneous", "thesis-3.4-heterogeneous", 1e-3), ("heterogeneous_dt/2", "thesis-3.4-heterogeneous", 5e-4)]


def case_job(name, fig, T_des, J_des, t_final, scenario="thesis-3.4", dt=None):
    """One closed-loop run (a job on the sweep executor): its table row and its result."""
    sc = case_scenario(T_des, J_des, t_final, scenario, dt)
    r = ClosedLoop(sc).run()
    return _case_row(name, fig, T_des, J_des, sc, r), r


def _heterogeneous(out: Path, t_final, runs):
    """Open-loop contrast, closed-loop regulation and dt halving for thesis-3.4-heterogeneous
    (``runs``: the (row, result) of the :data:`HETERO` runs, in order)."""
    over = {} if t_final is None else {"simulation.t_final": t_final}
    sc = load_scenario("thesis-3.4-heterogeneous", over)
    # (a) controller off
    t, T0, J0 = open_loop(sc, "none")
    _, Th, Jh = open_loop(sc, "homogeneous")
    _, Tx, Jx = open_loop(sc, "scenario")
    contrast = pd.DataFrame([
        {"disturbance": "homogeneous (d_1 for every member)", "max_abs_dT": float(np.abs(Th - T0).max()),
         "max_abs_dJ": float(np.abs(Jh - J0).max()), "rel_dT_rms": _rel(Th, T0), "rel_dJ_rms": _rel(Jh, J0)},
        {"disturbance": "heterogeneous (thesis-3.4-heterogeneous)", "max_abs_dT": float(np.abs(Tx - T0).max()),
         "max_abs_dJ": float(np.abs(Jx - J0).max()), "rel_dT_rms": _rel(Tx, T0), "rel_dJ_rms": _rel(Jx, J0)}])
    atomic_write_csv(out / "open_loop_contrast.csv", contrast)
    atomic_write_csv(out / "open_loop.csv", pd.DataFrame({"t": t, "T_undisturbed": T0, "J_undisturbed": J0,
                                                          "T_homogeneous": Th, "J_homogeneous": Jh,
                                                          "T_heterogeneous": Tx, "J_heterogeneous": Jx}))
    _open_loop_figure(t, (T0, Th, Tx), (J0, Jh, Jx), out / "open_loop.png")
    # (b), (c) controller on, dt and dt/2
    rows = []
    for (name, scenario, dt), (row, r) in zip(HETERO, runs):
        row.update(scenario=scenario, dt=dt)
        rows.append(row)
        if name == "heterogeneous":
            atomic_write_csv(out / "heterogeneous_swarm.csv", r.swarm_frame())
            save_figure(figs.temperature(r), out / "heterogeneous_temperature.png")
            save_figure(figs.potential(r), out / "heterogeneous_potential.png")
    hetero = pd.DataFrame(rows)[["case", "scenario", "dt", "T_rms_rel_error", "J_rms_rel_error", "centre_rms_error",
                                 "u_inf_max", "min_distance", "t_min_distance", "pair", "min_distance_rows",
                                 "pairs_below", "min_distance_median_ss", "warnings", "status"]]
    atomic_write_csv(out / "disturbance_rejection.csv", hetero)
    sampling = []
    for case in ("base", "heterogeneous"):
        a = hetero[hetero["case"] == case].iloc[0]
        b = hetero[hetero["case"] == f"{case}_dt/2"].iloc[0]
        for q in ("T_rms_rel_error", "J_rms_rel_error"):
            # an error e(dt) = e0 + c dt: halving dt removes half of c dt, so c dt = 2 (e(dt) - e(dt/2))
            sampled = min(1.0, max(0.0, 2 * (a[q] - b[q]) / a[q])) if a[q] > 0 else 0.0
            sampling.append({"case": case, "quantity": q.split("_")[0], "error_dt": a[q], "error_dt_half": b[q],
                             "ratio": a[q] / b[q] if b[q] > 0 else float("nan"), "sampling_share": sampled})
    sampling = pd.DataFrame(sampling)
    atomic_write_csv(out / "sampling_error.csv", sampling)
    return hetero, sampling, contrast


def _verdict(ratio: float) -> str:
    if ratio >= 1.6:
        return "mostly sampling error (it halves with dt)"
    if ratio >= 1.15:
        return "partly sampling error"
    return "not sampling error (it does not shrink with dt)"


def _rel(a, b) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


def _open_loop_figure(t, Ts, Js, path):
    fig = new_figure((7.6, 4.8))
    axes = fig.subplots(2, 1, sharex=True)
    labels = ("d = 0", "homogeneous d (Section 3.4)", "heterogeneous d")
    styles = ("k-", "C0--", "C3-")
    for ax, ys, name in ((axes[0], Ts, "T (97) [m²/s²]"), (axes[1], Js, "J (101) [m²]")):
        for y, lab, st in zip(ys, labels, styles):
            ax.plot(t, y, st, lw=1, label=lab)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].set_title("Controller off (u^ext = 0): T and J under each disturbance")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    axes[1].set_xlabel("t [s]")
    save_figure(fig, path)


def _pct(v) -> str:
    return f"{100 * v:.3f} %"


def _report(table: pd.DataFrame, hetero: pd.DataFrame, sampling: pd.DataFrame, contrast: pd.DataFrame, args) -> str:
    cmd = "python studies/section_3_4.py" + (" --short" if args.short else "") + \
        ("" if args.out is None else f" --out {args.out}" + (" --force" if args.force else ""))
    fmt = table.drop(columns=["safety_threshold"]).copy()
    for c in ("T_rms_rel_error", "J_rms_rel_error"):
        fmt[c] = fmt[c].map(_pct)
    for c in ("centre_rms_error", "rho_mean", "rho_max", "u_inf_max", "t_min_distance", "min_distance_median_ss"):
        fmt[c] = fmt[c].map(lambda v: f"{v:.3f}")
    for c in ("min_distance", "min_distance_rows"):
        fmt[c] = fmt[c].map(lambda v: f"{v:.3g}")
    hf = hetero.copy()
    for c in ("T_rms_rel_error", "J_rms_rel_error"):
        hf[c] = hf[c].map(_pct)
    for c in ("centre_rms_error", "u_inf_max", "t_min_distance", "min_distance_median_ss"):
        hf[c] = hf[c].map(lambda v: f"{v:.3f}")
    for c in ("min_distance", "min_distance_rows"):
        hf[c] = hf[c].map(lambda v: f"{v:.3g}")
    hf["dt"] = hf["dt"].map(lambda v: f"{v:g}")
    sf = sampling.copy()
    for c in ("error_dt", "error_dt_half"):
        sf[c] = sf[c].map(_pct)
    sf["ratio"] = sf["ratio"].map(lambda v: f"{v:.2f}")
    sf["sampling_share"] = sf["sampling_share"].map(lambda v: f"{100 * v:.0f} %")
    cf = contrast.copy()
    for c in ("max_abs_dT", "max_abs_dJ"):
        cf[c] = cf[c].map(lambda v: f"{v:.3g}")
    for c in ("rel_dT_rms", "rel_dJ_rms"):
        cf[c] = cf[c].map(lambda v: f"{100 * v:.3g} %")
    threshold = table["safety_threshold"].iloc[0]
    het = hetero.set_index("case")
    base_T, het_T = het.loc["base", "T_rms_rel_error"], het.loc["heterogeneous", "T_rms_rel_error"]
    het_J = het.loc["heterogeneous", "J_rms_rel_error"]
    s = sampling.set_index(["case", "quantity"])
    lines = [
        "# Section 3.4 — energetic swarm simulation", "",
        f"Command: `{cmd}`. Scenario: built-in `thesis-3.4` (A = B = 0.2, d_i = [2 sin t, 2 sin t], β_i = 3 per "
        "ERRATA 7, x_des = [5 cos t, 5 sin t], Table 11 states and coefficients, Table 12 sliding parameters, "
        "pseudo-inverse allocation (145), RK4 with dt = 1e-3), and `thesis-3.4-heterogeneous` (below). "
        "Deterministic: no seeds are involved.",
        "", "Steady-state window: the second half of the run. Errors are rms(y − y_des)/rms(y_des); "
        "ρ is the swarm size (100). Safety: `min_distance` is the closest approach of two members over the run, "
        "measured at every integration step (dt = 1e-3: the engine's step log, `safety` in summary.json), at "
        "`t_min_distance`, between the members `pair`; `min_distance_rows` is the same run measured at the output "
        "rows only (every 0.01 s), as this report did before: a pass between two rows is missed there. "
        f"`pairs_below` counts the pairs that came closer than {threshold:g}, half the balance distance "
        f"B/A = {2 * threshold:g} of (93)-(94); `min_distance_median_ss` is the median over the steady window (at "
        "the rows) of the closest pair's distance; `warnings` are the codes `workbench simulate` prints for the "
        "run (docs/cli.md).", "",
        fmt.to_markdown(index=False) if _has_tabulate() else _markdown_table(fmt), "",
        "Data: `steady_state.csv`; each case's time series is `<case>_swarm.csv`.", "",
        "Nothing in the three controllers bounds the distance between two members: the repulsion (94) only makes "
        "a close pass costly. In the base case members "
        f"{table.set_index('case').loc['base', 'pair'].replace('-', ' and ')} pass within "
        f"{table.set_index('case').loc['base', 'min_distance']:.3g} of each other at "
        f"t = {table.set_index('case').loc['base', 't_min_distance']:.4g} s, during the transient (the output rows "
        f"alone show {table.set_index('case').loc['base', 'min_distance_rows']:.3g}).", "",
        "## Base case (T_des = J_des = 5)", "",
        "![trajectories](base_trajectories.png)", "", "![size](base_size.png)", "",
        "![centre](base_centre.png)", "", "![temperature](base_temperature.png)", "",
        "![potential](base_potential.png)", "",
        "Inputs of the base run, unsaturated (pseudo-inverse (145), no bound), and its allocation residual (zero "
        "to rounding). The saturated runs of Figs. 12-13 are in Section 3.5's report.", "",
        "![inputs](base_inputs.png)", "",
        "## Higher temperature (J_des = 5)", "",
        *[f"![{c}]({c}_trajectories.png)" for c in ("T10", "T20", "T40")], "",
        "## Higher potential (T_des = 5)", "",
        *[f"![{c}]({c}_trajectories.png)" for c in ("J10", "J20", "J40")], "",
        "## Reading", "",
        "As in the thesis, raising T_des makes the members faster and sweep more area while J_des, and with it "
        "the spread, stays fixed; raising J_des enlarges the swarm (ρ grows roughly like √J_des for equal "
        "α_i). The centre error is set by the boundary layer ε_c = 1 of Table 12 and the disturbance, not by "
        "T_des or J_des.", "",
        "## A disturbance that reaches T and J", "",
        "Section 3.4's d_i is the same for every member. It moves the centre and nothing else: T (97) and J (101) "
        "are measured relative to the centre, so the rejection designed into (121) and (130) is never exercised, "
        "and the T and J errors above are not disturbance errors. The built-in `thesis-3.4-heterogeneous` "
        "pushes each member differently: d_i = a_i [sin(t + φ_i), cos(t + φ_i)] with a = (2.0, 1.2, 0.5, 1.6, "
        "0.8, 2.1) and φ_i = (i − 1)π/3, so |d_i| = a_i ≤ 2.1 < β_i = 3; everything else is `thesis-3.4`.", "",
        "**Controller off** (u^ext = 0 in (88), same initial state, integrator and dt; `open_loop.csv`): the "
        "change of T and J against the undisturbed swarm.", "",
        cf.to_markdown(index=False) if _has_tabulate() else _markdown_table(cf), "",
        "![open loop](open_loop.png)", "",
        "The homogeneous disturbance leaves T and J unchanged (to rounding); the heterogeneous one changes them.", "",
        "**Controller on**, with dt = 1e-3 and dt/2 (`disturbance_rejection.csv`):", "",
        hf.to_markdown(index=False) if _has_tabulate() else _markdown_table(hf), "",
        "![temperature](heterogeneous_temperature.png)", "", "![potential](heterogeneous_potential.png)", "",
        f"Against the heterogeneous disturbance the steady-state T and J errors are {_pct(het_T)} and "
        f"{_pct(het_J)} RMS (target: within 2 %), against {_pct(base_T)} and "
        f"{_pct(het.loc['base', 'J_rms_rel_error'])} in the base case. Safety: the closest pair is typically "
        f"{het.loc['heterogeneous', 'min_distance_median_ss']:.2f} apart in the steady window (median), but members "
        f"pass within {het.loc['heterogeneous', 'min_distance']:.3g} of each other at "
        f"t = {het.loc['heterogeneous', 't_min_distance']:.3g} s and {int(het.loc['heterogeneous', 'pairs_below'])} "
        "pairs come closer than the threshold: regulating T and J does not keep the members apart.", "",
        "**Which part is sampling error** (`sampling_error.csv`). The controller is sampled and held over dt, so "
        "part of each error shrinks with dt. If e(dt) = e0 + c·dt, then c·dt = 2(e(dt) − e(dt/2)): "
        "`sampling_share` is that part of e(dt).", "",
        sf.to_markdown(index=False) if _has_tabulate() else _markdown_table(sf), "",
        *[f"- {case}, {q}: error {_pct(s.loc[(case, q), 'error_dt'])} at dt, ratio e(dt)/e(dt/2) = "
          f"{s.loc[(case, q), 'ratio']:.2f}: {_verdict(s.loc[(case, q), 'ratio'])}."
          for case in ("base", "heterogeneous") for q in ("T", "J")], "",
        "An error that does not shrink with dt is set by the boundary layers ε_T = ε_J = 0.5 of Table 12 "
        "(saturated switching (122), (131)), inside which a disturbance is attenuated, not rejected exactly.", "",
    ]
    return "\n".join(lines)


def _markdown_table(frame: pd.DataFrame) -> str:
    head = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "---|" * len(frame.columns)
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([head, rule, *body])


def _has_tabulate() -> bool:
    try:
        import tabulate  # noqa: F401

        return True
    except ImportError:
        return False


if __name__ == "__main__":
    from workbench.errors import InputError

    try:
        sys.exit(main())
    except InputError as exc:  # e.g. --out exists without --force: one line, exit 2
        print(f"section_3_4.py: error: {exc}", file=sys.stderr)
        sys.exit(2)
