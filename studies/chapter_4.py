"""Chapter 4 study: the thesis's method, its improved variant and output error, on generated data;
interval coverage; a D-optimal experiment; the Huber loss on mis-detected frames.

1. **Methods.** For each noise level, ``--seeds`` independent seeds (seed ``1000 * level + i``: no
   seed is reused across levels), camera data (25 Hz) for ``servo-multi`` / ``wmr-multi`` (Table 4
   servo, Table 9 WMR) are fitted by ``--method thesis`` (the literal (159)-(161)),
   ``equation-error`` (this project's ZOH-consistent variant) and ``output-error``.  Per method,
   level and parameter: bias and spread of the relative error, mean reported standard error,
   spread/SE and the coverage of the reported 95 % interval.
2. **Output-error coverage.** ``--coverage-seeds`` (200) seeds per level fitted by output error,
   each also given to the ideal estimator (the linearisation at the truth with the true noise),
   so that a shortfall of coverage is split into the noise draw and the method's own error.
3. **Experiment design.** ``design-experiment servo`` (Table 4 prior, 15 s, 25 Hz, |U| <= 1,
   0.01 rad): predicted SEs and correlations against the +/-0.5 V step pair of the same length;
   then data generated from the schedule over 20 seeds and fitted: realised SEs against the
   prediction.
4. **Robust loss.** Files with 3 % mis-detected frames (servo: angle off by 1-3 rad; WMR: x, y off
   by 15-45 cm and theta by 1-3 rad), fitted with least squares and with ``--loss huber``.

Usage::

    python studies/chapter_4.py                                   # full study (about 8 min on 2 cores)
    python studies/chapter_4.py --out reports/chapter_4 --force   # regenerates the committed report
    python studies/chapter_4.py --short                           # a few seeds of each part (used by the tests)
    python studies/chapter_4.py --scheduler tcp://host:8786       # every fit on a Dask cluster
    python studies/chapter_4.py --out DIR --resume                # continue a run that stopped

Every design, fit and ideal estimator is a job on the sweep executor (``--workers N`` local
processes, default all cores, or ``--scheduler ADDRESS``: :mod:`workbench.executors`), recorded in
``jobs.jsonl`` as it finishes: an interrupted run keeps what it computed and ``--resume`` continues
it.  Writes ``report.md``, ``estimates.csv``, ``summary.csv``, ``design.json``, ``coverage.csv``,
``design_schedule.csv``, ``design_fits.csv``, ``huber.csv``, ``errors.png`` and ``jobs.jsonl`` into
``--out``, in place: by default a new ``runs/study-chapter_4-<timestamp>/``; an existing non-empty
``--out`` is continued only with ``--resume`` and replaced only with ``--force`` (a folder of files
a study wrote; both checked before anything is computed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from scipy import stats

from workbench.identification import IdentifyOptions, generate, identify, load_data, make_geometry
from workbench.identification.design import DesignOptions, design_experiment, write_schedule
from workbench.identification.experiments import load_schedule
from workbench.identification.fitting import accurate_grids, initial_q, jacobian_at, make_problem
from workbench.identification.options import DEFAULT_EPS, EPS_START
from workbench.identification.output_error import substeps_for
from workbench.identification.simulate import SPECS
from workbench.identification.synthetic import true_parameters
from workbench.errors import InputError
from workbench.executors import Job, JobLog, add_sweep_arguments, parse_workers, run_jobs, sweep_executor
from workbench.io import OutputFolder, atomic_write_csv, atomic_write_text
from workbench.progress import Progress, write_line
from workbench.plots import headless_backend, new_figure, save_figure

GEOMETRY = dict(wheel_radius=0.033, axle_length=0.12)  # an assumed WMR (the thesis gives none, ERRATA 9)
WMR_NOISE_THETA_RATIO = 2.0  # theta noise (rad) per position noise (m)
METHODS = ("thesis", "equation-error", "output-error")
TRUTH = {**true_parameters("servo"), **true_parameters("wmr")}
IDEAL_Z = float(stats.norm.ppf(0.975))


def log(msg):
    write_line(msg)


def fit_rows(data, opts, truth, extra):
    t0 = time.perf_counter()
    res = identify(data, opts)
    dt = time.perf_counter() - t0
    rows = []
    for name, p in res.estimates.items():
        lo, hi = p.ci95
        rows.append({**extra, "method": opts.method.value, "parameter": name, "estimate": p.value,
                     "std_error": p.std_error, "covered": bool(lo <= truth[name] <= hi), "seconds": dt})
    return rows, res


# ----------------------------------------------------------------------------- the jobs
# Each job is a top-level function run in a worker (local or Dask): its inputs travel in memory,
# the files identification reads are written in the worker's own temporary folder, and it
# returns JSON-ready data (what the study's JobLog records for --resume).

def _dataset(frame: pd.DataFrame | str):
    """``load_data`` of a generated frame (or a CSV text) written in the worker's temporary folder:
    the round trip through the CSV that every fit reads."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "data.csv"
        if isinstance(frame, str):
            atomic_write_text(path, frame)
        else:
            atomic_write_csv(path, frame)
        return load_data(path)


