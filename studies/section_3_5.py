"""Section 3.5 study: control allocation with saturation and the feasibility map (Figs. 12-15).

1. Figs. 12-13: thesis-3.4 with saturated allocation (146) at ±5 (``workbench simulate
   --allocation saturated --u-max 5``): the clipped inputs of member 1 and the residual.
2. The map over the thesis domain (147)-(148) (ERRATA 8: thesis-3.4's scenario with T_des and
   J_des varied) by the scan of U: both readings u_sat_min and u_sat_robust, with the planes (150)
   fitted to each (Fig. 15), and the ordering u_lp_steady_max ≤ u_sat_min ≤ u_sat_robust ≤
   u_pinv_steady_max checked at every point.
3. The feasible set of U at (5, 5), (10, 10), (20, 5), (5, 20), (20, 20): the scan's intervals, a
   figure of every probe, and 20 probed U per point (drawn from a seed per point) re-run as plain
   closed loops (the window ``ClosedLoop.run`` runs, with the steady-window bound schedule: ±200
   before t_ss, ±U after) to confirm the classification.
4. ``--t-settle``: the transient readings at the five points with the first seconds left out.
5. Fig. 14: two-stage limits at T = J = 5: the transient reading before t_ss, u_sat_min after.

Usage::

    python studies/section_3_5.py --jit                                     # 7×7 grid, t_final 20 s
    python studies/section_3_5.py --jit --out reports/section_3_5 --force   # regenerates the committed report
    python studies/section_3_5.py --short    # 2×2 grid, t_final 8 s (used by tests)
    python studies/section_3_5.py --scheduler tcp://host:8786   # the map and the runs on a Dask cluster

The map's points, the five points' scans and their confirmation runs (one job per point) go to
the sweep executor: ``--workers N`` local processes (default all cores) or ``--scheduler
ADDRESS`` (:mod:`workbench.executors`).

Writes ``report.md`` with its figures into ``--out``: by default a new
``runs/study-section_3_5-<timestamp>/``.  The map's own folder (``OUT/map/``: feasibility.csv,
fit.json, ...) follows the rules of ``workbench feasibility``: a rerun with the same ``--out`` and
settings resumes it, ``--force`` recomputes it (replacing only what a map run wrote); the report's
files in ``--out`` are written in place.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.config.scenario import load_scenario
from workbench.config.settings import Compile
from workbench.feasibility import FeasibilitySettings, compute_point, parse_spec, run_grid
from workbench.executors import Job, add_sweep_arguments, parse_workers, run_jobs, sweep_executor
from workbench.feasibility.point import point_scenario
from workbench.feasibility.scan import Verdict, intervals_of
from workbench.feasibility.store import point_filename, read_point_scan, write_point_scan
from workbench.io import atomic_write_json, atomic_write_text, study_folder
from workbench.plots import headless_backend, save_figure
from workbench.progress import Progress
from workbench.plots import feasibility as figs
from workbench.simulation.engine import BoundSchedule
from workbench.systems.closed_loop import ClosedLoop

ROOT = Path(__file__).resolve().parents[1]


def say(msg: str) -> None:
    print(f"[section_3_5 {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def window_stats(result, t_ss: float) -> dict:
    tr = result.step_t < t_ss - 1e-12
    ss = ~tr
    finite = lambda a: float(np.nanmax(a)) if np.isfinite(a).any() else float("nan")  # noqa: E731
    return {"transient_residual_max": finite(result.step_residual[tr]) if tr.any() else float("nan"),
            "steady_residual_max": finite(result.step_residual[ss]),
            "u_inf_max": finite(result.step_u_inf)}


def fmt(v, spec=".2f") -> str:
    return "—" if v is None or v != v else format(v, spec)





FIVE = ((5.0, 5.0), (10.0, 10.0), (20.0, 5.0), (5.0, 20.0), (20.0, 20.0))
N_CONFIRM = 20


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="2×2 grid at t_final 8 s (for tests)")
    ap.add_argument("--out", type=Path, default=None,
                    help="report folder (default a new runs/study-section_3_5-<timestamp>/; the committed report: "
                         "--out reports/section_3_5 --force); an existing one's map is resumed")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_sweep_arguments(ap)
    ap.add_argument("--force", action="store_true", help="recompute the map instead of resuming it")
    jit = ap.add_mutually_exclusive_group()  # default: simulation.compile = auto (the map compiles)
    jit.add_argument("--jit", action="store_true", help="compile every run's step, the figures' runs too")
    jit.add_argument("--no-jit", action="store_true", help="run everything interpreted (slow: the map ~10x)")
    ap.add_argument("--resolution", type=float, default=0.05, help="δ of the map's scan (default 0.05)")
    ap.add_argument("--tolerance", type=float, default=None,
                    help="refinement of the map's boundaries (default the scan's 0.025)")
    ap.add_argument("--settle-points", default="all", help="'all' five points, or e.g. '10,10;20,5' for the "
                                                              "--t-settle comparison")
    ap.add_argument("--t-settle", type=float, default=2.0, help="settling window left out of the transient "
                                                                  "reading in the comparison (default 2 s; 0: skip)")
    ap.add_argument("--map", type=Path, default=None,
                    help="the map's folder (default OUT/map); an existing one with the same settings is resumed")
    args = ap.parse_args(argv)
    args.workers = parse_workers(args.workers)
    # the executor first: a bad --workers or an unreachable --scheduler fails before --out is touched
    with sweep_executor(args.workers, args.scheduler) as pool:
        return _study(args, pool)


def _study(args, pool) -> int:
    headless_backend()  # figures off-screen (unless MPLBACKEND says otherwise)
    # an existing --out is continued (its map resumed, or recomputed with --force): study_folder's force
    out: Path = study_folder(args.out, "section_3_5", force=True)
    t_final = 8.0 if args.short else 20.0
    T_spec, J_spec = ("5,20", "5,20") if args.short else ("5:20:7", "5:20:7")
    base = load_scenario("thesis-3.4", {"simulation.t_final": t_final})
    t_ss = base.simulation.steady_state_start
    compile_ = Compile.JIT if args.jit else Compile.NONE if args.no_jit else base.simulation.compile

    # ---- Figs. 12-13
    say(f"Figs. 12-13: saturated allocation at ±5, t_final {t_final:g} s")
    sat5 = ClosedLoop(base.with_overrides({"allocation.method": "saturated", "allocation.u_max": 5.0}),
                      compile=compile_).run()
    save_figure(figs.saturated_inputs(sat5, agent=1, bounds=[(0, t_final, 5.0)]), out / "fig12_inputs_u5.png")
    save_figure(figs.residual(sat5), out / "fig13_residual_u5.png")
    s5 = window_stats(sat5, t_ss)

    # ---- the map (Fig. 15), by the scan
    say(f"feasibility map --T {T_spec} --J {J_spec} --resolution {args.resolution:g} (progress below)")
    settings = FeasibilitySettings.from_scenario(base, resolution=args.resolution, tolerance=args.tolerance,
                                                 compile=compile_)
    map_dir = args.map or out / "map"
    resume = (map_dir / "feasibility.csv").exists() and not args.force
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]  # what else the machine ran shows in the wall time
    grid = run_grid(settings, parse_spec(T_spec), parse_spec(J_spec), map_dir, workers=args.workers,
                    scheduler=args.scheduler, resume=resume, force=args.force, files=("timing.json",), progress=not args.quiet)
    map_wall = time.perf_counter() - t0
    timing = map_dir / "timing.json"  # the wall time of the run that computed the map (a resume keeps it)
    if not grid.skipped:
        atomic_write_json(timing, {"wall_s": map_wall, "workers": args.workers or args.scheduler or "all cores",
                                   "points": len(grid.results), "cpu_count": os.cpu_count(),
                                   "load_average_at_start": load0, "load_average_at_end": os.getloadavg()[0]})
    elif timing.exists():
        import json

        recorded = json.loads(timing.read_text())
        map_wall, load0 = float(recorded["wall_s"]), recorded.get("load_average_at_start")
    figs.write_map_figures(grid.results, grid.fit, map_dir)
    for name in ("surface", "contour", "surface_robust"):
        if (map_dir / f"{name}.png").exists():
            shutil.copyfile(map_dir / f"{name}.png", out / f"fig15_{name}.png")

    # ---- the five points: scans at δ = 0.05 (from the map when it has them), figure, plain runs
    points = [pt for pt in FIVE if pt in {(r.T_des, r.J_des) for r in grid.results}] if args.short else list(FIVE)
    five_settings = FeasibilitySettings.from_scenario(base, compile=compile_)
    extra = []
    s_settle = None
    if args.t_settle > 0 and not args.short:  # computed in the same pool as the five points
        s_settle = FeasibilitySettings.from_scenario(base, compile=compile_, t_settle=args.t_settle)
        which = list(FIVE) if args.settle_points == "all" else \
            [tuple(float(x) for x in pt.split(",")) for pt in args.settle_points.split(";")]
        extra = [(s_settle, pt) for pt in which if pt in FIVE]
    five, settle = _five_points(five_settings, grid, map_dir, points, out / "five", pool,
                                reuse=args.resolution == five_settings.resolution and
                                settings.tolerance == five_settings.tolerance, extra=extra, quiet=args.quiet)
    stored = {(T, J): read_point_scan(folder / "points" / point_filename(T, J)) for (T, J), (_, folder) in five.items()}
    save_figure(figs.feasible_sets({f"T={T:g}, J={J:g}": rows for (T, J), rows in stored.items()}),
                out / "feasible_sets.png")
    # the feasible intervals from the stored scans (points/T_J.csv): a map read back from disk has
    # no scan objects, and a resumed study must write the report a fresh one writes
    intervals = {pt: tuple(_stored_intervals(rows[w], five_settings.u_upper) for w in ("steady", "transient"))
                 for pt, rows in stored.items()}
    say("plain closed-loop runs at 20 probed U per point")
    with Progress(len(five), "section 3.5: confirmation runs", unit=" points", enabled=not args.quiet) as bar:
        jobs = [Job(confirm_point, (five_settings, pt, stored[pt]["steady"], t_ss), f"T={pt[0]!r} J={pt[1]!r}",
                    f"T={pt[0]:g} J={pt[1]:g}: {N_CONFIRM} runs") for pt in five]
        confirm = dict(zip(five, run_jobs(pool, jobs, bar)))
    atomic_write_json(out / "confirmation.json", {f"{T:g}_{J:g}": rows for (T, J), rows in confirm.items()})


    # ---- Fig. 14: two-stage limits at T = J = 5
    p55 = next((r for r in grid.results if (r.T_des, r.J_des) == (5.0, 5.0)), None)
    fig14 = None
    if p55 is not None and p55.u_sat_robust is not None and p55.u_sat_robust_transient is not None:
        say("Fig. 14: two-stage limits at T = J = 5")
        U_tr, U_ss = p55.u_sat_robust_transient, p55.u_sat_robust
        two = ClosedLoop(base.with_overrides({"allocation.method": "saturated", "allocation.u_max": U_ss,
                                              "allocation.u_max_transient": U_tr, "allocation.t_transient": t_ss}),
                         compile=compile_).run()
        save_figure(figs.saturated_inputs(two, agent=1, bounds=[(0, t_ss, U_tr), (t_ss, t_final, U_ss)],
                                          title=f"Two-stage limits: ±{U_tr:.2f} before t = {t_ss:g} s, ±{U_ss:.2f} "
                                                "after (cf. Fig. 14)"), out / "fig14_two_stage.png")
        fig14 = (U_tr, U_ss, window_stats(two, t_ss))

    say("writing report.md")
    atomic_write_text(out / "report.md", report(args, t_final, t_ss, T_spec, J_spec, s5, grid,
                                                MapTiming(map_wall, load0), five, confirm,
                                                settle, fig14, intervals=intervals))
    say(f"done: {out / 'report.md'}")
    return 0


def _five_points(settings, grid, map_dir, points, folder, pool, reuse: bool, extra=(),
                 quiet: bool = False) -> tuple[dict, dict]:
    """({(T, J): (PointResult, folder holding points/T_J.csv)}, {(T, J): PointResult of ``extra``}): the
    map's own scans when they are at the same resolution, else computed here; ``extra`` (settings,
    point) pairs (the --t-settle comparison) run in the same pool (``pool``: the study's sweep executor)."""
    have = {(r.T_des, r.J_des): r for r in grid.results}
    out, todo = {}, []
    for pt in points:
        if reuse and pt in have and (map_dir / "points" / point_filename(*pt)).exists():
            out[pt] = (have[pt], map_dir)
        else:
            todo.append(pt)
    settle = {}
    if todo or extra:
        say(f"scans at δ = {settings.resolution:g} for {len(todo)} of the five points, {len(extra)} with --t-settle")
        jobs = [Job(compute_point, (settings, *pt), f"T={pt[0]!r} J={pt[1]!r}", f"T={pt[0]:g} J={pt[1]:g}")
                for pt in todo]
        jobs += [Job(compute_point, (s, *pt), f"T={pt[0]!r} J={pt[1]!r} t_settle", f"T={pt[0]:g} J={pt[1]:g} with "
                     "--t-settle") for s, pt in extra]
        with Progress(len(jobs), "section 3.5: five points", unit=" points", enabled=not quiet) as bar:
            results = run_jobs(pool, jobs, bar)
        for pt, r in zip(todo, results):
            write_point_scan(folder, r)
            out[pt] = (r, folder)
        settle = {pt: r for (_, pt), r in zip(extra, results[len(todo):])}
    return {pt: out[pt] for pt in points}, settle


def confirm_point(settings, pt, steady_rows, t_ss: float, n: int = N_CONFIRM) -> list[dict]:
    """Re-run 20 probed U (seeded by the point) as plain closed loops: the window ``ClosedLoop.run``
    runs from t = 0, with ``allocation.u_max = U``, ``u_max_transient = --u-upper`` before t_ss
    (``workbench simulate --u-max U --set allocation.u_max_transient=200 --set
    allocation.t_transient=t_ss``).  Verdict: every step of the steady window meets ν (1e-6‖ν‖)."""
    T, J = pt
    rng = np.random.default_rng(int(1000 * T + J))
    probes = [r for r in steady_rows if r["source"] in ("scan", "refine")]
    ok = [r for r in probes if r["feasible"]]
    bad = [r for r in probes if not r["feasible"]]
    k_ok = min(len(ok), max(n // 2, n - len(bad)))
    pick = [ok[i] for i in rng.choice(len(ok), k_ok, replace=False)] if ok else []
    pick += [bad[i] for i in rng.choice(len(bad), min(len(bad), n - len(pick)), replace=False)] if bad else []
    sc = point_scenario(settings, T, J)
    loop = ClosedLoop(sc.with_overrides({"allocation.u_max": 1.0, "allocation.u_max_transient": settings.u_upper,
                                         "allocation.t_transient": t_ss}), compile=settings.compile)
    e = loop.engine
    sim = sc.simulation
    k_ss = int(math.ceil(sim.steady_state_start / sim.dt - 1e-9))
    rows = []
    for r in sorted(pick, key=lambda r: r["U"]):
        U = r["U"]
        loop.bounds = BoundSchedule.symmetric(U, e.N, U_transient=settings.u_upper, t_switch=t_ss)
        traj = e.run_window(e.initial_state(loop.initial_state()), 0, sim.n_steps, loop.bounds)
        met = traj.log.met(settings.residual_tolerance)
        steady_ok = bool(traj.status.finished and met[k_ss:].all() and len(met) == sim.n_steps)
        first = None if steady_ok else float(traj.log.t[k_ss:][~met[k_ss:]][0]) if (~met[k_ss:]).any() else None
        rows.append({"U": U, "scan": bool(r["feasible"]), "plain": steady_ok, "scan_t_violation": r["t_violation"],
                     "plain_t_violation": first})
    return rows


def _iv(intervals, upper) -> str:
    return ", ".join(f"[{a:.3f}, {'u_upper' if b >= upper else format(b, '.3f')}]" for a, b in intervals)


def _stored_intervals(rows, upper: float) -> str:
    """The feasible intervals of a window's ``read_point_scan`` rows, as the report prints them."""
    if not rows:
        return "—"
    verdicts = [Verdict(x["U"], x["feasible"], x["t_violation"], x["u_used"], x["source"]) for x in rows]
    return _iv(intervals_of(verdicts, upper), upper)


@dataclass(frozen=True)
class MapTiming:
    """The map's wall time and the machine's load average when it started (map/timing.json)."""

    wall_s: float
    load_average: float | None


def report(args, t_final, t_ss, T_spec, J_spec, s5, grid, timing: MapTiming, five, confirm, settle, fig14, *,
           intervals: dict) -> str:
    map_wall, load0 = timing.wall_s, timing.load_average
    fit = grid.fit
    short = args.short
    res = grid.results
    cmd = "python studies/section_3_5.py" + (" --short" if short else "") + (" --jit" if args.jit else "") + \
        (" --no-jit" if args.no_jit else "") + \
        (f" --resolution {args.resolution:g}" if args.resolution != 0.05 else "") + \
        (f" --tolerance {args.tolerance:g}" if args.tolerance is not None else "") + \
        (f" --settle-points '{args.settle_points}'" if args.settle_points != "all" else "") + \
        ("" if args.out is None else f" --out {args.out}") + (" --force" if args.force else "")
    L = []
    L.append("# Section 3.5: control allocation with saturation and the feasibility map\n")
    L.append(f"Generated by `{cmd}`. Scenario `thesis-3.4` "
             "(A = B = 0.2, d_i = 2 sin t, x̄_des = [5 cos t, 5 sin t], Tables 11-12; ERRATA 8: the thesis does not "
             f"say which scenario Fig. 15 used), dt = 1e-3, t ∈ [0, {t_final:g}] s, steady-state window "
             f"[{t_ss:g}, {t_final:g}] s.{' **Short mode**: 2×2 grid, 8 s horizon.' if short else ''}\n")
    L.append("## Figs. 12-13: saturation at ±5\n")
    L.append("![Fig. 12](fig12_inputs_u5.png)\n\n![Fig. 13](fig13_residual_u5.png)\n")
    L.append(f"With every |u_i| ≤ 5 the allocation (146) is infeasible and the best effort misses ν: "
             f"max ‖Bu − ν‖ = {s5['transient_residual_max']:.3g} before t_ss and {s5['steady_residual_max']:.3g} after "
             "(Fig. 13's message: ±5 is well below the minimum allowable value).\n")
    L.append("## The feasible set of U is not an interval\n")
    L.append("Each bound U gives a different closed-loop trajectory (the allocation moves the swarm through the null "
             "space of B differently), so feasibility is not monotone in U. The map therefore comes from a **scan**: "
             "every U = floor + j·δ (δ = 0.05) from the LP floor (max u_lp along the (145) run) up to the (145) run's own "
             "max|u| (every U above it *is* that run, so it works, up to u_upper = 200), each boundary between a working "
             "and a failing neighbour refined by bisection to 0.025, all U of a window in one batched engine call, each "
             "starting where its run leaves the (145) run (before that step the two runs are the same, bit for bit). "
             "Two readings: **u_sat_min**, the least U shown to work, and **u_sat_robust**, the least U from which every "
             "probed U up to u_upper works (the lower end of (149)'s operating interval); **n_intervals** counts the "
             "disjoint feasible intervals found. Nothing is claimed between two neighbouring probes. Definitions: "
             "`docs/feasibility.md`.\n")
    L.append("### The five points\n")
    L.append("| (T, J) | steady intervals | u_sat_min | u_sat_robust | transient intervals | tr. min | tr. robust | "
             "binding t (tr.) | plain runs agreeing |")
    L.append("|---|---|---:|---:|---|---:|---:|---:|---:|")
    for (T, J), (r, _) in five.items():
        rows = confirm.get((T, J), [])
        agree = sum(x["scan"] == x["plain"] for x in rows)
        n_ok = sum(x["scan"] for x in rows)
        steady_iv, transient_iv = intervals[(T, J)]
        L.append(f"| ({T:g}, {J:g}) | {steady_iv} | {fmt(r.u_sat_min, '.3f')} | "
                 f"{fmt(r.u_sat_robust, '.3f')} | {transient_iv} | "
                 f"{fmt(r.u_sat_min_transient, '.3f')} | {fmt(r.u_sat_robust_transient, '.3f')} | "
                 f"{fmt(r.t_binding_transient, '.3f')} | {agree}/{len(rows)} ({n_ok} working, {len(rows) - n_ok} failing) |")
    L.append("")
    L.append("![feasible sets](feasible_sets.png)\n")
    L.append("Each probe is a tick at its U (green: meets ν at every step of the window; red dot: fails, at the time "
             "plotted on the right axis). The scans are in `map/points/T_J.csv` (or `five/points/`): window, U, "
             "feasible, first violation time, max|u| used, and whether the U was scanned, refined or implied by the "
             "(145) run.\n")
    all_agree = all(x["scan"] == x["plain"] for rows in confirm.values() for x in rows)
    L.append(f"**Plain closed-loop runs.** At each point, 20 of the scanned U (seeded by the point; working and failing "
             "ones) were re-run from t = 0 as the window `ClosedLoop.run` runs (what `workbench simulate --u-max U --set "
             f"allocation.u_max_transient=200 --set allocation.t_transient={t_ss:g}` runs), one run per U: "
             f"{'every' if all_agree else 'not every'} classification agrees (`confirmation.json`).\n")
    if settle:
        L.append(f"### `--t-settle {args.t_settle:g}`: the transient reading without the first seconds\n")
        L.append("| (T, J) | tr. min | tr. robust | binding t | with t_settle: tr. min | tr. robust | binding t |")
        L.append("|---|---:|---:|---:|---:|---:|---:|")
        for pt, (r, _) in five.items():
            q = settle.get(pt)
            if q is None:
                continue
            L.append(f"| ({pt[0]:g}, {pt[1]:g}) | {fmt(r.u_sat_min_transient)} | {fmt(r.u_sat_robust_transient)} | "
                     f"{fmt(r.t_binding_transient, '.3f')} | {fmt(q.u_sat_min_transient)} | "
                     f"{fmt(q.u_sat_robust_transient)} | {fmt(q.t_binding_transient, '.3f')} |")
        L.append("")
        L.append(settle_text(five, settle, args.t_settle))
    L.append("## The map\n")
    ordered = [r for r in res if None not in (r.u_lp_steady_max, r.u_sat_min, r.u_sat_robust, r.u_pinv_steady_max)]
    ok_order = [r for r in ordered if r.u_lp_steady_max <= r.u_sat_min <= r.u_sat_robust <= r.u_pinv_steady_max + 1e-9]
    coarse = args.resolution != 0.05
    if coarse:
        L.append(f"**The 7×7 map here is scanned at δ = {args.resolution:g}** (boundaries refined to "
                 f"{(args.tolerance or 0.025):g}), not 0.05: at δ = 0.05 the 49 points cost "
                 "more than this session's loaded machine allowed (see `benchmarks/bench_feasibility.py` and the "
                 "timings below). The five points above are scanned at δ = 0.05. A coarse scan can miss feasible "
                 "islands narrower than δ, so its u_sat_min may lie above the fine one; its u_sat_robust is the lower "
                 "end of the last interval *it* saw.\n")
    L.append(f"`workbench feasibility --grid --T {T_spec} --J {J_spec}{' --no-jit' if args.no_jit else ''}"
             f"{f' --resolution {args.resolution:g}' if coarse else ''}"
             f"{f' --tolerance {args.tolerance:g}' if args.tolerance is not None else ''}` "
             f"(wall time: {map_wall:.0f} s{', recorded when the map was computed (map/timing.json)' if grid.skipped else ''}). "
             f"u_lp_steady_max ≤ u_sat_min ≤ u_sat_robust ≤ u_pinv_steady_max holds at {len(ok_order)} of "
             f"{len(res)} points.\n")
    if not coarse and not short:
        L.append(f"This is the default map: δ = 0.05, every scanned U of every point classified by its own closed-loop "
                 f"run (or, above the (145) run's max|u|, by that run). The issue's target is under 3 minutes on 2 "
                 f"cores; this run took {map_wall / 60:.1f} min of wall time, on "
                 + (f"the Dask cluster at {args.scheduler}" if args.scheduler else
                    f"{args.workers or os.cpu_count()} worker processes of a {os.cpu_count()}-core machine") +
                 f"{f' (load average {load0:.1f} when it started: map/timing.json)' if load0 is not None else ''}. "
                 "Where a point's time goes, and what was measured: "
                 "`benchmarks/README.md` (feasibility) and `docs/feasibility.md` (cost of the scan).\n")
    L.append("| T_des | J_des | u_sat_min | u_sat_robust | intervals | tr. min | tr. robust | tr. intervals | binding t (tr.) | "
             "u_lp_steady_max | u_pinv_steady_max | runs | status | wall [s] |")
    L.append("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|")
    for r in res:
        L.append(f"| {r.T_des:g} | {r.J_des:g} | {fmt(r.u_sat_min)} | {fmt(r.u_sat_robust)} | {fmt(r.n_intervals, 'd')} | "
                 f"{fmt(r.u_sat_min_transient)} | {fmt(r.u_sat_robust_transient)} | {fmt(r.n_intervals_transient, 'd')} | "
                 f"{fmt(r.t_binding_transient, '.3f')} | {fmt(r.u_lp_steady_max)} | {fmt(r.u_pinv_steady_max)} | "
                 f"{r.n_runs} | {r.status} | {r.wall_s:.0f} |")
    L.append("")
    L.append("![u_sat_min surface](fig15_surface.png)\n\n![u_sat_robust surface](fig15_surface_robust.png)\n\n"
             "![contour](fig15_contour.png)\n")
    L.append("### Planes (150): reading ≤ c0 + c1 T + c2 J\n")
    L.append("| reading | plane | c0 | c1 | c2 | max violation | mean height above the points |")
    L.append("|---|---|---:|---:|---:|---:|---:|")
    fits = [("u_sat_min", fit)] + list((fit.get("readings") or {}).items())
    for key, f in fits:
        for name, label in (("tight", "tight (LP)"), ("least_squares", "least squares"), ("thesis", "thesis")):
            c = f.get(name)
            if c:
                L.append(f"| {key} | {label} | {c['c0']:.2f} | {c['c1']:.3f} | {c['c2']:.3f} | "
                         f"{fmt(c.get('max_violation'), '.3g')} | {fmt(c.get('mean_height_above'))} |")
    L.append("")
    L.append("## What the non-monotonicity means for the plane (150)\n")
    L.append(plane_text(res, fit))
    if fig14:
        U_tr, U_ss, st = fig14
        L.append("## Fig. 14: two-stage limits at T = J = 5\n")
        L.append("![Fig. 14](fig14_two_stage.png)\n")
        L.append(f"±{U_tr:.2f} (the transient's u_sat_robust) before t_ss = {t_ss:g} s and ±{U_ss:.2f} (u_sat_robust) "
                 f"after, in one `ClosedLoop` run: max ‖Bu − ν‖ = {st['transient_residual_max']:.3g} before t_ss and "
                 f"{st['steady_residual_max']:.3g} after. The steady readings were scanned with the transient at ±200, so "
                 "the state entering the steady window differs here; a residual above round-off after t_ss shows that the "
                 "two readings are not independent.\n")
    L.append("## What differs from the thesis, and why\n")
    L.append(differences(grid, fit).replace("a scan of U at 0.05", f"a scan of U at {args.resolution:g}"))
    return "\n".join(L) + "\n"


def settle_text(five, settle, t_settle) -> str:
    moved = [pt for pt, (r, _) in five.items() if pt in settle and r.u_sat_robust_transient is not None and
             settle[pt].u_sat_robust_transient is not None and
             abs(settle[pt].u_sat_robust_transient - r.u_sat_robust_transient) > 0.05]
    early = [pt for pt, (r, _) in five.items() if r.t_binding_transient is not None and r.t_binding_transient < t_settle]
    n_set = len(settle)
    return (f"Without a settling window the transient's binding instant lies before t = {t_settle:g} s at {len(early)} of "
            f"{len(five)} points: there Table 11's initial state (T(0) ≈ 14.5), not (T_des, J_des), sets the transient "
            f"reading. Leaving [0, {t_settle:g}) s out (run at the allowed bound ±200 there) changes the transient robust "
            f"reading by more than 0.05 at {len(moved)} of the {n_set} point(s) computed with it; what is left is the cost of steering from "
            "the settled state to the targets.\n")


def plane_text(res, fit) -> str:
    have = [r for r in res if r.u_sat_min is not None and r.u_sat_robust is not None]
    if not have:
        return "No point has both readings.\n"
    multi = [r for r in have if (r.n_intervals or 0) > 1]
    gap = max(have, key=lambda r: r.u_sat_robust - r.u_sat_min)
    f_rob = (fit.get("readings") or {}).get("u_sat_robust") or {}
    t_min, t_rob = fit.get("tight") or {}, f_rob.get("tight") or {}
    P = [f"At {len(multi)} of {len(have)} points the feasible set of U has more than one interval; the two readings "
         f"differ by up to {gap.u_sat_robust - gap.u_sat_min:.2f} (at T = {gap.T_des:g}, J = {gap.J_des:g}: "
         f"{gap.u_sat_min:.2f} vs {gap.u_sat_robust:.2f})."]
    P.append("The thesis's (149)-(151) read u_sat_min as a threshold: every U_sat between it and u_sat_max works. That "
             "is u_sat_robust, not the least U that works: a bound inside a feasible island below it works for this "
             "trajectory, but one 0.05 away fails, so it is not an operating region. A plane (150) meant to bound the "
             "operating region must therefore lie above u_sat_robust, and any plane fitted to a bisection's answer "
             "lies above whichever of the two readings its midpoints happened to find.")
    if t_min and t_rob:
        P.append(f"Fitted here: the tight plane over u_sat_min is c0 = {t_min['c0']:.2f}, c1 = {t_min['c1']:.3f}, "
                 f"c2 = {t_min['c2']:.3f}; over u_sat_robust c0 = {t_rob['c0']:.2f}, c1 = {t_rob['c1']:.3f}, "
                 f"c2 = {t_rob['c2']:.3f}.")
        th = f_rob.get("thesis") or {}
        if th.get("max_violation") is not None:
            P.append("The thesis's plane (12 + 1.45 T − 0.20 J) " +
                     ("lies at or above u_sat_robust at every point" if th["max_violation"] <= 0 else
                      f"lies below u_sat_robust somewhere (by up to {th['max_violation']:.2f})") + " on this scenario.")
    P.append("Because the readings jump between intervals as (T, J) moves, neither surface is smooth, and a plane is an "
             "envelope, not a model of it: the distance between the tight plane and the points (mean height above) is "
             "the price of the linear form.")
    return " ".join(P) + "\n"


def differences(grid, fit) -> str:
    """The closing paragraph, every claim in it checked against the numbers above."""
    tight = fit.get("tight") or {}
    th = fit.get("thesis") or {}
    have = [r for r in grid.results if r.u_sat_min is not None]
    P = []
    if tight:
        c1, c2 = tight["c1"], tight["c2"]
        signs = ("as in the thesis" if c1 > 0 > c2 else "unlike the thesis")
        P.append(f"The tight plane has c1 = {c1:.2f} and c2 = {c2:.2f} (thesis 1.45 and −0.20): u_sat_min "
                 f"{'grows' if c1 > 0 else 'does not grow'} with the temperature and "
                 f"{'falls' if c2 < 0 else 'does not fall'} with the potential, {signs}; c0 = {tight['c0']:.2f} "
                 "(thesis 12.0).")
    if th.get("max_violation") is not None:
        if th["max_violation"] <= 0:
            P.append(f"The thesis plane lies at or above every computed point, on average {th['mean_height_above']:.1f} "
                     "above it: on this scenario it is a valid but loose bound (149)-(151).")
        else:
            worst = max(have, key=lambda r: r.u_sat_min - (12.0 + 1.45 * r.T_des - 0.2 * r.J_des))
            P.append(f"The thesis plane lies below some computed points (by up to {th['max_violation']:.2f}, worst at "
                     f"T = {worst.T_des:g}, J = {worst.J_des:g}): on this scenario it is not a bound everywhere.")
    P.append(
        "Exact agreement cannot be expected. (i) The thesis found its minima by trial and error with SNOPT and does "
        "not give the scenario, horizon, initial states or feasibility tolerance behind Fig. 15 (ERRATA 8); here they "
        "are thesis-3.4's, with a scan of U at 0.05 and a residual of at most 1e-6‖ν‖ at every step of the steady "
        "window. (ii) u_sat_min is a closed-loop quantity: a lower bound changes the trajectory (through the null "
        "space of B), so it lies between the per-instant LP bound along its own run (u_lp_steady_max) and the "
        "pseudo-inverse's peak (u_pinv_steady_max), and depends on the whole run, not on (T, J) alone. (iii) The "
        "thesis's Fig. 14 numbers (±25 transient, ±36 steady) contradict its own text (ERRATA 12); only the method "
        "carries over.")
    far = sorted((r for r in have if r.u_lp_steady_max is not None and r.u_sat_robust is not None and
                  r.u_sat_robust - r.u_lp_steady_max > 1.0),
                 key=lambda r: r.u_lp_steady_max - r.u_sat_min)
    if far:
        listed = ", ".join(f"({r.T_des:g}, {r.J_des:g}): {r.u_sat_robust:.2f} vs {r.u_lp_steady_max:.2f}" for r in far[:4])
        P.append(f"At {len(far)} of {len(have)} points u_sat_robust lies more than 1 above the LP bound along the run at "
                 f"u_sat_min ({listed}{', ...' if len(far) > 4 else ''}): the closed loop's own reaction to a lower bound "
                 "costs that much.")
    tr_higher = [r for r in have if r.u_sat_robust_transient is not None and r.u_sat_robust is not None and
                 r.u_sat_robust_transient > r.u_sat_robust]
    if have:
        P.append(f"The transient's robust reading exceeds the steady one at {len(tr_higher)} of {len(have)} points (the "
                 "thesis's text expects the transient to need more).")
    P.append("The general bound (152)-(153) with time-varying T_des(t), J_des(t) is not computed: see "
             "docs/feasibility.md (\"The general bound (152)-(153)\") for why.")
    return " ".join(P) + "\n"


if __name__ == "__main__":
    from workbench.errors import InputError

    try:
        sys.exit(main())
    except InputError as exc:  # e.g. an --out that is a file: one line, exit 2
        print(f"section_3_5.py: error: {exc}", file=sys.stderr)
        sys.exit(2)
