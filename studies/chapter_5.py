"""Chapter 5 study: the two-layer WMR swarm (Sections 5.2-5.4), the T_swarm study, the camera in
the loop, the actuated plant with identified servos, and the point-ahead controller.

Usage::

    python studies/chapter_5.py                                   # full study (20 s runs)
    python studies/chapter_5.py --out reports/chapter_5 --force   # regenerates the committed report
    python studies/chapter_5.py --short         # 2 s runs, two T_swarm values (used by the tests)
    python studies/chapter_5.py --solver dual   # the allocation (146) as the scenarios say
    python studies/chapter_5.py --scheduler tcp://host:8786   # the T_swarm runs on a Dask cluster

The runs of the two T_swarm studies are jobs on the sweep executor: ``--workers N`` local
processes (default all cores) or ``--scheduler ADDRESS`` (:mod:`workbench.executors`); the
headline and actuated runs (which write run folders and figures) run in this process.

``--out`` defaults to a new ``runs/study-chapter_5-<timestamp>/``; the runs go into subfolders of
it, written in place, so an existing non-empty ``--out`` is written over only with ``--force``
(the study overwrites its own files and deletes nothing: :func:`workbench.io.study_folder`).

``--solver auto`` (default) runs the allocation (145) first and keeps the run when u^ext never
left the box ±u_max -- (145) is then the solution of (146) at every step, which is exactly the
check the engine's dual strategy makes per step -- and reruns with the dual strategy of (146)
otherwise.  The actuated rows are the ``workbench simulate`` commands the report quotes, run as
quoted (the scenarios' own allocation), with the servos this study fits once from the committed
data (``wmr_identified.json`` beside the report).

Writes ``reports/chapter_5/report.md`` with ``headline.csv``, ``t_swarm.csv``, ``t_swarm_robots.csv``
(the T_swarm study with robot-specific disturbances), ``actuated.csv`` (with the command of each
row), ``wmr_identified.json`` and ``identified_servos.json`` (the servos fitted from
data/identification/wmr_multi.csv), ``t_swarm.png``, ``t_swarm_robots.png`` and the figures of the
thesis-5.2, thesis-5.4, thesis-5.4-actuated and thesis-5.4-lab-actuated runs in their sub-folders.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from workbench.config.scenario import read_scenario
from workbench.executors import Job, add_sweep_arguments, parse_workers, run_jobs, sweep_executor
from workbench.io import atomic_write_csv, atomic_write_text, study_folder
from workbench.progress import Progress
from workbench.plots import headless_backend, new_figure, save_figure
from workbench.systems import wmr_swarm as W

ROOT = Path(__file__).resolve().parents[1]
T_SWARM = (0.04, 0.1, 0.2, 0.5, 1.0, 2.0)  # one camera frame (0.04 s) to twice the thesis's 1 s
CAMERA = {"camera.rate": 25.0, "camera.noise": 0.005, "camera.noise_heading": 0.01, "camera.seed": 0}
#: the second T_swarm study's robot-specific disturbances (issue 23): WMR i gets Section 5.4's
#: [sin 2t, sin 2t] with its own phase 2π(i−1)/M and amplitude 1 + SPREAD·u_i, u_i ~ U(−1, 1) from
#: numpy's default_rng(DISTURBANCE_SEED)
DISTURBANCE_SEED = 23
DISTURBANCE_SPREAD = 0.25
#: the identified servos (the JSON of ``workbench identify --json``), written beside the report
IDENTIFIED = "wmr_identified.json"


def scenario(name, overrides):
    raw, nm = read_scenario(name, overrides)
    return W.load(raw, nm)


def run(name, overrides, solver, t_final=None, bar=None):
    """One run; returns (result, allocation used).  ``bar`` (a :class:`~workbench.progress.Progress`
    of runs) advances by one."""
    if bar is not None:
        try:
            return _run(name, overrides, solver, t_final)
        finally:
            bar.advance(note=f"{name} {' '.join(f'{k}={v}' for k, v in overrides.items())}".strip())
    return _run(name, overrides, solver, t_final)


def _run(name, overrides, solver, t_final=None):
    ov = dict(overrides)
    if t_final is not None:
        ov["simulation.t_final"] = t_final
    if solver == "auto":
        r = W.simulate(scenario(name, {**ov, "allocation.method": "pinv"}))
        U = scenario(name, ov).swarm.allocation.u_max
        if r.completed and r.u_ext_max <= U * (1 + 1e-9):
            return r, "(145) = (146): box never left"
        return W.simulate(scenario(name, {**ov, "allocation.solver": "dual"})), "(146) dual"
    r = W.simulate(scenario(name, {**ov, "allocation.solver": solver}) if solver != "pinv"
                   else scenario(name, {**ov, "allocation.method": "pinv"}))
    return r, {"pinv": "(145)", "dual": "(146) dual", "qpoases": "(146) qpOASES"}[solver]


def row(label, r, allocation):
    """One table row from a run (a WmrSwarmResult) or from its summary.json (a dict)."""
    s = r if isinstance(r, dict) else r.summary()
    ss, w = s["steady_state"] or {}, s["wmr"]
    diag = w.get("diagnostics") or []
    whole = (w.get("tracking") or {}).get("whole_run") or {}
    shares = [d["voltage_limit_share"] for d in diag if d.get("voltage_limit_share") is not None]
    rob = w.get("robots") or {}
    safety, r_safety = s.get("safety") or {}, w.get("safety") or {}
    return {"case": label, "status": s["status"], "allocation": allocation,
            "min_distance": safety.get("min_distance"), "robots_min_distance": r_safety.get("min_distance"),
            "robots_pair": "-".join(str(a) for a in r_safety.get("pair", [])) or None,
            "robots_t_min_distance": r_safety.get("t"),
            "warnings": " ".join(x["code"] for x in s["warnings"]) or "-",
            "rms_error_max": max(w["rms_error"]) if w["rms_error"] else None,
            "max_error_max": max(w["max_error"]) if w["max_error"] else None,
            "T_rel": ss.get("T_rms_rel_error"), "J_rel": ss.get("J_rms_rel_error"),
            "centre_rms": ss.get("centre_rms_error"),
            "robots_T_rel": rob.get("T_rms_rel_error"), "robots_J_rel": rob.get("J_rms_rel_error"),
            "robots_centre_rms": rob.get("centre_rms_error"),
            "rms_whole_max": max(whole["rms_error"]) if whole.get("rms_error") else None,
            "max_whole_max": max(whole["max_error"]) if whole.get("max_error") else None,
            "on_reference": ",".join(str(d["wmr"]) for d in diag if d.get("starts_on_reference")) or "none",
            "saturated_share_max": max(shares) if shares else None,
            "U_max_used": (w.get("actuator") or {}).get("U_max_used"),
            "xi_speed_gap_max": max((d["max_xi_speed_gap"] for d in diag if d.get("max_xi_speed_gap") is not None),
                                    default=None),
            "u_ext_max": s.get("u_ext_max"), "best_effort_steps": s["best_effort_steps"],
            "singularity_resets": w["singularity_resets"], "wall_time_s": s.get("wall_time_s")}


def write_run(r, folder: Path):
    """The run's summary.json, swarm.csv and wmr.csv (agents.csv, the members' states, is left
    out of the report to keep it small: rerun the command to get it)."""
    from workbench.io import atomic_write_json

    atomic_write_json(folder / "summary.json", r.summary())
    atomic_write_csv(folder / "swarm.csv", r.swarm.swarm_frame())
    atomic_write_csv(folder / "wmr.csv", r.wmr.frame())


def robot_disturbances(M: int = 6, seed: int = DISTURBANCE_SEED, spread: float = DISTURBANCE_SPREAD):
    """``(table, expressions)``: per WMR its (amplitude, phase) and its ``wmr.disturbance`` pair
    ``a_i sin(2t + φ_i)`` on both axes, φ_i = 2π(i−1)/M, a_i = 1 + spread·U(−1, 1) (seeded)."""
    import numpy as np

    amp = 1.0 + spread * np.random.default_rng(seed).uniform(-1.0, 1.0, M)
    table = [(float(a), 2 * math.pi * i / M) for i, a in enumerate(amp)]
    return table, [[f"{a!r}*sin(2*t + {ph!r})"] * 2 for a, ph in table]


def identify_servos(out: Path) -> Path | None:
    """Fit (157) once from the committed data: ``workbench identify --json`` on
    data/identification/wmr_multi.csv with the scenarios' geometry, written to ``out/IDENTIFIED``
    (the file the quoted commands pass to ``--servo-params``)."""
    target = out / IDENTIFIED
    cmd = [sys.executable, "-m", "workbench", "identify", str(ROOT / "data/identification/wmr_multi.csv"),
           "--geometry", str(ROOT / "data/identification/wmr_geometry.toml"), "--json", "--no-per-experiment"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        print(res.stderr, file=sys.stderr)
        return None
    atomic_write_text(target, res.stdout)
    return target


def shown_path(path: Path) -> str:
    """``path`` as the report quotes it: relative to the repository root when inside it."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def actuated_cases(ident: Path | None, short: bool) -> list:
    """The actuated rows, each ``(case, servos, argv of workbench)``: the thesis-scale run with
    Table 9's and with the identified servos (with and without the voltage limit), and the
    lab-scale scenario thesis-5.4-lab (kinematic, actuated, and with the 25 Hz camera)."""
    sp = [] if ident is None else ["--servo-params", shown_path(ident)]
    servos = "Table 9" if ident is None else "identified"
    if short:  # one 1 s run through the CLI (the tests' check of this path)
        return [("thesis-5.4-lab actuated", "Table 9",
                 ["simulate", "thesis-5.4-lab", "--plant", "actuated", "--set", "t_final=1"])]
    return [
        ("thesis-5.4 actuated", "Table 9", ["simulate", "thesis-5.4", "--plant", "actuated"]),
        ("thesis-5.4 actuated", servos, ["simulate", "thesis-5.4", "--plant", "actuated", *sp]),
        ("thesis-5.4 actuated, no voltage limit", servos,
         ["simulate", "thesis-5.4", "--plant", "actuated", *sp, "--set", "wmr.voltage_limit=inf"]),
        ("thesis-5.4-lab kinematic", "-", ["simulate", "thesis-5.4-lab", "--plant", "kinematic"]),
        ("thesis-5.4-lab actuated", servos, ["simulate", "thesis-5.4-lab", "--plant", "actuated", *sp]),
        ("thesis-5.4-lab actuated, camera 25 Hz", servos,
         ["simulate", "thesis-5.4-lab", "--plant", "actuated", *sp, "--camera", "25,0.005"]),
    ]