def _generated(model, noise, seed, geometry, experiments=None):
    kw = {"geometry": geometry, "noise_theta": WMR_NOISE_THETA_RATIO * noise} if model == "wmr" else {}
    return _dataset(generate(model, experiments or [f"{model}-multi"], noise=noise, seed=seed, **kw))


def thesis_job(csv_text: str, method: str) -> float:
    """a1 of the committed servo data by one method (the report's first section)."""
    return float(identify(_dataset(csv_text), method=method, per_experiment=False).estimates["a1"].value)


def ideal_job(model, level, noise):
    """The ideal against which output error's intervals are judged: the linearised (Gauss-Newton)
    estimator at the truth with the true noise levels, ``p_lin - p_true = A (w * e)`` for the
    camera noise ``e`` and channel weights ``w = 1/sigma``, and its exact standard errors ``se``
    (for Gaussian noise ``(p_lin - p_true) / se`` is exactly N(0, 1)).  One per model and level,
    at the level's first seed: the Jacobian at the truth does not depend on the seed (the servo's
    initial angle enters additively).  For the WMR (whose noise-free twin is the same for every
    seed) also the twin's outputs, ``clean_y``."""
    geometry = make_geometry(**GEOMETRY)
    clean = clean_data(model, 1000 * level, geometry)
    names = SPECS[model].param_names
    p = np.array([TRUTH[n] for n in names])
    sig = np.array([noise] if model == "servo" else [noise, noise, WMR_NOISE_THETA_RATIO * noise])
    free, lo, hi = np.ones(len(names), bool), np.full(len(names), -np.inf), np.full(len(names), np.inf)
    geo = geometry if model == "wmr" else None
    n_sub = substeps_for([e.dt for e in clean.experiments], p, model, EPS_START)
    base = make_problem(clean, geo, DEFAULT_EPS, n_sub, free, lo, hi, 1 / sig)
    prob = make_problem(clean, geo, DEFAULT_EPS, n_sub, free, lo, hi, 1 / sig, accurate_grids(base, p))
    J = jacobian_at(prob, p, initial_q(clean)).J
    cov = np.linalg.inv(J.T @ J)
    return {"A": -(cov @ J.T)[: len(names)], "se": np.sqrt(np.diag(cov))[: len(names)], "w": 1 / sig,
            "clean_y": [c.y for c in clean.experiments] if model == "wmr" else None}


def clean_data(model, seed, geometry):
    """The noise-free twin of a generated file: the same seed draws the same servo initial angles
    (the WMR's starts do not depend on the seed: seed 0)."""
    kw = {"geometry": geometry} if model == "wmr" else {}
    return _dataset(generate(model, [f"{model}-multi"], noise=0.0, seed=seed if model == "servo" else 0, **kw))


def run_case(model, noise, seed, methods, ideal):
    """The fits of one generated file by ``methods``; output error's rows also carry the ideal
    estimator's reading of the same noise draw (``ideal``: :func:`ideal_job` of the level)."""
    geometry = make_geometry(**GEOMETRY)
    data = _generated(model, noise, seed, geometry)
    rows = []
    for method in methods:
        r, _ = fit_rows(data, IdentifyOptions(method=method, geometry=geometry, per_experiment=False), TRUTH,
                        {"model": model, "noise": noise, "seed": seed, "comparison": len(methods) > 1})
        if method == "output-error":
            clean_y = ideal["clean_y"] or [c.y for c in clean_data(model, seed, geometry).experiments]
            A, se, w = (np.asarray(ideal[k]) for k in ("A", "se", "w"))
            e = np.concatenate([((d.y - np.asarray(c)) * w[:, None]).flatten(order="F")
                                for d, c in zip(data.experiments, clean_y)])
            z_lin = (A @ e) / se
            for row, z, s in zip(r, z_lin, se):
                row.update(z=(row["estimate"] - TRUTH[row["parameter"]]) / row["std_error"], z_ideal=float(z),
                           se_over_ideal=row["std_error"] / s, ideal_covered=bool(abs(z) <= IDEAL_Z))
        rows += r
    return rows


