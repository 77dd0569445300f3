"""Chapter 2 study: the classic swarm models of Section 2.1 against their analytic bounds, and the
nonholonomic tools of Section 2.3.

For each built-in classic scenario (``aggregation``, ``aggregation-unbounded``, ``foraging-plane``,
``foraging-quadratic``, ``foraging-gaussian``, ``formation``) the nominal run is drawn (one figure
per model), then the model is run from ``--starts`` random initial conditions drawn from
``--seed`` (the scenario's own box) and every bound is compared with what was measured: the
report gives min / median / max of bound/measured over the starts (how conservative each bound is)
and whether any start violated it.

Usage::

    python studies/chapter_2.py                                   # 20 starts per scenario, seed 20261214
    python studies/chapter_2.py --out reports/chapter_2 --force   # regenerates the committed report
    python studies/chapter_2.py --short                           # 2 starts (used by the tests)
    python studies/chapter_2.py --scheduler tcp://host:8786       # the runs on a Dask cluster

Every run (the nominal one and each start of each scenario) is a job on the sweep executor:
``--workers N`` local processes (default all cores) or ``--scheduler ADDRESS``
(:mod:`workbench.executors`).

Writes ``report.md``, ``bounds.csv`` (every start), ``bounds_summary.csv``,
``<scenario>_trajectories.png``, ``<scenario>_size.png`` and ``<scenario>_summary.json`` into
``--out``: by default a new ``runs/study-chapter_2-<timestamp>/``; an existing non-empty ``--out``
is replaced only with ``--force`` (atomically, a folder of files only: :func:`workbench.io.study_output`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pandas as pd

from workbench.config.scenario import read_scenario
from workbench.control import lie
from workbench.executors import Job, add_sweep_arguments, parse_workers, run_jobs, sweep_executor
from workbench.io import atomic_write_csv, atomic_write_json, atomic_write_text, study_output
from workbench.progress import Progress
from workbench.plots import headless_backend, save_figure
from workbench.systems import classic as K

SCENARIOS = ["aggregation", "aggregation-unbounded", "foraging-plane", "foraging-quadratic", "foraging-gaussian",
             "formation"]

#: (scenario, bound key, measured key, equation, what is measured)
PAIRS = [
    ("aggregation", "r_bar", "measured_radius", "(6)", "sup over t >= t_bar of max_i |x_i - x_bar|"),
    ("aggregation", "t_bar", "measured_time", "(7)", "time from which every agent stays in the ball (5)"),
    ("aggregation", "e_bound_15", "measured_max_error_final", "(15)", "max_i |e_i| at t_final"),
    ("aggregation", "r_bar", "final_radius", "(6)", "max_i |x_i - x_bar| at t_final (the thesis's 'real size')"),
    ("aggregation-unbounded", "e_rms_bound_22", "measured_e_rms", "(22)", "e_rms at t_final (at rest)"),
    ("foraging-plane", "r_bar", "measured_radius", "(6) with (37)", "sup over t >= t_bar of max_i |x_i - x_bar|"),
    ("foraging-plane", "t_bar", "measured_time", "(7) with (37)", "time from which every agent stays in the ball"),
    ("foraging-quadratic", "r1", "measured_radius", "(40)", "max_i |x_i - x_bar| at t_final"),
    ("formation", "t_reach_bound", "measured_reaching_time", "(32), sqrt form",
     "first time max |s_ij| <= boundary layer eps"),
    ("formation", "t_reach_32_as_printed", "measured_reaching_time", "(32) as printed", "same"),
    ("formation", "J_bar", "measured_J_bar", "assumption of (31)", "max |d/dt grad_i J| over the run"),
]


def _scenario(name: str) -> K.ClassicScenario:
    raw, n = read_scenario(name)
    return K.load(raw, n)


def nominal_job(name: str):
    """The nominal run of a scenario (a job: a top-level function, its result returned whole)."""
    return K.ClassicLoop(_scenario(name)).run()


def start_job(name: str, k: int, starts: int, seed: int) -> list[dict]:
    """The bound rows of start ``k`` of ``starts`` drawn from ``seed`` (a job)."""
    loop = K.ClassicLoop(_scenario(name))
    b = loop.run(K.initial_conditions(loop.scenario, starts, seed)[k]).bounds
    return [{"scenario": name, "start": k, "equation": eq, "bound_key": bound, "measured_key": measured,
             "bound": b.get(bound), "measured": b.get(measured)} for sc, bound, measured, eq, what in PAIRS if sc == name]


def run(args, stage: Path, pool, bar: Progress | None = None) -> tuple[pd.DataFrame, dict]:
    """The nominal run and ``args.starts`` random starts of every scenario, each a job on ``pool``
    (one advance of ``bar`` per closed-loop run); the figures of the nominal runs in ``stage``."""
    from workbench.plots.classic import size, trajectories

    jobs = [Job(nominal_job, (name,), f"{name} nominal", f"{name}: nominal run") for name in SCENARIOS]
    jobs += [Job(start_job, (name, k, args.starts, args.seed), f"{name} start {k}",
                 f"{name}: start {k + 1} of {args.starts}") for name in SCENARIOS for k in range(args.starts)]
    results = run_jobs(pool, jobs, bar)
    nominal = dict(zip(SCENARIOS, results))
    for name, res in nominal.items():
        save_figure(trajectories(res), stage / f"{name}_trajectories.png")
        save_figure(size(res), stage / f"{name}_size.png")
        atomic_write_json(stage / f"{name}_summary.json", res.summary())
    return pd.DataFrame([row for rows in results[len(SCENARIOS):] for row in rows]), nominal


def summarise(table: pd.DataFrame) -> pd.DataFrame:
    t = table.assign(ratio=table["bound"] / table["measured"], holds=table["measured"] <= table["bound"])
    g = t.groupby(["scenario", "equation", "bound_key", "measured_key"], sort=False)
    return g.agg(bound_median=("bound", "median"), measured_median=("measured", "median"),
                 ratio_min=("ratio", "min"), ratio_median=("ratio", "median"), ratio_max=("ratio", "max"),
                 holds=("holds", "all"), starts=("start", "count")).reset_index()


def lie_checks() -> list[str]:
    """(60) rank and the chained form (64), evaluated at random points (seeded)."""
    uni = lie.unicycle()
    pts = np.random.default_rng(0).uniform(-3, 3, (50, 3))
    r2 = lie.accessibility_rank(uni.columns(), uni.x, pts, depth=2)
    r1 = lie.accessibility_rank(uni.columns(), uni.x, pts, depth=1)
    cf = lie.unicycle_chained_form(uni)
    z = ca.SX.sym("z", 3)
    zdot = lie.transform_vector_field(cf.z, uni.x, uni.vector_field(cf.feedback), cf.q_of_z, z)
    fn = ca.Function("zdot", [z, cf.u], [zdot - ca.vertcat(cf.u[0], cf.u[1], z[1] * cf.u[0])])
    dev = max(float(np.abs(np.asarray(fn(p, u))).max()) for p, u in zip(pts, pts[:, :2]))
    return [f"- Unicycle (58)-(59): rank span{{g1, g2}} = {r1.rank}; rank [g1 g2 [g1,g2]] = {r2.rank} at all "
            f"{len(pts)} sample points (60), so the distribution is not involutive and the constraint (52) is "
            f"nonholonomic; `is_involutive` = {lie.is_involutive(uni.columns(), uni.x, pts)}.",
            f"- Chained form (62)-(63): max |z' - (64)| over the points = {dev:.1e}."]


def markdown(summary: pd.DataFrame, nominal: dict, args, elapsed: float) -> str:
    cmd = f"python studies/chapter_2.py{' --short' if args.short else ''}"
    if not args.short and (args.starts != 20 or args.seed != 20261214):
        cmd += f" --starts {args.starts} --seed {args.seed}"
    if args.out is not None:
        cmd += f" --out {args.out}" + (" --force" if args.force else "")
    L = ["# Chapter 2 study: classic swarm models against their analytic bounds", "",
         f"Command: `{cmd}`.  Random starts: {args.starts} per scenario, drawn with numpy `default_rng({args.seed})` "
         "from each scenario's own `agents.x0` box (`workbench.systems.classic.initial_conditions`).  "
         f"Run time {elapsed:.0f} s.  Every run is one engine window (RK4, the scenario's dt); the nominal run of each "
         "scenario is `workbench simulate <scenario>` (its summary is `<scenario>_summary.json`).", "",
         "## Bounds against measurements", "",
         "ratio = bound / measured over the starts (> 1: the bound holds; large: conservative).  Measured times "
         "are resolved to the output grid, output_every x dt = 0.01 s in every scenario here.  The formation's "
         "reaching time is much shorter than (32) because the gain k is sized by (31) for the assumed J_bar, "
         "which the runs do not reach.", "",
         "| scenario | equation | bound | measured | bound (median) | measured (median) | ratio min | ratio median | ratio max | holds at every start |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in summary.iterrows():
        L.append(f"| {r['scenario']} | {r['equation']} | `{r['bound_key']}` | `{r['measured_key']}` | {r['bound_median']:.4g} | "
                 f"{r['measured_median']:.4g} | {r['ratio_min']:.3g} | {r['ratio_median']:.3g} | {r['ratio_max']:.3g} | "
                 f"{'yes' if r['holds'] else '**no**'} ({r['starts']}) |")
    L += ["", "What is measured:", ""]
    for s, b, m, eq, w in PAIRS:
        L.append(f"- {s}, `{m}`: {w}.")
    L += ["", "## Invariants and exact results (nominal runs)", ""]
    agg = nominal["aggregation"]
    L.append(f"- (4): the centre of `aggregation` moved by {np.abs(agg.centre - agg.centre[0]).max():.1e} over the run "
             "(stationary up to rounding).")
    fp = nominal["foraging-plane"].bounds
    L.append(f"- (36)-(37): the centre of `foraging-plane` moved at {np.round(fp['measured_centre_velocity'], 12).tolist()} "
             f"against -a_sigma = {fp['centre_velocity_37']}.")
    fq = nominal["foraging-quadratic"].bounds
    L.append(f"- (39): |x_bar - c_sigma| went from {fq['centre_error_initial']:.4g} to {fq['centre_error_final']:.3e}; "
             f"the closed form e(0) exp(-A_sigma t) gives {fq['centre_error_closed_form']:.3e} (the pair terms cancel in "
             "the mean, so the centre obeys e_sigma' = -A_sigma e_sigma exactly).")
    fg = nominal["foraging-gaussian"].bounds
    L.append(f"- (41): agents nearest each profile component at t_final: {fg['agents_per_component_final']} "
             "(components 1, 2 are valleys, 3 is a hill): part of the swarm is trapped in the shallower valley, "
             "as the text after (41) warns.  The thesis gives no bound here.")
    un = nominal["aggregation-unbounded"]
    g = un.settings.interaction.parameters
    exact = np.sqrt(g["b"] * (un.M - 1) / (2 * g["a"] * un.M))
    L.append(f"- (20)-(22): with equality in (18)-(19), e_rms at rest is exactly sqrt(b(M-1)/(2aM)) = {exact:.6g} "
             f"(measured {un.bounds['measured_e_rms']:.6g}); (22) drops the factor (M-1)/M, so it is tight to "
             f"sqrt(M/(M-1)) = {np.sqrt(un.M / (un.M - 1)):.4g}.")
    fo = nominal["formation"].bounds
    L.append(f"- (32)-(34): `formation` reached the boundary layer at t = {fo['measured_reaching_time']:.3g} s "
             f"(bound {fo['t_reach_bound']:.3g} s; as printed {fo['t_reach_32_as_printed']:.3g} s); every pair distance "
             f"was within 1 % of d_ij from t = {fo['measured_time_within_1pct']:.3g} s (sliding phase "
             f"{fo['sliding_phase_s']:.3g} s); final relative error {fo['distance_error_rel_final']:.1e}.  Gain k = "
             f"{fo['k']:.4g} >= (31) = {fo['k_31']:.4g}; assumed J_bar = {fo['J_bar']:g}, measured {fo['measured_J_bar']:.3g}.")
    L += ["", "## Nonholonomic tools (Section 2.3)", "", *lie_checks(), "",
          "## Notes on the formulas", "",
          "- (2) is used with ERRATA 1 (`exp(-|y|^2/c)`).",
          "- (32) as printed, `max 2 V_i(0)/eta_i`, is not what the sliding condition gives: from "
          "`V' <= -eta |s|_1 <= -eta sqrt(2V)` the reaching time is at most `sqrt(2 V_i(0))/eta_i = |s_i(0)|/eta_i` "
          "(`t_reach_bound`).  The printed form is dimensionally inconsistent and smaller than the correct one when "
          "|s_i(0)| < 1; both are reported.",
          "- (31) as printed, `(M_up f_bar + J_bar + eta)/M_low`, equals the gain the sliding condition needs for "
          "`M_i = m_i I`, `f_bar + M_up (J_bar + eta)`, when the masses are 1 (as in `formation`); the larger is used.",
          "- J_bar (the bound on |d/dt grad J| that (31) assumes) is not known a priori; the run measures it.",
          "- r_bar (6) and t_bar (7) also hold for the plane profile (37): a uniform field moves every agent alike "
          "and leaves e_i = x_i - x_bar unchanged.", ""]
    for name in SCENARIOS:
        L += [f"### {name}", "", f"![{name} paths]({name}_trajectories.png) ![{name} size]({name}_size.png)", ""]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="2 starts per scenario (for tests)")
    ap.add_argument("--starts", type=int, default=20, help="random initial conditions per scenario (default 20)")
    ap.add_argument("--seed", type=int, default=20261214, help="seed of the starts (default 20261214)")
    ap.add_argument("--out", default=None,
                    help="report folder (default a new runs/study-chapter_2-<timestamp>/; the committed report: "
                         "--out reports/chapter_2 --force)")
    ap.add_argument("--force", action="store_true", help="replace --out if it exists (a folder of files a study wrote)")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_sweep_arguments(ap)
    args = ap.parse_args(argv)
    headless_backend()  # figures off-screen (unless MPLBACKEND says otherwise)
    if args.short:
        args.starts = 2
    t0 = time.perf_counter()
    # the executor first: a bad --workers or an unreachable --scheduler fails before --out is touched
    with sweep_executor(parse_workers(args.workers), args.scheduler) as pool, \
            study_output(args.out, "chapter_2", force=args.force) as folder, folder.staged() as stage, \
            Progress(len(SCENARIOS) * (1 + args.starts), "chapter 2", unit=" runs", enabled=not args.quiet) as bar:
        table, nominal = run(args, stage, pool, bar)
        summary = summarise(table)
        atomic_write_csv(stage / "bounds.csv", table)
        atomic_write_csv(stage / "bounds_summary.csv", summary)
        atomic_write_text(stage / "report.md", markdown(summary, nominal, args, time.perf_counter() - t0))
    print(f"wrote {folder.path / 'report.md'}")
    return 0


if __name__ == "__main__":
    from workbench.errors import InputError

    try:
        sys.exit(main())
    except InputError as exc:  # e.g. --out exists without --force: one line, exit 2
        print(f"chapter_2.py: error: {exc}", file=sys.stderr)
        sys.exit(2)