def run_command(argv: list, folder: Path | None = None, plots: bool = True) -> dict:
    """Run ``workbench`` with ``argv`` (from the repository root, as the report quotes it) into a
    scratch folder and return its summary.json; with a ``folder``, its summary.json, swarm.csv,
    wmr.csv and (with ``plots``) figures are copied there (agents.csv is left out, as for the other
    runs)."""
    import contextlib
    import io
    import os
    import shutil

    from workbench.cli.main import main as workbench

    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp) / "run"
        here = os.getcwd()
        os.chdir(ROOT)
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                code = workbench([*argv, "--out", str(scratch), "--quiet",
                                  *([] if folder and plots else ["--no-plots"])])
        finally:
            os.chdir(here)
        if code not in (0, 3) or not (scratch / "summary.json").exists():
            raise RuntimeError(f"workbench {' '.join(argv)} failed (exit {code})")
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
            for f in scratch.iterdir():
                if f.name in ("summary.json", "swarm.csv", "wmr.csv") or f.suffix == ".png":
                    shutil.copyfile(f, folder / f.name)
        return json.loads((scratch / "summary.json").read_text())


def fmt(x, spec=".3g"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


def table(df: pd.DataFrame, cols) -> str:
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="2 s runs, two T_swarm values (for tests)")
    ap.add_argument("--solver", choices=("auto", "dual", "qpoases", "pinv"), default="auto",
                    help="allocation of the runs: auto (145) when it never leaves the box, else qpOASES (default)")
    ap.add_argument("--out", type=Path, default=None,
                    help="report folder (default a new runs/study-chapter_5-<timestamp>/; the committed report: "
                         "--out reports/chapter_5 --force)")
    ap.add_argument("--force", action="store_true", help="write over an existing --out (its own files; nothing deleted)")
    ap.add_argument("--report-only", action="store_true", help="rewrite report.md from the CSVs in --out")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_sweep_arguments(ap)
    args = ap.parse_args(argv)
    if args.report_only and args.out is None:
        ap.error("--report-only rewrites the report of an existing --out DIR: give --out")
    headless_backend()  # figures off-screen (unless MPLBACKEND says otherwise)
    if args.report_only:
        frames = [pd.read_csv(args.out / f) for f in ("headline.csv", "t_swarm.csv", "actuated.csv",
                                                      "t_swarm_robots.csv")]
        ident = args.out / "identified_servos.json"
        params = json.loads(ident.read_text()) if ident.exists() else None
        _t_swarm_figure(frames[1], args.out / "t_swarm.png")
        _t_swarm_figure(frames[3], args.out / "t_swarm_robots.png", "robot-specific disturbances")
        timing = json.loads((args.out / "timing.json").read_text())
        _report(args.out, *frames[:3], params, args, timing["t_swarm_runs_s"], timing["total_s"], frames[3])
        return 0
    # the executor first: a bad --workers or an unreachable --scheduler fails before --out is touched
    with sweep_executor(parse_workers(args.workers), args.scheduler) as pool:
        return _study(args, pool)