def design_job(duration, segments):
    """``design-experiment servo`` (Table 4 prior, 25 Hz, |U| <= 1, 0.01 rad): what the report
    quotes, ``design.json`` and the schedule's CSV."""
    opts = DesignOptions("servo", duration=duration, rate=25.0, u_max=1.0, noise=0.01, segments=segments)
    t0 = time.perf_counter()
    d = design_experiment(opts)
    seconds = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        write_schedule(d.schedule, Path(tmp) / "design_schedule.csv")
        schedule = (Path(tmp) / "design_schedule.csv").read_text()
    pred = {k: {"names": list(p.names), "std_error": dict(p.std_error), "max_abs_correlation": p.max_abs_correlation}
            for k, p in (("predicted", d.predicted), ("baseline", d.baseline))}
    return {"seconds": seconds, "solver_status": d.solver_status, "levels": len(d.schedule.levels),
            "duration": d.options.duration, "segments": d.options.segments,
            "max_correlation": d.options.max_correlation, **pred, "json": d.to_dict(), "schedule_csv": schedule}


def design_fit_job(schedule_csv: str, seed: int):
    """Data generated from the designed schedule (seed ``seed``) and fitted."""
    with tempfile.TemporaryDirectory() as tmp:
        atomic_write_text(Path(tmp) / "schedule.csv", schedule_csv)
        sched = load_schedule(Path(tmp) / "schedule.csv", "servo")
    r, _ = fit_rows(_dataset(generate("servo", [sched], noise=0.01, seed=seed)), IdentifyOptions(per_experiment=False),
                    TRUTH, {"seed": seed})
    return r


def corrupt(frame, cols, mags, frac, seed):
    rng = np.random.default_rng(seed)
    bad = rng.random(len(frame)) < frac
    for c, m in zip(cols, mags):
        frame.loc[bad, c] = frame.loc[bad, c] + rng.choice([-1, 1], bad.sum()) * rng.uniform(0.5, 1.5, bad.sum()) * m
    return frame, int(bad.sum())


def huber_job(model, seed):
    """A file with 3 % mis-detected frames fitted by least squares and by the Huber loss."""
    geometry = make_geometry(**GEOMETRY)
    if model == "servo":
        f, nbad = corrupt(generate("servo", ["servo-multi"], noise=0.01, seed=seed), ["angle"], [2.0], 0.03, seed)
    else:
        f, nbad = corrupt(generate("wmr", ["wmr-multi"], noise=0.005, noise_theta=0.01, seed=seed,
                                   geometry=geometry), ["x", "y", "theta"], [0.3, 0.3, 2.0], 0.03, seed)
    data = _dataset(f)
    rows = []
    for loss in ("least-squares", "huber"):
        try:
            r, res = fit_rows(data, IdentifyOptions(loss=loss, geometry=geometry, per_experiment=False), TRUTH,
                              {"model": model, "seed": seed, "corrupted_frames": nbad})
            for row in r:
                row["loss"] = loss
                row["outliers_listed"] = len(res.robust["outliers"]) if res.robust else None
            rows += r
        except Exception as exc:  # the study records a failure rather than stopping
            rows.append({"model": model, "seed": seed, "loss": loss, "error": f"{type(exc).__name__}: {exc}"})
    return rows


