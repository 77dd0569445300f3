"""Section 3.4 of the thesis: the energetic swarm under the three controllers (Figs. 1-11).

Runs the base case (T_des = J_des = 5), T_des ∈ {10, 20, 40} with J_des = 5, and J_des ∈
{10, 20, 40} with T_des = 5, on the built-in ``thesis-3.4`` scenario, and writes
``reports/section_3_4/report.md`` with the figures, a table of steady-state errors and swarm
sizes, and the CSVs behind them.

Usage: python studies/section_3_4.py [--out reports/section_3_4] [--short]

``--short`` shortens the horizon to 4 s (steady window t ≥ 2 s) for a quick check; it is what the
tests run.  The simulation is deterministic (no random numbers): the scenario file and the
command reproduce every number.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd

from workbench.config.scenario import load_scenario
from workbench.io import atomic_write_csv, atomic_write_text, staged_directory
from workbench.plots import swarm as figs
from workbench.simulation import ClosedLoop

CASES = [("base", 5.0, 5.0, "Figs. 1-5"),
         ("T10", 10.0, 5.0, "Fig. 6"), ("T20", 20.0, 5.0, "Fig. 7"), ("T40", 40.0, 5.0, "Fig. 8"),
         ("J10", 5.0, 10.0, "Fig. 9"), ("J20", 5.0, 20.0, "Fig. 10"), ("J40", 5.0, 40.0, "Fig. 11")]


def run_case(name, T_des, J_des, t_final):
    over = {"targets.T_des": T_des, "targets.J_des": J_des}
    if t_final is not None:
        over["simulation.t_final"] = t_final
    return ClosedLoop(load_scenario("thesis-3.4", over)).run()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Reproduce thesis Section 3.4 (Figs. 1-11)")
    ap.add_argument("--out", type=Path, default=Path("reports/section_3_4"))
    ap.add_argument("--short", action="store_true", help="4 s horizon, for a quick check")
    args = ap.parse_args(argv)
    t_final = 4.0 if args.short else None
    rows = []
    with staged_directory(args.out) as out:
        for k, (name, T_des, J_des, fig) in enumerate(CASES, 1):
            start = time.perf_counter()
            r = run_case(name, T_des, J_des, t_final)
            ss = r.steady_state()
            w = r.t >= r.steady_state_start
            rows.append({"case": name, "thesis_figure": fig, "T_des": T_des, "J_des": J_des,
                         "T_rms_rel_error": ss["T_rms_rel_error"], "J_rms_rel_error": ss["J_rms_rel_error"],
                         "centre_rms_error": ss["centre_rms_error"], "rho_mean": float(r.rho[w].mean()),
                         "rho_max": float(r.rho[w].max()), "u_inf_max": ss["u_inf_max"], "status": r.status})
            atomic_write_csv(out / f"{name}_swarm.csv", r.swarm_frame())
            figs.trajectories(r, out / f"{name}_trajectories.png",
                              title=f"T_des = {T_des:g}, J_des = {J_des:g} (cf. {fig})")
            if name == "base":
                figs.size(r, out / "base_size.png")
                figs.centre_tracking(r, out / "base_centre.png")
                figs.temperature(r, out / "base_temperature.png")
                figs.potential(r, out / "base_potential.png")
                figs.inputs(r, out / "base_inputs.png")
            print(f"[{k}/{len(CASES)}] {name}: T err {ss['T_rms_rel_error']:.2e}, J err {ss['J_rms_rel_error']:.2e}, "
                  f"rho_mean {rows[-1]['rho_mean']:.2f} ({time.perf_counter() - start:.1f} s)", file=sys.stderr, flush=True)
        table = pd.DataFrame(rows)
        atomic_write_csv(out / "steady_state.csv", table)
        atomic_write_text(out / "report.md", _report(table, args))
    print(f"wrote {args.out / 'report.md'}")
    return 0


def _report(table: pd.DataFrame, args) -> str:
    cmd = "python studies/section_3_4.py" + (" --short" if args.short else "")
    fmt = table.copy()
    for c in ("T_rms_rel_error", "J_rms_rel_error"):
        fmt[c] = fmt[c].map(lambda v: f"{100 * v:.3f} %")
    for c in ("centre_rms_error", "rho_mean", "rho_max", "u_inf_max"):
        fmt[c] = fmt[c].map(lambda v: f"{v:.3f}")
    lines = [
        "# Section 3.4 — energetic swarm simulation", "",
        f"Command: `{cmd}`. Scenario: built-in `thesis-3.4` (A = B = 0.2, d_i = [2 sin t, 2 sin t], β_i = 3 per "
        "ERRATA 7, x_des = [5 cos t, 5 sin t], Table 11 states and coefficients, Table 12 sliding parameters, "
        "pseudo-inverse allocation (145), RK4 with dt = 1e-3). Deterministic: no seeds are involved.",
        "", "Steady-state window: the second half of the run. Errors are rms(y − y_des)/rms(y_des); "
        "ρ is the swarm size (100).", "",
        fmt.to_markdown(index=False) if _has_tabulate() else _markdown_table(fmt), "",
        "Data: `steady_state.csv`; each case's time series is `<case>_swarm.csv`.", "",
        "## Base case (T_des = J_des = 5)", "",
        "![trajectories](base_trajectories.png)", "", "![size](base_size.png)", "",
        "![centre](base_centre.png)", "", "![temperature](base_temperature.png)", "",
        "![potential](base_potential.png)", "", "![inputs](base_inputs.png)", "",
        "## Higher temperature (J_des = 5)", "",
        *[f"![{c}]({c}_trajectories.png)" for c in ("T10", "T20", "T40")], "",
        "## Higher potential (T_des = 5)", "",
        *[f"![{c}]({c}_trajectories.png)" for c in ("J10", "J20", "J40")], "",
        "## Reading", "",
        "As in the thesis, raising T_des makes the members faster and sweep more area while J_des, and with it "
        "the spread, stays fixed; raising J_des enlarges the swarm (ρ grows roughly like √J_des for equal "
        "α_i). The centre error is set by the boundary layer ε_c = 1 of Table 12 and the disturbance, not by "
        "T_des or J_des.", "",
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
    sys.exit(main())