def t_swarm_job(label: str, overrides: dict, solver: str, t_final) -> dict:
    """One run of a T_swarm study (thesis-5.4 with ``overrides``) as its table row (a job)."""
    r, alloc = _run("thesis-5.4", overrides, solver, t_final)
    return row(label, r, alloc)


def t_swarm_rows(pool, cases, solver, t_final, bar) -> pd.DataFrame:
    """The rows of ``cases`` ((feedback, overrides, T_swarm)), each run a job on ``pool``, in order."""
    jobs = [Job(t_swarm_job, (f"T_swarm = {T:g}", {**ov, "sync.T_swarm": T}, solver, t_final),
                f"{label} T_swarm={T!r}", f"thesis-5.4 {label}, T_swarm={T:g}") for label, ov, T in cases]
    return pd.DataFrame([{"feedback": label, "T_swarm": T, **r}
                         for (label, _, T), r in zip(cases, run_jobs(pool, jobs, bar))])


def _study(args, pool) -> int:
    from workbench.plots import wmr_swarm as P

    out = study_folder(args.out, "chapter_5", force=args.force)
    t_final = 1.0 if args.short else None
    values = (0.5, 1.0) if args.short else T_SWARM
    n_variants = 1 if args.short else 3
    n_robot_variants = 1 if args.short else 2
    robot_values = (1.0,) if args.short else values
    n_runs = 3 + n_variants * len(values) + n_robot_variants * len(robot_values) + (1 if args.short else 6)
    bar = Progress(n_runs, "chapter 5", unit=" runs", enabled=not args.quiet)
    started = time.perf_counter()
    # --- headline runs
    head = []
    for name in ("thesis-5.2", "thesis-5.4"):
        r, alloc = run(name, {}, args.solver, t_final, bar)
        head.append(row(name, r, alloc))
        folder = out / name
        folder.mkdir(exist_ok=True)
        write_run(r, folder)
        P.figures(r, folder)
        if name == "thesis-5.4" and not args.short:
            P.animate(r, folder, fps=10, frame_dt=0.2, max_frames=100)
    io_r, alloc = run("thesis-5.4", {"lowlevel.controller": "io"}, args.solver, t_final, bar)
    head.append(row("thesis-5.4, point ahead (74)-(76)", io_r, alloc))
    head_df = pd.DataFrame(head)
    atomic_write_csv(out / "headline.csv", head_df)
    # --- T_swarm study
    variants = [("exact feedback", {})] if args.short else \
        [("exact feedback", {}), ("camera 25 Hz, held", CAMERA), ("camera 25 Hz, dead-reckoned", {**CAMERA, "camera.predict": True})]
    study_started = time.perf_counter()
    t_df = t_swarm_rows(pool, [(label, ov, T) for label, ov in variants for T in values], args.solver, t_final, bar)
    study_s = time.perf_counter() - study_started
    atomic_write_csv(out / "t_swarm.csv", t_df)
    _t_swarm_figure(t_df, out / "t_swarm.png")
    # --- the T_swarm study again, each robot with its own disturbance (phase, seeded amplitude)
    _, own = robot_disturbances()
    r_df = t_swarm_rows(pool, [(label, {**ov, "wmr.disturbance": own}, T) for label, ov in
                               [("exact feedback", {}), ("camera 25 Hz, held", CAMERA)][:n_robot_variants]
                               for T in robot_values], args.solver, t_final, bar)
    atomic_write_csv(out / "t_swarm_robots.csv", r_df)
    _t_swarm_figure(r_df, out / "t_swarm_robots.png", "robot-specific disturbances")
    # --- actuated plant: the quoted commands, with the servos fitted once from the committed data
    a_rows = []
    ident = None if args.short else identify_servos(out)
    a_params = None
    if ident is not None:
        a_params = {k: v["value"] for k, v in json.loads(ident.read_text())["parameters"].items()}
        atomic_write_text(out / "identified_servos.json", json.dumps(a_params, indent=2) + "\n")
    keep = {"thesis-5.4 actuated": "thesis-5.4-actuated", "thesis-5.4-lab actuated": "thesis-5.4-lab-actuated"}
    for case, servos, argv in actuated_cases(ident, args.short):
        folder = keep.get(case) if servos != "Table 9" or args.short else None  # the run folders kept
        try:
            summ = run_command(argv, None if folder is None else out / folder, plots=not args.short)
        finally:
            bar.advance(note=" ".join(argv[1:4]))
        a_rows.append({"servos": servos, "command": "workbench " + " ".join(argv),
                       "voltage_limit": ((summ["wmr"].get("actuator") or {}).get("voltage_limit")),
                       **row(case, summ, "(146) dual (the scenario's)")})
    a_df = pd.DataFrame(a_rows)
    atomic_write_csv(out / "actuated.csv", a_df)
    bar.close()
    total = time.perf_counter() - started
    atomic_write_text(out / "timing.json", json.dumps({"total_s": total, "t_swarm_runs_s": study_s}) + "\n")
    _report(out, head_df, t_df, a_df, a_params, args, study_s, total, r_df)
    print(f"wrote {out / 'report.md'} in {total:.1f} s")
    return 0