def coverage_table(est: pd.DataFrame) -> pd.DataFrame:
    """Output error per model, level and parameter over all its seeds: coverage with its
    Clopper-Pearson 95 % interval, the ideal estimator's coverage on the same noise draws, the
    largest |z - z_ideal| and the mean SE over the ideal SE."""
    oe = est[est["method"] == "output-error"]
    rows = []
    for (m, n, p), g in oe.groupby(["model", "noise", "parameter"], sort=False):
        g = g.sort_values("seed")
        k, N = int(g["covered"].sum()), len(g)
        lo = stats.beta.ppf(0.025, k, N - k + 1) if k > 0 else 0.0
        hi = stats.beta.ppf(0.975, k + 1, N - k) if k < N else 1.0
        rows.append({"model": m, "noise": n, "parameter": p, "seeds": N, "coverage": k / N, "ci_low": lo,
                     "ci_high": hi, "coverage_first50": g["covered"].iloc[:50].mean(),
                     "ideal_coverage": g["ideal_covered"].mean(),
                     "ideal_coverage_first50": g["ideal_covered"].iloc[:50].mean(), "std_z": g["z"].std(ddof=1),
                     "max_abs_z_minus_ideal": float((g["z"] - g["z_ideal"]).abs().max()),
                     "se_over_ideal": g["se_over_ideal"].mean()})
    return pd.DataFrame(rows)


def summarise(est: pd.DataFrame, keys=("model", "noise", "method", "parameter")) -> pd.DataFrame:
    est = est.assign(truth=est["parameter"].map(TRUTH))
    est = est.assign(rel_error=(est["estimate"] - est["truth"]) / est["truth"].abs(),
                     rel_se=est["std_error"] / est["truth"].abs())
    g = est.groupby(list(keys), sort=False)
    out = g.agg(bias=("rel_error", "mean"), spread=("rel_error", "std"), mean_se=("rel_se", "mean"),
                coverage=("covered", "mean"), seeds=("rel_error", "count")).reset_index()
    out["spread_over_se"] = out["spread"] / out["mean_se"]
    return out


def figure(est: pd.DataFrame, path: Path):
    """errors.png: the relative error of each parameter, one panel per model and parameter, a box
    per noise level and method (the methods side by side, in the legend)."""
    est = est.assign(rel=100 * (est["estimate"] - est["parameter"].map(TRUTH)) / est["parameter"].map(TRUTH).abs())
    models = list(dict.fromkeys(est["model"]))
    params = {m: list(dict.fromkeys(est.loc[est["model"] == m, "parameter"])) for m in models}
    cols = 3
    rows = [(m, params[m][k:k + cols]) for m in models for k in range(0, len(params[m]), cols)]
    fig = new_figure((11, 2.9 * len(rows) + 0.6))
    axes = fig.subplots(len(rows), cols, squeeze=False)
    methods = list(dict.fromkeys(est["method"]))
    colours = {m: f"C{k}" for k, m in enumerate(methods)}
    width = 0.8 / len(methods)
    noise_unit = {"servo": "angle noise σ [rad]", "wmr": "position noise σ [m] (θ: 2σ rad)"}
    for r, (model, names) in enumerate(rows):
        for c in range(cols):
            ax = axes[r, c]
            if c >= len(names):
                ax.set_visible(False)
                continue
            sub = est[(est["model"] == model) & (est["parameter"] == names[c])]
            levels = sorted(sub["noise"].unique())
            for k, method in enumerate(methods):
                data = [sub.loc[(sub["noise"] == lv) & (sub["method"] == method), "rel"].to_numpy() for lv in levels]
                pos = np.arange(len(levels)) + (k - (len(methods) - 1) / 2) * width
                box = ax.boxplot(data, positions=pos, widths=0.9 * width, patch_artist=True, manage_ticks=False,
                                 flierprops={"markersize": 2}, medianprops={"color": "k"})
                for patch in box["boxes"]:
                    patch.set_facecolor(colours[method])
                    patch.set_alpha(0.6)
            ax.set_xticks(np.arange(len(levels)), [f"{lv:g}" for lv in levels], fontsize=9)
            ax.axhline(0, color="k", lw=0.6)
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_title(f"{model}: {names[c]}", fontsize=10)
            ax.set_xlabel(noise_unit.get(model, "noise σ"), fontsize=9)
            ax.set_ylabel("relative error [%]", fontsize=9)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
    from matplotlib.patches import Patch

    names = {"thesis": "thesis (159)-(161)", "equation-error": "equation error (ZOH variant)",
             "output-error": "output error"}
    fig.legend([Patch(facecolor=colours[m], alpha=0.6) for m in methods], [names.get(m, m) for m in methods],
               loc="outside lower center", ncol=len(methods), fontsize=9)
    fig.suptitle("Relative error of the estimates over the seeds, per noise level and method")
    save_figure(fig, path)


