"""Section 3.5 study: control allocation with saturation and the feasibility map (Figs. 12-15).

1. Figs. 12-13: thesis-3.4 with saturated allocation (146) at ±5 (``workbench simulate
   --allocation saturated --u-max 5``): the clipped inputs of member 1 and the residual.
2. The map u_sat_min(T, J) over the thesis domain (147)-(148) (ERRATA 8: thesis-3.4's scenario
   with T_des and J_des varied), with the planes (150) (Fig. 15).
3. Fig. 14: two-stage limits at T = J = 5: the transient minimum before t_ss, u_sat_min after.

Usage::

    python studies/section_3_5.py            # 7×7 grid, t_final 20 s (about 30-60 min on 2 cores)
    python studies/section_3_5.py --short    # 2×2 grid, t_final 8 s (a few minutes; used by tests)

Writes ``reports/section_3_5/report.md`` with its figures; the map's own folder
(``map/``: feasibility.csv, fit.json, ...) is kept, and a rerun resumes it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from workbench.config.scenario import load_scenario
from workbench.feasibility import FeasibilitySettings, parse_spec, run_grid
from workbench.io import atomic_write_text
from workbench.plots import feasibility as figs
from workbench.simulation import ClosedLoop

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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", action="store_true", help="2×2 grid at t_final 8 s (for tests)")
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "section_3_5")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default all cores)")
    ap.add_argument("--force", action="store_true", help="recompute the map instead of resuming it")
    ap.add_argument("--map", type=Path, default=None,
                    help="the map's folder (default OUT/map); an existing one with the same settings is resumed")
    args = ap.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_final = 8.0 if args.short else 20.0
    T_spec, J_spec = ("5,20", "5,20") if args.short else ("5:20:7", "5:20:7")
    base = load_scenario("thesis-3.4", {"simulation.t_final": t_final})
    t_ss = base.simulation.steady_state_start

    # ---- Figs. 12-13
    say(f"Figs. 12-13: saturated allocation at ±5, t_final {t_final:g} s")
    sat5 = ClosedLoop(base.with_overrides({"allocation.method": "saturated", "allocation.u_max": 5.0})).run()
    figs.saturated_inputs(sat5, out / "fig12_inputs_u5.png", agent=1, bounds=[(0, t_final, 5.0)])
    figs.residual(sat5, out / "fig13_residual_u5.png")
    s5 = window_stats(sat5, t_ss)

    # ---- the map (Fig. 15)
    say(f"feasibility map --T {T_spec} --J {J_spec} (progress below)")
    settings = FeasibilitySettings.from_scenario(base)
    map_dir = args.map or out / "map"
    resume = (map_dir / "feasibility.csv").exists() and not args.force
    grid = run_grid(settings, parse_spec(T_spec), parse_spec(J_spec), map_dir, workers=args.workers,
                    resume=resume, force=args.force)
    figs.write_map_figures(grid.results, grid.fit, map_dir)
    shutil.copyfile(map_dir / "surface.png", out / "fig15_surface.png")
    shutil.copyfile(map_dir / "contour.png", out / "fig15_contour.png")

    # ---- Fig. 14: two-stage limits at T = J = 5
    p55 = next((r for r in grid.results if (r.T_des, r.J_des) == (5.0, 5.0)), None)
    fig14 = None
    if p55 is not None and p55.u_sat_min is not None and p55.u_sat_min_transient is not None:
        say("Fig. 14: two-stage limits at T = J = 5")
        U_tr, U_ss = p55.u_sat_min_transient, p55.u_sat_min
        two = ClosedLoop(base.with_overrides({"allocation.method": "saturated", "allocation.u_max": U_ss,
                                              "allocation.u_max_transient": U_tr, "allocation.t_transient": t_ss})).run()
        figs.saturated_inputs(two, out / "fig14_two_stage.png", agent=1, bounds=[(0, t_ss, U_tr), (t_ss, t_final, U_ss)],
                              title=f"Two-stage limits: ±{U_tr:.1f} before t = {t_ss:g} s, ±{U_ss:.1f} after (cf. Fig. 14)")
        fig14 = (U_tr, U_ss, window_stats(two, t_ss))

    say("writing report.md")
    atomic_write_text(out / "report.md", report(args.short, t_final, t_ss, T_spec, J_spec, s5, grid, fig14))
    say(f"done: {out / 'report.md'}")
    return 0


def report(short, t_final, t_ss, T_spec, J_spec, s5, grid, fig14) -> str:
    fit = grid.fit
    L = []
    L.append("# Section 3.5: control allocation with saturation and the feasibility map\n")
    L.append(f"Generated by `python studies/section_3_5.py{' --short' if short else ''}`. Scenario `thesis-3.4` "
             "(A = B = 0.2, d_i = 2 sin t, x̄_des = [5 cos t, 5 sin t], Tables 11-12; ERRATA 8: the thesis does not "
             f"say which scenario Fig. 15 used), dt = 1e-3, t ∈ [0, {t_final:g}] s, steady-state window "
             f"[{t_ss:g}, {t_final:g}] s.{' **Short mode**: 2×2 grid, 8 s horizon.' if short else ''}\n")
    L.append("## Figs. 12-13: saturation at ±5\n")
    L.append("![Fig. 12](fig12_inputs_u5.png)\n\n![Fig. 13](fig13_residual_u5.png)\n")
    L.append(f"With every |u_i| ≤ 5 the allocation (146) is infeasible and the best effort misses ν: "
             f"max ‖Bu − ν‖ = {s5['transient_residual_max']:.3g} before t_ss and {s5['steady_residual_max']:.3g} after "
             "(Fig. 13's message: ±5 is well below the minimum allowable value).\n")
    L.append("## The map u_sat_min(T, J)\n")
    L.append(f"`workbench feasibility --grid --T {T_spec} --J {J_spec}` (bisection tolerance 0.1, residual "
             "criterion ‖Bu − ν‖ ≤ 1e-6‖ν‖ at every step of the window, u_upper = 200, transient bound 200 while "
             "the steady window is searched). Definitions: `docs/feasibility.md`.\n")
    L.append("| T_des | J_des | u_sat_min | transient min | u_lp_steady_max | u_pinv_steady_max | probes | status | wall [s] |")
    L.append("|---:|---:|---:|---:|---:|---:|---:|---|---:|")
    for r in grid.results:
        L.append(f"| {r.T_des:g} | {r.J_des:g} | {fmt(r.u_sat_min)} | {fmt(r.u_sat_min_transient)} | "
                 f"{fmt(r.u_lp_steady_max)} | {fmt(r.u_pinv_steady_max)} | {r.n_bisection} | {r.status} | {r.wall_s:.0f} |")
    L.append("")
    L.append("![Fig. 15 surface](fig15_surface.png)\n\n![contour](fig15_contour.png)\n")
    L.append("### Planes (150): u_sat_min ≤ c0 + c1 T + c2 J\n")
    L.append("| plane | c0 | c1 | c2 | max violation | mean height above the points |")
    L.append("|---|---:|---:|---:|---:|---:|")
    for name, label in (("tight", "tight (LP, lowest plane above every point)"), ("least_squares", "least squares"),
                        ("thesis", "thesis")):
        c = fit.get(name)
        if c:
            L.append(f"| {label} | {c['c0']:.2f} | {c['c1']:.3f} | {c['c2']:.3f} | {fmt(c.get('max_violation'), '.3g')} | "
                     f"{fmt(c.get('mean_height_above'))} |")
    L.append("")
    if fig14:
        U_tr, U_ss, st = fig14
        L.append("## Fig. 14: two-stage limits at T = J = 5\n")
        L.append("![Fig. 14](fig14_two_stage.png)\n")
        L.append(f"±{U_tr:.2f} (the transient minimum) before t_ss = {t_ss:g} s and ±{U_ss:.2f} (u_sat_min) after, in one "
                 f"`ClosedLoop` run: max ‖Bu − ν‖ = {st['transient_residual_max']:.3g} before t_ss and "
                 f"{st['steady_residual_max']:.3g} after. u_sat_min was searched with the transient at ±200, so the "
                 "state entering the steady window differs here; a residual above round-off after t_ss would show that "
                 "the two minima are not independent.\n")
    L.append("## What differs from the thesis, and why\n")
    L.append(differences(grid, fit))
    return "\n".join(L) + "\n"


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
        "are thesis-3.4's, with a bisection to 0.1 and a residual of at most 1e-6‖ν‖ at every step of the steady "
        "window. (ii) u_sat_min is a closed-loop quantity: a lower bound changes the trajectory (through the null "
        "space of B), so it lies between the per-instant LP bound along its own run (u_lp_steady_max) and the "
        "pseudo-inverse's peak (u_pinv_steady_max), and depends on the whole run, not on (T, J) alone. (iii) The "
        "thesis's Fig. 14 numbers (±25 transient, ±36 steady) contradict its own text (ERRATA 12); only the method "
        "carries over.")
    far = sorted((r for r in have if r.u_lp_steady_max is not None and r.u_sat_min - r.u_lp_steady_max > 1.0),
                 key=lambda r: r.u_lp_steady_max - r.u_sat_min)
    if far:
        listed = ", ".join(f"({r.T_des:g}, {r.J_des:g}): {r.u_sat_min:.2f} vs {r.u_lp_steady_max:.2f}" for r in far[:4])
        P.append(f"At {len(far)} of {len(have)} points u_sat_min lies more than 1 above the LP bound along its own final "
                 f"run ({listed}{', ...' if len(far) > 4 else ''}): there a bound 0.1 lower changes the trajectory enough "
                 "to fail at another instant. The closed loop is sensitive to U, feasibility need not be monotone in U, "
                 "and u_sat_min is to be read as the lower end of the operating interval (149) (docs/feasibility.md, "
                 "\"Monotonicity\"). This is also why the surface is not smooth.")
    tr_higher = [r for r in have if r.u_sat_min_transient is not None and r.u_sat_min_transient > r.u_sat_min]
    if have:
        P.append(f"The transient minimum exceeds the steady one at {len(tr_higher)} of {len(have)} points (the thesis's "
                 "text expects the transient to need more).")
    P.append("The general bound (153) with time-varying T_des and J_des is not computed.")
    return " ".join(P) + "\n"


if __name__ == "__main__":
    sys.exit(main())