def _verdict(small: float, large: float, worse_small: bool, margin: float = 1.2) -> str:
    """Whether a quantity is worse (larger) at the claimed end of T_swarm by ``margin``."""
    if not (isinstance(small, (int, float)) and isinstance(large, (int, float))) or \
            not (math.isfinite(small) and math.isfinite(large)):
        return "not measured"
    hi, lo = (small, large) if worse_small else (large, small)
    if hi >= margin * lo:
        return "supported"
    if lo >= margin * hi:
        return "contradicted"
    return f"not shown (within {100 * (margin - 1):.0f} %)"


def _claims(df: pd.DataFrame) -> list:
    """Per feedback, the thesis's two claims (Sections 5.3-5.4) against the smallest and the largest
    T_swarm of ``df``: (A) a small T_swarm costs effort (max ‖u_ext‖) and makes T hard to regulate
    (the swarm model's T error; the robots' beside it); (B) a large T_swarm degrades tracking (the
    largest RMS tracking error over the WMRs, steady window).  A claim is 'supported' when its end is
    worse by 20 % or more, 'contradicted' when the other end is."""
    out = []
    for label, g in df.groupby("feedback", sort=False):
        g = g.sort_values("T_swarm")
        a, b = g.iloc[0], g.iloc[-1]
        ta, tb = f"T_swarm = {a['T_swarm']:g} s", f"{b['T_swarm']:g} s"
        out.append(
            f"*{label}*: claim A, effort -- max ‖u_ext‖ {fmt(a['u_ext_max'])} at {ta} vs {fmt(b['u_ext_max'])} at "
            f"{tb}: **{_verdict(a['u_ext_max'], b['u_ext_max'], True)}**; claim A, T -- the swarm model's T error "
            f"{fmt(100 * a['T_rel'])} % vs {fmt(100 * b['T_rel'])} %: **{_verdict(a['T_rel'], b['T_rel'], True)}** "
            f"(the robots' own T {fmt(100 * a['robots_T_rel'])} % vs {fmt(100 * b['robots_T_rel'])} %: "
            f"{_verdict(a['robots_T_rel'], b['robots_T_rel'], True)}; J {fmt(100 * a['robots_J_rel'])} % vs "
            f"{fmt(100 * b['robots_J_rel'])} %); claim B, tracking -- RMS error {fmt(a['rms_error_max'])} m vs "
            f"{fmt(b['rms_error_max'])} m: **{_verdict(a['rms_error_max'], b['rms_error_max'], False)}**.")
    return out