def _pct(x):
    return f"{100 * x:+.3f}" if np.isfinite(x) else "-"


def markdown(summary, coverage, thesis_a1, design, huber, args, elapsed) -> str:
    cmd = "python studies/chapter_4.py" + (" --short" if args.short else "") + \
        ("" if args.out is None else f" --out {args.out}" + (" --force" if args.force else ""))
    if args.seeds != 50 and not args.short:
        cmd += f" --seeds {args.seeds}"
    if args.coverage_seeds != 200 and not args.short:
        cmd += f" --coverage-seeds {args.coverage_seeds}"
    L = ["# Chapter 4 study: the thesis's method, its variant and output error; coverage; design; Huber", "",
         f"Command: `{cmd}` (run time {elapsed:.0f} s).  Everything below is regenerated by it.", "",
         "Generated 25 Hz camera data (`workbench.identification.generate`; truth simulated with 0.5 ms RK4 "
         "steps and the sign smoothed over 1e-3 rad/s) with Table 4 (right motor) / Table 9 parameters, "
         "experiment sets `servo-multi` (IC#1, IC#2, +0.3 V, -0.15 V) and `wmr-multi` (IC#4, IC#5, "
         f"(0.3, 0.5) V, (-0.2, 0.35) V), 15 s each.  WMR geometry assumed R = {GEOMETRY['wheel_radius']} m, "
         f"l = {GEOMETRY['axle_length']} m (ERRATA 9); theta noise = {WMR_NOISE_THETA_RATIO:g} x position noise.  "
         f"Seeds: {args.seeds} independent seeds per noise level (seed = 1000 x level index + i; no seed is "
         "shared between levels).", "",
         "## The thesis's literal method on `data/identification/servo_multi.csv`", "",
         f"`workbench identify data/identification/servo_multi.csv --method thesis`: a1 = {thesis_a1['thesis']:.2f} "
         f"(truth 329.28; {100 * (thesis_a1['thesis'] / 329.2818 - 1):+.1f} %), the ZOH-consistent variant "
         f"`--method equation-error`: {thesis_a1['equation-error']:.2f} "
         f"({100 * (thesis_a1['equation-error'] / 329.2818 - 1):+.1f} %), output error: "
         f"{thesis_a1['output-error']:.2f} ({100 * (thesis_a1['output-error'] / 329.2818 - 1):+.2f} %).  "
         "The literal method takes omega and omegadot as central differences of the angle at the interior "
         "samples, (theta[k+1] - theta[k-1])/2h and (theta[k+1] - 2 theta[k] + theta[k-1])/h^2, against U(t_k); "
         "nesting the first difference twice would give 200.3 instead.", ""]
    for model in dict.fromkeys(summary["model"]):
        L += [f"## {model}: bias, spread, standard errors and 95 % coverage", "",
              "| noise | method | parameter | bias (%) | spread (%) | mean SE (%) | spread / SE | coverage | seeds |",
              "|---|---|---|---|---|---|---|---|---|"]
        for _, r in summary[summary["model"] == model].iterrows():
            L.append(f"| {r['noise']:g} | {r['method']} | {r['parameter']} | {_pct(r['bias'])} | "
                     f"{100 * r['spread']:.3f} | {100 * r['mean_se']:.3g} | {r['spread_over_se']:.2f} | "
                     f"{100 * r['coverage']:.0f} % | {r['seeds']} |")
        L.append("")
    L += ["Reading the tables: the equation-error standard errors (OLS `s^2 (A^T A)^-1` of the regression) are not "
          "optimistic but too large where the method works (spread/SE well below 1: the residuals of differenced "
          "camera data are strongly coloured -- second differences of white noise are correlated over 3 samples "
          "-- and dominated by the smeared transients, not by independent errors); the intervals still miss "
          "because the estimates are biased.  Output error: the fit continues the sign smoothing from 0.05 to "
          "1e-3 rad/s and refines the RK4 grid where a speed's sign switches, which removes the +0.02 % bias a "
          "fixed 10 ms step made at every start from rest; its coverage is tested next.", "",
          "![relative errors](errors.png)", ""]
    n_cov = int(coverage["seeds"].min()) if len(coverage) else 0
    p_low = float(stats.binom.sf(int(0.1 * n_cov), n_cov, 0.05)) if n_cov else float("nan")
    p_low50 = float(stats.binom.sf(5, 50, 0.05))
    L += ["## Output error: 95 % interval coverage", "",
          f"{n_cov} independent seeds per level (the first {args.seeds} are those of the comparison above).  "
          "Beside the fit, each noise draw is also given to the *ideal* estimator: the Gauss-Newton linearisation "
          "at the truth with the true noise levels, whose standardised error `z_ideal` is exactly N(0, 1) for "
          "Gaussian noise (`ideal_estimator` in `studies/chapter_4.py`).  `max |z - z_ideal|` is the largest "
          "difference, over the seeds, between the fit's standardised error `z = (estimate - truth) / SE` and the "
          "ideal's: small values mean the fit *is* its linearisation (no bias, no nonlinearity, no covariance "
          "error at this noise level), so that any shortfall of coverage is the noise draw, shared by the ideal "
          "estimator.  `SE / ideal SE` is the mean ratio of the reported standard error (from the residuals at the "
          "estimate) to the exact one.", "",
          "| model | noise | parameter | seeds | coverage | Clopper-Pearson 95 % | first 50 seeds | ideal estimator, "
          "same draws | std of z | max abs(z - z_ideal) | SE / ideal SE |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in coverage.iterrows():
        L.append(f"| {r['model']} | {r['noise']:g} | {r['parameter']} | {r['seeds']} | {100 * r['coverage']:.1f} % | "
                 f"{100 * r['ci_low']:.1f}-{100 * r['ci_high']:.1f} % | {100 * r['coverage_first50']:.0f} % | "
                 f"{100 * r['ideal_coverage']:.1f} % | {r['std_z']:.3f} | {r['max_abs_z_minus_ideal']:.3f} | "
                 f"{r['se_over_ideal']:.4f} |")
    L += ["", "Lowest coverage per model and level: " +
          "; ".join(f"{m} {n:g}: {100 * g['coverage'].min():.1f} %"
                    for (m, n), g in coverage.groupby(["model", "noise"], sort=False)) + ".", ""]
    if len(coverage):
        L += [f"Why {n_cov} seeds: with exactly calibrated 95 % intervals, one coverage estimate over 50 seeds falls "
              f"below 90 % with probability {100 * p_low50:.1f} % (binomial; standard deviation "
              f"{100 * np.sqrt(0.95 * 0.05 / 50):.1f} points), and this table holds {len(coverage)} of them: were they "
              f"independent, some entry would miss the 90-100 % band with probability "
              f"{100 * (1 - (1 - p_low50) ** len(coverage)):.0f} % (a1 and a2 move together, so somewhat less); "
              f"over {n_cov} seeds one estimate "
              f"misses with probability {100 * p_low:.2f} % (standard deviation "
              f"{100 * np.sqrt(0.95 * 0.05 / n_cov):.1f} points).", ""]
        low50 = coverage[coverage["coverage_first50"] < 0.9]
        if len(low50):
            L += ["Below 90 % over the first 50 seeds alone: " + "; ".join(
                f"{r['model']} {r['noise']:g} {r['parameter']} {100 * r['coverage_first50']:.0f} % (the ideal "
                f"estimator on the same draws: {100 * r['ideal_coverage_first50']:.0f} %)" for _, r in low50.iterrows()) +
                  " -- the noise draws, not the method.", ""]

    d, dfits = design
    p, b = d["predicted"], d["baseline"]
    real = dfits.groupby("parameter", sort=False).agg(mean_se=("std_error", "mean"), spread=("estimate", "std"),
                                                      mean=("estimate", "mean"), coverage=("covered", "mean"))
    L += ["## Experiment design", "",
          f"`workbench design-experiment servo --duration {d['duration']:g} --rate 25 --u-max 1 --noise 0.01 "
          f"--segments {d['segments']}` (Table 4 prior; {d['seconds']:.0f} s; solver {d['solver_status']}): "
          f"{d['levels']} levels held {d['duration'] / d['segments']:g} s each "
          "(`design_schedule.csv`, `design.json`).  D-optimal under the cap |corr| <= "
          f"{d['max_correlation']:g}.", "",
          "| parameter | predicted SE (design) | predicted SE (+/-0.5 V step pair, same length) | ratio | "
          f"realised mean SE ({len(dfits) // 3} seeds) | realised spread | realised / predicted SE | coverage |",
          "|---|---|---|---|---|---|---|---|"]
    for n in p["names"]:
        r, ps, bs = real.loc[n], p["std_error"][n], b["std_error"][n]
        L.append(f"| {n} | {ps:.4g} | {bs:.4g} | {bs / ps:.3g} | "
                 f"{r['mean_se']:.4g} | {r['spread']:.4g} | {r['mean_se'] / ps:.3f} | "
                 f"{100 * r['coverage']:.0f} % |")
    L += ["", f"Predicted max |corr|: design {p['max_abs_correlation']:.3f}, step pair "
              f"{b['max_abs_correlation']:.6f}.", ""]
    L += ["## Mis-detected frames: least squares against Huber", "",
          "3 % of the frames corrupted (servo: angle +/-1-3 rad; WMR: x, y +/-15-45 cm, theta +/-1-3 rad).", "",
          "| model | seed | loss | parameter | relative error (%) | relative SE (%) | outliers listed |",
          "|---|---|---|---|---|---|---|"]
    for _, r in huber.iterrows():
        if isinstance(r.get("error"), str):
            L.append(f"| {r['model']} | {r['seed']} | {r['loss']} | - | {r['error']} | - | - |")
            continue
        t = TRUTH[r["parameter"]]
        L.append(f"| {r['model']} | {r['seed']} | {r['loss']} | {r['parameter']} | {_pct((r['estimate'] - t) / abs(t))} "
                 f"| {100 * r['std_error'] / abs(t):.3g} | {'' if pd.isna(r['outliers_listed']) else int(r['outliers_listed'])} |")
    L += ["", "Raw numbers: `estimates.csv`, `summary.csv`, `design_fits.csv`, `huber.csv`.", ""]
    return "\n".join(L)


#: the record of the finished jobs in ``--out`` (``--resume`` continues it)
JOB_LOG = "jobs.jsonl"
#: what the study writes in ``--out`` (recorded in run.json: a later ``--force`` replaces only these)
FILES = ("report.md", "estimates.csv", "summary.csv", "coverage.csv", "design_fits.csv", "huber.csv",
         "design_schedule.csv", "design.json", "errors.png", JOB_LOG)
SERVO_DATA = Path(__file__).resolve().parents[1] / "data/identification/servo_multi.csv"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="a few seeds of each part (for tests)")
    ap.add_argument("--seeds", type=int, default=50, help="seeds per level for the three-method comparison")
    ap.add_argument("--coverage-seeds", type=int, default=200,
                    help="seeds per level for output error's interval coverage (the first --seeds are shared)")
    ap.add_argument("--out", default=None,
                    help="report folder (default a new runs/study-chapter_4-<timestamp>/; the committed report: "
                         "--out reports/chapter_4 --force)")
    ap.add_argument("--force", action="store_true", help="replace --out if it exists (a folder of files a study wrote)")
    ap.add_argument("--resume", action="store_true",
                    help=f"continue --out, a run of this study that stopped: the jobs in its {JOB_LOG} are not rerun")
    add_sweep_arguments(ap)
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)
    if args.resume and (args.force or args.out is None):
        raise InputError("--resume", "continues the --out DIR of an earlier run: give --out, and not --force")
    with contextlib.ExitStack() as stack:
        # the executor first: a bad --workers or an unreachable --scheduler fails before --out is touched
        pool = stack.enter_context(sweep_executor(parse_workers(args.workers), args.scheduler))
        folder = stack.enter_context(OutputFolder(args.out, force=args.force, keep=args.resume,
                                                  default=("runs", "study-chapter_4"), require_record=False,
                                                  hint="pass --resume to continue it or --force to replace it"))
        return _main(args, folder, pool)


