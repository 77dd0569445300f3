"""Chapter 5 study: the two-layer WMR swarm (Sections 5.2-5.4), the T_swarm study, the camera in
the loop, the actuated plant with identified servos, and the point-ahead controller.

Usage::

    python studies/chapter_5.py                 # full study (20 s runs)
    python studies/chapter_5.py --short         # 2 s runs, two T_swarm values (used by the tests)
    python studies/chapter_5.py --solver dual   # the allocation (146) as the scenarios say

``--solver auto`` (default) runs the allocation (145) first and keeps the run when u^ext never
left the box ±u_max -- (145) is then the solution of (146) at every step, which is exactly the
check the engine's dual strategy makes per step -- and reruns with qpOASES (146) otherwise.

Writes ``reports/chapter_5/report.md`` with ``headline.csv``, ``t_swarm.csv``, ``actuated.csv``,
``t_swarm.png`` and the figures of the thesis-5.2 and thesis-5.4 runs in their sub-folders.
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
from workbench.io import atomic_write_csv, atomic_write_text
from workbench.systems import wmr_swarm as W

ROOT = Path(__file__).resolve().parents[1]
T_SWARM = (0.04, 0.1, 0.25, 0.5, 1.0, 2.0)  # the five, and one camera frame (0.04 s)
CAMERA = {"camera.rate": 25.0, "camera.noise": 0.005, "camera.noise_heading": 0.01, "camera.seed": 0}


def scenario(name, overrides):
    raw, nm = read_scenario(name, overrides)
    return W.load(raw, nm)


def run(name, overrides, solver, t_final=None):
    """One run; returns (result, allocation used)."""
    ov = dict(overrides)
    if t_final is not None:
        ov["simulation.t_final"] = t_final
    if solver == "auto":
        r = W.simulate(scenario(name, {**ov, "allocation.method": "pinv"}))
        U = scenario(name, ov).swarm.allocation.u_max
        if r.completed and r.u_ext_max <= U * (1 + 1e-9):
            return r, "(145) = (146): box never left"
        return W.simulate(scenario(name, {**ov, "allocation.solver": "qpoases"})), "(146) qpOASES"
    r = W.simulate(scenario(name, {**ov, "allocation.solver": solver}) if solver != "pinv"
                   else scenario(name, {**ov, "allocation.method": "pinv"}))
    return r, {"pinv": "(145)", "dual": "(146) dual", "qpoases": "(146) qpOASES"}[solver]


def row(label, r, allocation):
    s = r.summary()
    ss, w = s["steady_state"] or {}, s["wmr"]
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
            "u_ext_max": r.u_ext_max, "best_effort_steps": s["best_effort_steps"],
            "singularity_resets": w["singularity_resets"], "wall_time_s": r.wall_time_s}


def write_run(r, folder: Path):
    """The run's summary.json, swarm.csv and wmr.csv (agents.csv, the members' states, is left
    out of the report to keep it small: rerun the command to get it)."""
    from workbench.io import atomic_write_json

    atomic_write_json(folder / "summary.json", r.summary())
    atomic_write_csv(folder / "swarm.csv", r.swarm.swarm_frame())
    atomic_write_csv(folder / "wmr.csv", r.wmr.frame())


def identified_servos(tmp: Path) -> Path | None:
    """``workbench identify --json`` on the shipped WMR data (the geometry of the scenarios)."""
    out = tmp / "wmr_identified.json"
    cmd = [sys.executable, "-m", "workbench", "identify", str(ROOT / "data/identification/wmr_multi.csv"),
           "--geometry", str(ROOT / "data/identification/wmr_geometry.toml"), "--json", "--no-per-experiment"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if res.returncode != 0:
        print(res.stderr, file=sys.stderr)
        return None
    out.write_text(res.stdout)
    return out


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
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", action="store_true")
    ap.add_argument("--solver", choices=("auto", "dual", "qpoases", "pinv"), default="auto")
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "chapter_5")
    ap.add_argument("--report-only", action="store_true", help="rewrite report.md from the CSVs in --out")
    args = ap.parse_args(argv)
    if args.report_only:
        frames = [pd.read_csv(args.out / f) for f in ("headline.csv", "t_swarm.csv", "actuated.csv")]
        ident = args.out / "identified_servos.json"
        params = json.loads(ident.read_text()) if ident.exists() else None
        _t_swarm_figure(frames[1], args.out / "t_swarm.png")
        timing = json.loads((args.out / "timing.json").read_text())
        _report(args.out, *frames, params, args, timing["t_swarm_runs_s"], timing["total_s"])
        return 0
    from workbench.plots import wmr_swarm as P

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_final = 1.0 if args.short else None
    values = (0.5, 1.0) if args.short else T_SWARM
    started = time.perf_counter()
    # --- headline runs
    head = []
    for name in ("thesis-5.2", "thesis-5.4"):
        r, alloc = run(name, {}, args.solver, t_final)
        head.append(row(name, r, alloc))
        folder = out / name
        folder.mkdir(exist_ok=True)
        write_run(r, folder)
        P.figures(r, folder)
        if name == "thesis-5.4" and not args.short:
            P.animate(r, folder, fps=10, frame_dt=0.2, max_frames=100, size=4.5)
    io_r, alloc = run("thesis-5.4", {"lowlevel.controller": "io"}, args.solver, t_final)
    head.append(row("thesis-5.4, point ahead (74)-(76)", io_r, alloc))
    head_df = pd.DataFrame(head)
    atomic_write_csv(out / "headline.csv", head_df)
    # --- T_swarm study
    t_rows = []
    variants = [("exact feedback", {})] if args.short else \
        [("exact feedback", {}), ("camera 25 Hz, held", CAMERA), ("camera 25 Hz, dead-reckoned", {**CAMERA, "camera.predict": True})]
    study_started = time.perf_counter()
    for label, ov in variants:
        for T in values:
            r, alloc = run("thesis-5.4", {**ov, "sync.T_swarm": T}, args.solver, t_final)
            t_rows.append({"feedback": label, "T_swarm": T, **row(f"T_swarm = {T:g}", r, alloc)})
    study_s = time.perf_counter() - study_started
    t_df = pd.DataFrame(t_rows)
    atomic_write_csv(out / "t_swarm.csv", t_df)
    _t_swarm_figure(t_df, out / "t_swarm.png")
    # --- actuated plant
    a_rows = []
    with tempfile.TemporaryDirectory() as tmp:
        ident = None if args.short else identified_servos(Path(tmp))
        cases = [("Table 9 servos", {})]
        if ident is not None:
            doc = json.loads(ident.read_text())
            cases.append(("identified (wmr_multi.csv)", {"wmr.servo_params": str(ident)}))
            a_params = {k: v["value"] for k, v in doc["parameters"].items()}
            atomic_write_text(out / "identified_servos.json", json.dumps(a_params, indent=2) + "\n")
        else:
            a_params = None
        for label, ov in cases:
            for U_lim in ((2.5,) if args.short else (2.5, math.inf)):
                r, alloc = run("thesis-5.4", {**ov, "wmr.plant": "actuated", "wmr.voltage_limit": U_lim}, args.solver,
                               t_final)
                a_rows.append({"servos": label, "voltage_limit": U_lim,
                               "U_max_used": float(abs(r.wmr.U).max()), **row(label, r, alloc)})
                if label == "Table 9 servos" and U_lim == 2.5:
                    folder = out / "thesis-5.4-actuated"
                    folder.mkdir(exist_ok=True)
                    write_run(r, folder)
                    P.figures(r, folder)
    a_df = pd.DataFrame(a_rows)
    atomic_write_csv(out / "actuated.csv", a_df)
    total = time.perf_counter() - started
    atomic_write_text(out / "timing.json", json.dumps({"total_s": total, "t_swarm_runs_s": study_s}) + "\n")
    _report(out, head_df, t_df, a_df, a_params, args, study_s, total)
    print(f"wrote {out / 'report.md'} in {total:.1f} s")
    return 0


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


def _t_swarm_figure(df: pd.DataFrame, path: Path):
    import matplotlib.pyplot as plt

    from workbench.plots._common import save_figure

    fig, axes = plt.subplots(2, 2, figsize=(9, 6.4))
    for label, g in df.groupby("feedback", sort=False):
        axes[0, 0].loglog(g["T_swarm"], g["rms_error_max"], "o-", label=label)
        axes[0, 1].semilogx(g["T_swarm"], g["robots_centre_rms"], "o-", label=label)
        axes[1, 0].semilogx(g["T_swarm"], g["u_ext_max"], "o-", label=label)
        axes[1, 1].loglog(g["T_swarm"], g["robots_T_rel"], "o-", label=f"T, {label}")
        axes[1, 1].loglog(g["T_swarm"], g["robots_J_rel"], "s--", label=f"J, {label}")
    axes[0, 0].set_ylabel("max over WMRs of RMS tracking error [m]")
    axes[0, 1].set_ylabel("RMS ‖x̄_robots − x̄_des‖ [m]")
    axes[1, 0].set_ylabel("max |u_ext| over the run")
    axes[1, 1].set_ylabel("robots' T, J: RMS relative error")
    for ax in axes.ravel():
        ax.set_xlabel("T_swarm [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    fig.suptitle("thesis-5.4 against the re-synchronisation period T_swarm (errors over t ≥ 5 s)")
    save_figure(fig, path)


def _report(out, head, t_df, a_df, a_params, args, study_s, total):
    cmd = "python studies/chapter_5.py" + (" --short" if args.short else "") + \
        (f" --solver {args.solver}" if args.solver != "auto" else "")
    h_cols = ["case", "status", "allocation", "rms_error_max", "max_error_max", "T_rel", "J_rel", "centre_rms",
              "u_ext_max", "singularity_resets", "wall_time_s"]
    s_cols = ["case", "min_distance", "robots_min_distance", "robots_pair", "robots_t_min_distance", "warnings"]
    t_cols = ["feedback", "T_swarm", "allocation", "rms_error_max", "max_error_max", "T_rel", "J_rel",
              "robots_T_rel", "robots_J_rel", "robots_centre_rms", "u_ext_max", "best_effort_steps",
              "robots_min_distance"]
    a_cols = ["servos", "voltage_limit", "U_max_used", "allocation", "rms_error_max", "max_error_max",
              "robots_centre_rms", "T_rel", "J_rel"]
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
        "initial velocity, with ξ0 = |v0|.  Errors are over t ≥ 5 s.  'allocation' says how (146) was "
        "solved (see the module docstring of studies/chapter_5.py).",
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
        "In thesis-5.2 the WMRs 2-6 start on their references with the reference's velocity, so DFL "
        "tracks them to round-off from t = 0 (its closed loop is exactly (171)); only WMR 1, started at "
        "(176), has a transient, gone by t ≈ 3 s at the rate of the double pole -2 of (177).",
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
        "## The actuated plant (156) with identified servos",
        "",
        "The DFL's (v, ω) become wheel-speed references by (174); each wheel's voltage is "
        "U = sat((a2 ω* + a3 sgn ω* + k_w (ω* − ω))/a1, ±U_lim): the static inverse of (157) plus a "
        "proportional speed loop k_w = 20 /s (docs/wmr.md).  Table 9's servos have a time constant "
        "1/a2 ≈ 1.4 s and a steady gain a1/a2 ≈ 32 rad/s per V.",
        "",
        table(a_df, a_cols),
        "",
    ]
    if a_params is not None:
        lines += ["Identified parameters (`workbench identify data/identification/wmr_multi.csv --geometry "
                  "data/identification/wmr_geometry.toml --json`): "
                  + ", ".join(f"{k} = {v:.4g}" for k, v in a_params.items()) + ".", ""]
    lines += [
        "With R = 0.033 m and U_lim = 2.5 V (the MultiQ's range around its 2.5 V neutral) a wheel "
        "reaches at most ≈ 32 · 2.5 · 0.033 ≈ 2.6 m/s, while the thesis's references move at several "
        "m/s (a circle of radius 5 at 1 rad/s, plus T_des = 10 of thermal motion): the voltage limit "
        "binds and the tracking fails by metres.  Without the limit (the 'U_max_used' column: "
        "kilovolts) the error falls from metres to tenths of a metre, still several times the "
        "kinematic plant's: the speed loop lags by 1/(a2 + k_w) ≈ 0.05 s at several m/s.  The "
        "identified servos (the shipped data "
        "were generated from Table 9, and identification recovers it to 3-4 digits) give the same "
        "picture; the runs differ where the voltage saturates, which amplifies small differences.  "
        "The thesis's Chapter 5 is a simulation at speeds its 5 × 5 m lab could not hold; a "
        "laboratory version needs the targets (175)/(179) scaled down, or larger wheels.",
        "",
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
    ]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