def _which_t_swarm(df: pd.DataFrame, U: float) -> str:
    """The T_swarm paragraph, from the numbers."""
    parts = []
    for label, g in df.groupby("feedback", sort=False):
        g = g.sort_values("T_swarm")
        inside = g[(g["best_effort_steps"] == 0) & (g["u_ext_max"] <= U * (1 - 1e-9))]
        best = inside.loc[inside["rms_error_max"].idxmin()] if len(inside) else None
        mono = bool((g["rms_error_max"].diff().dropna() > 0).all())
        hit = g[(g["best_effort_steps"] > 0) | (g["u_ext_max"] >= U * (1 - 1e-9))]
        txt = f"*{label}*: "
        txt += (f"smallest tracking error inside the box at T_swarm = {best['T_swarm']:g} s "
                f"({fmt(best['rms_error_max'])} m RMS, robots' centre {fmt(best['robots_centre_rms'])} m)"
                if best is not None else "every run reached the bound")
        txt += "; the error grows monotonically with T_swarm" if mono else "; the error is not monotone in T_swarm"
        if len(hit):
            txt += "; u_ext reached ±50 at T_swarm = " + ", ".join(
                f"{r['T_swarm']:g} s ({int(r['best_effort_steps'])} best-effort steps)" for _, r in hit.iterrows())
        parts.append(txt + ".")
    return "\n".join([
        "**Which T_swarm.**  " + "  ".join(parts),
        "",
        "Why: each re-synchronisation sets every WMR's error to e = ė = 0, and between resets the error "
        "grows under the disturbance, so the tracking error shrinks with T_swarm.  The cost is on the "
        "high level: every reset moves the members, and the sliding controllers answer with a burst "
        "of u_ext.  With exact feedback the bursts are small (the members move by the small tracking "
        "error).  With the camera every reset also writes the measurement noise (and, with a held "
        "frame, a position up to v/25 s old) into the swarm's states; the bursts then reach the bound "
        "now and then, at random (the runs listed above), not as a clear function of T_swarm at this "
        f"noise level.  Down to one camera frame (0.04 s) we do not reproduce the thesis's statement "
        f"that a too small T_swarm destabilises the high level: the swarm model's T and J stay within "
        f"{100 * max(df['T_rel'].max(), df['J_rel'].max()):.2g} % RMS of their targets in every run.  "
        "The best value is therefore the smallest T_swarm the sensor supports whose bursts stay "
        "inside ±50 (the values above); T_swarm = 1 s, the thesis's trial-and-error choice, meets "
        "every Section 5.4 target with exact feedback but is not the best value.",
    ])