def _jobs(args, cases):
    """The study's two sweeps: first the independent jobs (the literal method on the committed
    data, the design, the ideal estimator of each level, the Huber files), then those that need
    their results (the fits of the generated files, those of the designed experiment)."""
    text = SERVO_DATA.read_text()
    first = [Job(thesis_job, (text, m), f"thesis a1 {m}", f"servo_multi.csv by {m}") for m in METHODS]
    first.append(Job(design_job, (args.design_duration, args.design_segments),
                     f"design servo {args.design_duration!r} s {args.design_segments} segments", "the design"))
    first += [Job(ideal_job, (m, lv, n), f"ideal {m} {n!r} level {lv}", f"ideal estimator {m} noise={n:g}")
              for lv, (m, n) in enumerate(cases)]
    first += [Job(huber_job, (m, 50_000 + i), f"huber {m} {50_000 + i}", f"Huber {m} seed {50_000 + i}")
              for m, k in (("servo", args.huber_seeds), ("wmr", args.huber_wmr_seeds)) for i in range(k)]

    def second(done):
        ideal = {lv: done[f"ideal {m} {n!r} level {lv}"] for lv, (m, n) in enumerate(cases)}
        design = done[first[len(METHODS)].key]
        jobs = [Job(run_case, (m, n, 1000 * lv + i, ms, ideal[lv]),
                    f"case {m} {n!r} {1000 * lv + i} {','.join(ms)}", f"{m} noise={n:g} seed={1000 * lv + i}")
                for lv, (m, n) in enumerate(cases) for i in range(args.coverage_seeds)
                for ms in [METHODS if i < args.seeds else ("output-error",)]]
        return jobs + [Job(design_fit_job, (design["schedule_csv"], 90_000 + i),
                           f"design fit {90_000 + i} of {first[len(METHODS)].key}", f"design seed {90_000 + i}")
                       for i in range(args.design_seeds)]
    return first, second