def _t_swarm_figure(df: pd.DataFrame, path: Path, what: str = "one common disturbance"):
    fig = new_figure((10, 7.0))
    axes = fig.subplots(2, 2)
    for label, g in df.groupby("feedback", sort=False):
        axes[0, 0].loglog(g["T_swarm"], g["rms_error_max"], "o-", label=label)
        axes[0, 1].semilogx(g["T_swarm"], g["robots_centre_rms"], "o-", label=label)
        axes[1, 0].semilogx(g["T_swarm"], g["u_ext_max"], "o-", label=label)
        axes[1, 1].loglog(g["T_swarm"], g["robots_T_rel"], "o-", label=f"T, {label}")
        axes[1, 1].loglog(g["T_swarm"], g["robots_J_rel"], "s--", label=f"J, {label}")
    axes[0, 0].set_ylabel("max over WMRs of RMS tracking error [m]")
    axes[0, 1].set_ylabel("RMS ‖x̄_robots − x̄_des‖ [m]")
    axes[1, 0].set_ylabel("max |u_ext| over the run [N]")
    axes[1, 1].set_ylabel("robots' T, J: RMS relative error [-]")
    for ax in axes.ravel():
        ax.set_xlabel("T_swarm [s]")
        ax.grid(alpha=0.3, which="both")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=max(1, len(labels)), fontsize=8)
    axes[1, 1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    fig.suptitle(f"thesis-5.4 against the re-synchronisation period T_swarm, {what} (errors over t ≥ 5 s)")
    save_figure(fig, path)


def _report(out, head, t_df, a_df, a_params, args, study_s, total, r_df=None):
    cmd = "python studies/chapter_5.py" + (" --short" if args.short else "") + \
        (f" --solver {args.solver}" if args.solver != "auto" else "") + \
        ("" if args.out is None else f" --out {args.out}" + (" --force" if args.force else ""))
    h_cols = ["case", "status", "allocation", "rms_error_max", "max_error_max", "rms_whole_max", "max_whole_max",
              "T_rel", "J_rel", "centre_rms", "u_ext_max", "singularity_resets", "on_reference", "wall_time_s"]
    s_cols = ["case", "min_distance", "robots_min_distance", "robots_pair", "robots_t_min_distance", "warnings"]
    t_cols = ["feedback", "T_swarm", "allocation", "rms_error_max", "max_error_max", "T_rel", "J_rel",
              "robots_T_rel", "robots_J_rel", "robots_centre_rms", "u_ext_max", "best_effort_steps",
              "robots_min_distance"]
    a_cols = ["case", "servos", "status", "voltage_limit", "U_max_used", "saturated_share_max", "singularity_resets",
              "xi_speed_gap_max", "rms_whole_max", "max_whole_max", "rms_error_max", "T_rel", "J_rel", "robots_T_rel",
              "robots_J_rel", "robots_min_distance"]
    from workbench.control.gains import GainDesign, design_gains

    g = design_gains(GainDesign())
    forced = math.sqrt(2) / abs(complex(g.kp[0] - 4.0, 2.0 * g.kd[0]))  # |d| = √2 at ω = 2 rad/s
    measured_54 = float(head.loc[head["case"] == "thesis-5.4", "max_error_max"].iloc[0])
    which = _which_t_swarm(t_df, U=50.0)
    io_max = float(head.loc[head["case"].str.contains("point ahead"), "max_error_max"].iloc[0])
    io_forced = math.sqrt(2) / abs(complex(4.0, 2.0))  # ė + K1 e = -d, d = sin 2t per axis, K1 = 4
    lines = [
        "# Chapter 5: energetic swarm control of WMRs (Sections 5.2-5.4)",
        "",
        f"Command: `{cmd}` (from the repository root; {total:.0f} s on this machine, the T_swarm runs "
        f"{study_s:.0f} s).  Every number below is in the CSV files beside this report; each run folder "
        "holds summary.json, swarm.csv and wmr.csv (agents.csv is left out: rerun to get it) and "
        "its figures.",
        "",
        "Settings: the scenarios `thesis-5.2` and `thesis-5.4` (workbench/config/scenarios/), DFL (168)-(178) "
        "with (177), the kinematic unicycle (165) unless said otherwise, geometry R = 0.033 m, l = 0.12 m "
        "(ERRATA 9: assumed).  WMR 1 starts at (176); WMRs 2-6 at their member's position heading along its "
        "initial velocity, with ξ0 = |v0| (the actuated robots: at most the speed their servos hold, "
        "`wmr.initial_speed`).  Two windows, named: `rms_error_max`, `max_error_max` are the largest over the "
        "WMRs of each one's RMS and max tracking error over the steady window t ≥ 5 s (`wmr.rms_error` in "
        "summary.json, `wmr.error_window`); `rms_whole_max`, `max_whole_max` the same over the whole run "
        "(`wmr.tracking.whole_run`).  T and J errors are over the steady window.  `on_reference` lists the "
        "WMRs that start on their references (at their member's x0 with its v0: "
        "`wmr.diagnostics[].starts_on_reference`).  'allocation' says how (146) was solved (see the module "
        "docstring of studies/chapter_5.py).",
        "",
        "## Sections 5.2 and 5.4: the headline numbers",
        "",
        table(head, h_cols),
        "",
        "Asked: thesis-5.2 RMS error < 0.05 m per WMR, T and J within 2 % RMS; thesis-5.4 RMS error < 0.2 m, "
        "T and J within 5 %, |u_ext| ≤ 50.  `wall_time_s` is the engine's loop (setup excluded); the "
        "benchmark `benchmarks/bench_wmr.py` times it properly.",
        "",
        "**Safety and warnings** (issue 20).  `min_distance` is the members' closest approach and "
        "`robots_min_distance` the robots' own (their true positions), both measured at every integration "
        "step (the engine's step log, dt = 1e-3; `safety` and `wmr.safety` in each summary.json), between "
        "the robots `robots_pair` at `robots_t_min_distance` s.  The members' threshold is the swarm's "
        "(0.5 m, half the balance distance B/A = 1), the robots' the axle length l = 0.12 m "
        "(`workbench.systems.wmr_swarm.robot_safety_threshold`).  `warnings` are the codes `workbench "
        "simulate` prints for the run (docs/cli.md; limits in `workbench/diagnostics.py`).",
        "",
        table(head, s_cols),
        "",
        "Nothing in the high-level controllers keeps two members apart, and the robots track their members: "
        + "; ".join(f"{c}: members within {fmt(m)} m, robots {rp} within {fmt(d)} m at t = {fmt(t, '.4g')} s"
                    for c, m, d, rp, t in zip(head["case"], head["min_distance"], head["robots_min_distance"],
                                              head["robots_pair"], head["robots_t_min_distance"]))
        + ".  Before the full-rate measurement the summaries measured at the output rows only (every 0.01 s) "
        "and thesis-5.2 said 0.0202 m.",
        "",
        "Which robots start on their references: "
        + "; ".join(f"{c}: WMRs {o}" for c, o in zip(head["case"], head["on_reference"]))
        + ".  Those tracks are exact from t = 0 in thesis-5.2 (DFL's closed loop is exactly (171)), so "
        "their residual errors are the integrator's (the independent check of issue 23 saw those of WMRs 3 "
        "and 6 drop 230-300× at dt = 5e-4: RK4 near the low-speed passages, where ω = (…)/ξ is large); "
        "WMR 1, started at (176), has a transient, gone by t ≈ 3 s at the rate of the double pole -2 of "
        "(177): it is why the whole-run numbers exceed the steady ones "
        f"(thesis-5.2: {fmt(head['rms_whole_max'].iloc[0])} m RMS over the whole run, "
        f"{fmt(head['rms_error_max'].iloc[0])} m over t ≥ 5 s).",
        "",
        "In thesis-5.4 all six WMRs show the *same* error: the disturbance [sin 2t, sin 2t] is the same "
        "on every WMR and, after linearisation, every error obeys ë + 4ė + 4e = −d.  Its forced response "
        f"has amplitude |d|/|k_p − 4 + 2 k_d i| = 1/8 per axis, i.e. √2/8 = {forced:.3f} m; the measured "
        f"maximum error is {measured_54:.3f} m.  Every T_swarm the reset sets e = ė = 0 and the error grows again.  A "
        "common disturbance is a common translation of the robots: it changes the centre, not T or J, "
        "which is why T and J are met as tightly as in Chapter 3.",
        "",
        "## The T_swarm study (Section 5.3)",
        "",
        table(t_df, t_cols),
        "",
        "![T_swarm](t_swarm.png)",
        "",
        "`T_rel`, `J_rel` are the swarm model's (high level); `robots_*` are T (97), J (101) and the centre "
        "(95) computed from the robots themselves (positions and v (cos θ, sin θ)) -- what the swarm of "
        "WMRs actually achieves.",
        "",
        which,
        "",
        "**The thesis's claims, common disturbance** (Section 5.4's [sin 2t, sin 2t] on every WMR, ERRATA 10):",
        "",
        *[f"- {c}" for c in _claims(t_df)],
        "",
        "A common disturbance moves every robot the same way and every re-synchronisation sets each "
        "error to e = ė = 0, so the six tracking errors are identical: a common translation, which "
        "changes neither T nor J -- this study cannot show the T side of claim A, whatever T_swarm.",
        "",
    ]
    if r_df is not None and len(r_df):
        table_, _ = robot_disturbances()
        lines += [
            "## The T_swarm study with robot-specific disturbances",
            "",
            "The same runs with each WMR's disturbance its own: a_i [sin(2t + φ_i), sin(2t + φ_i)] with "
            f"φ_i = 2π(i − 1)/6 and a_i = 1 + {DISTURBANCE_SPREAD:g} u_i, u_i ~ U(−1, 1) from numpy's "
            f"default_rng({DISTURBANCE_SEED}) (`robot_disturbances` in this study; the scenario key "
            "`wmr.disturbance` as a list of one pair per WMR): "
            + ", ".join(f"WMR {i + 1}: a = {a:.4f}, φ = {ph:.4f}" for i, (a, ph) in enumerate(table_)) + ".",
            "",
            table(r_df, t_cols),
            "",
            "![T_swarm, robot-specific disturbances](t_swarm_robots.png)",
            "",
            "**The thesis's claims, robot-specific disturbances** (the robots now drift apart between "
            "re-synchronisations, so T and J of the robots move):",
            "",
            *[f"- {c}" for c in _claims(r_df)],
            "",
        ]
    lines += [
        "## The actuated plant (156): thesis scale and lab scale",
        "",
        "The DFL's (v, ω) become wheel-speed references by (174); each wheel's voltage is "
        "U = sat((a2 ω* + a3 sgn ω* + k_w (ω* − ω))/a1, ±U_lim): the static inverse of (157) plus a "
        "proportional speed loop k_w = 20 /s (docs/wmr.md).  The DFL is fed back from the robot "
        "(η̇ = r (ω_R + ω_L)/2 · (cos θ, sin θ), or the camera's speed estimate) and its ξ is held "
        "within ±v_max, v_max = min_w R_w (a1_w U_lim − a3_w)/a2_w, the speed (157) settles at under "
        "U_lim (anti-windup; 2.63 m/s for these servos at 2.5 V).",
        "",
        "Every row is the `workbench simulate` command below, run as quoted from the repository root "
        "(the scenario's own allocation: (146), dual); `servos` 'identified' is "
        f"`{IDENTIFIED}` beside this report, fitted once by this study from the committed data "
        "(`workbench identify data/identification/wmr_multi.csv --geometry "
        "data/identification/wmr_geometry.toml --json --no-per-experiment`).  The test "
        "`tests/wmr/test_lab.py::test_committed_actuated_row_reproduces` reruns the lab row's command and "
        "compares it with this table to 1e-6.",
        "",
        *[f"{i + 1}. {r['case']}: `{r['command']}`" for i, (_, r) in enumerate(a_df.iterrows())],
        "",
        table(a_df, a_cols),
        "",
        "`saturated_share_max`: the largest share of the run a robot spent with a wheel at its voltage "
        "limit (`wmr.diagnostics[].voltage_limit_share`; above "
        f"{100 * W.SATURATION_SHARE_LIMIT:g} % the run warns `actuator_saturated`); `singularity_resets`: the "
        "guard's (178) activations, all robots (per robot in the diagnostics; any warns "
        "`singularity_guard`); `xi_speed_gap_max`: the largest |ξ − v| between the speed command and a "
        "robot's true speed.",
        "",
    ]
    if a_params is not None:
        lines += ["Identified parameters: " + ", ".join(f"{k} = {v:.6g}" for k, v in a_params.items()) + ".", ""]
    lines += [
        "At thesis scale the references move at several m/s (a circle of radius 5 at 1 rad/s, plus "
        "T_des = 10 of thermal motion) against 2.6 m/s at 2.5 V: the robots sit at their voltage limit "
        "most of the run and the tracking fails by metres; without the limit (kilovolts) it falls to "
        "tenths of a metre.  `thesis-5.4-lab` is the same two-layer system scaled to the lab "
        "(lengths × 0.3, times × 4, T_des × 0.005 more; every gain, bound and disturbance scaled with "
        "its units; the scaling is in the scenario's `source` and docs/wmr.md): its robots stay far from "
        "their voltage limit and track to centimetres.  With the 25 Hz camera the robots' speed is the "
        "difference of two frames: 5 mm of noise per frame is ≈ 0.18 m/s of speed noise at 25 Hz, half the "
        "lab's path speed and seven times its swarm's thermal speed √(2 T_des) = 0.024 m/s.  Fed back it "
        "still tracks to centimetres, but written into the members at every re-synchronisation it heats "
        "the swarm model (the camera row's T error): the lab would need a filtered speed (an observer, "
        "not built here), or the compensator's ξ, for the re-synchronisation.",
        "",
    ]
    lines += [
        "## Point ahead (74)-(76)",
        "",
        "The point-ahead controller tracks the tip (D = 0.05 m) exactly in the kinematic model (test "
        "`tests/wmr/test_lowlevel.py`); its row in the first table reports the tip's error.  It needs no "
        "singularity guard (E has determinant D), but the WMR's centre is D behind the reference.  "
        "With the disturbance in ẏ = ṽ + d the tip's error obeys ė + K₁e = −d, whose forced response "
        f"has norm √2/|K₁ + 2i| = {io_forced:.3f} m; measured maximum {io_max:.3f} m.",
        "",
        "## Not done / limits",
        "",
        "- The per-step reset (guard, camera frame, re-synchronisation) is one engine `reset` applied "
        "every step (`sync_every = 1`); the engine's rows are the states before each step's reset.",
        "- The camera's noise is white and Gaussian per frame; no latency beyond the hold, no dropped frames.",
        "- The camera's speed estimate is the plain difference of the last two frames: no filter or observer.",
    ]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    from workbench.errors import InputError

    try:
        sys.exit(main())
    except InputError as exc:  # e.g. --out exists without --force: one line, exit 2
        print(f"chapter_5.py: error: {exc}", file=sys.stderr)
        sys.exit(2)