def _main(args, folder, pool) -> int:
    headless_backend()  # figures off-screen (unless MPLBACKEND says otherwise)
    if args.short:
        args.seeds, args.coverage_seeds, cases = 2, 3, [("servo", 0.01), ("wmr", 0.005)]
        args.design_duration, args.design_segments, args.design_seeds = 2.0, 10, 1
        args.huber_seeds, args.huber_wmr_seeds = 1, 0
    else:
        cases = [("servo", n) for n in (0.002, 0.01, 0.03)] + [("wmr", n) for n in (0.002, 0.01)]
        args.design_duration, args.design_segments, args.design_seeds = 15.0, 75, 20
        args.huber_seeds, args.huber_wmr_seeds = 5, 2
    args.coverage_seeds = max(args.coverage_seeds, args.seeds)
    t0 = time.perf_counter()
    out = folder.open_in_place(files=FILES)
    first, second = _jobs(args, cases)
    with JobLog(out / JOB_LOG, {"study": "chapter_4", "jobs": 1}) as jobs:
        with Progress(len(first), "chapter 4: design, ideal estimators, Huber", unit=" jobs",
                      enabled=not args.quiet) as bar:
            done = dict(zip((j.key for j in first), run_jobs(pool, first, bar, jobs)))
        log(f"design: {done[first[len(METHODS)].key]['seconds']:.0f} s, "
            f"{done[first[len(METHODS)].key]['solver_status']}")
        fits = second(done)
        with Progress(len(fits), "chapter 4: methods, coverage, designed experiment", unit=" fits",
                      enabled=not args.quiet) as bar:
            results = run_jobs(pool, fits, bar, jobs)
    thesis_a1 = {m: done[f"thesis a1 {m}"] for m in METHODS}
    d = done[first[len(METHODS)].key]
    huber = pd.DataFrame([row for j in first if j.fn is huber_job for row in done[j.key]])
    est = pd.DataFrame([row for j, r in zip(fits, results) if j.fn is run_case for row in r])
    dfits = pd.DataFrame([row for j, r in zip(fits, results) if j.fn is design_fit_job for row in r])
    summary = summarise(est[est["comparison"]])
    coverage = coverage_table(est)
    elapsed = time.perf_counter() - t0
    atomic_write_csv(out / "estimates.csv", est)
    atomic_write_csv(out / "summary.csv", summary)
    atomic_write_csv(out / "coverage.csv", coverage)
    atomic_write_csv(out / "design_fits.csv", dfits)
    atomic_write_csv(out / "huber.csv", huber)
    atomic_write_text(out / "design_schedule.csv", d["schedule_csv"])
    atomic_write_text(out / "design.json", json.dumps(d["json"], indent=2))
    figure(est[est["comparison"]], out / "errors.png")
    atomic_write_text(out / "report.md", markdown(summary, coverage, thesis_a1, (d, dfits), huber, args, elapsed))
    print(f"wrote {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except InputError as exc:  # e.g. --out exists without --force: one line, exit 2
        print(f"chapter_4.py: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:  # the finished jobs are in jobs.jsonl
        print("chapter_4.py: interrupted: rerun with --out DIR --resume to continue", file=sys.stderr)
        sys.exit(130)
