"""Chapter 4 study: equation error (the thesis's method) against output error, on generated data.

For each noise level and each of at least 20 seeds, camera data (25 Hz) are generated with known
parameters (Table 4 servo, Table 9 WMR) for the multi-amplitude experiment sets ``servo-multi``
and ``wmr-multi`` (a +/-0.5 V pair alone cannot separate a1 from a3, ERRATA 11) and both methods
are fitted.  The report gives, per method, noise level and parameter, the bias and the spread
(standard deviation) of the relative error against the truth.

Usage::

    python studies/chapter_4.py            # full study (servo: 3 noise levels x 20 seeds; WMR: 2 x 20)
    python studies/chapter_4.py --short    # 3 seeds, one noise level (used by the tests)

Writes ``reports/chapter_4/report.md``, ``estimates.csv``, ``summary.csv`` and ``errors.png``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.identification import generate, identify, load_data, make_geometry
from workbench.identification.synthetic import true_parameters
from workbench.io import atomic_write_csv, atomic_write_text, staged_directory

GEOMETRY = dict(wheel_radius=0.033, axle_length=0.12)  # an assumed WMR (the thesis gives none, ERRATA 9)
WMR_NOISE_THETA_RATIO = 2.0  # theta noise (rad) per position noise (m)


def run_case(model, noise, seed, tmp: Path, geometry):
    kw = {"geometry": geometry, "noise_theta": WMR_NOISE_THETA_RATIO * noise} if model == "wmr" else {}
    frame = generate(model, [f"{model}-multi"], noise=noise, seed=seed, **kw)
    path = tmp / f"{model}_{noise:g}_{seed}.csv"
    atomic_write_csv(path, frame)
    data = load_data(path)
    rows = []
    for method in ("equation-error", "output-error"):
        t0 = time.perf_counter()
        res = identify(data, method=method, geometry=geometry, per_experiment=False)
        dt = time.perf_counter() - t0
        for name, p in res.parameters.items():
            rows.append({"model": model, "noise": noise, "seed": seed, "method": method, "parameter": name,
                         "estimate": p.value, "std_error": p.std_error, "seconds": dt,
                         "warnings": len(res.identifiability.warnings)})
    return rows


def summarise(est: pd.DataFrame) -> pd.DataFrame:
    truth = {**true_parameters("servo"), **true_parameters("wmr")}
    est = est.assign(truth=est["parameter"].map(truth))
    est = est.assign(rel_error=(est["estimate"] - est["truth"]) / est["truth"].abs())
    g = est.groupby(["model", "noise", "method", "parameter"], sort=False)["rel_error"]
    out = g.agg(bias="mean", spread="std", max_abs=lambda x: float(np.max(np.abs(x))), seeds="count").reset_index()
    return out


def figure(est: pd.DataFrame, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth = {**true_parameters("servo"), **true_parameters("wmr")}
    est = est.assign(rel=100 * (est["estimate"] - est["parameter"].map(truth)) / est["parameter"].map(truth).abs())
    models = list(dict.fromkeys(est["model"]))
    fig, axes = plt.subplots(len(models), 1, figsize=(10, 3.6 * len(models)), squeeze=False)
    for ax, model in zip(axes[:, 0], models):
        sub = est[est["model"] == model]
        labels, data = [], []
        for (noise, param, method), grp in sub.groupby(["noise", "parameter", "method"], sort=False):
            labels.append(f"{param}\n{'EE' if method == 'equation-error' else 'OE'} {noise:g}")
            data.append(grp["rel"].to_numpy())
        ax.boxplot(data)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=6)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylabel("relative error (%)")
        ax.set_title(f"{model}: equation error (EE) vs output error (OE), per noise level")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(summary: pd.DataFrame, args, elapsed: float) -> str:
    L = ["# Chapter 4 study: equation error vs output error", "",
         "Generated 25 Hz camera data (`workbench.identification.generate`) with known parameters "
         "(Table 4 right motor for the servo, Table 9 for the WMR), experiment sets `servo-multi` "
         "(IC#1, IC#2, steps of +0.3 and -0.15 V) and `wmr-multi` (IC#4, IC#5, (0.3, 0.5) and (-0.2, 0.35) V), "
         f"15 s each.  WMR geometry assumed: R = {GEOMETRY['wheel_radius']} m, L = {GEOMETRY['axle_length']} m; "
         f"theta noise = {WMR_NOISE_THETA_RATIO:g} x position noise.  Noise: servo angle in rad, WMR x, y in m.", "",
         f"Command: `python studies/chapter_4.py{' --short' if args.short else ''}"
         f"{'' if args.short or args.seeds == 20 else f' --seeds {args.seeds}'}`.  "
         f"Seeds per case: {args.seeds} (seeds 0 to {args.seeds - 1}, numpy default_rng); run time {elapsed:.0f} s.  Bias = mean relative error, spread = its "
         "standard deviation over seeds, max = largest |relative error|.", ""]
    for model in dict.fromkeys(summary["model"]):
        L += [f"## {model}", "", "| noise | method | parameter | bias (%) | spread (%) | max abs (%) | seeds |",
              "|---|---|---|---|---|---|---|"]
        for _, r in summary[summary["model"] == model].iterrows():
            L.append(f"| {r['noise']:g} | {r['method']} | {r['parameter']} | {100 * r['bias']:+.3f} | "
                     f"{100 * r['spread']:.3f} | {100 * r['max_abs']:.3f} | {r['seeds']} |")
        L.append("")
    med = summary.assign(ab=summary["bias"].abs()).groupby(["model", "method"])["ab"].median()
    L += ["![relative errors](errors.png)", "", "Median |bias| over noise levels and parameters:", ""]
    for (model, method), v in med.items():
        L.append(f"- {model}, {method}: {100 * v:.3g} %")
    L += ["", "Equation error differentiates the camera data (twice for the servo angle and the WMR): the central "
          "differences smear each transient and amplify the noise, which is what the table measures.  Output "
          "error simulates the model on the sample grid instead.  Raw estimates are in `estimates.csv`, this "
          "table in `summary.csv`.", ""]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", action="store_true", help="3 seeds, one noise level (for tests)")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--out", default="reports/chapter_4")
    args = ap.parse_args(argv)
    if args.short:
        args.seeds = 3
        cases = [("servo", 0.01), ("wmr", 0.005)]
    else:
        cases = [("servo", n) for n in (0.002, 0.01, 0.03)] + [("wmr", n) for n in (0.002, 0.01)]
    geometry = make_geometry(**GEOMETRY)
    rows, total, k, t0 = [], len(cases) * args.seeds, 0, time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for model, noise in cases:
            for seed in range(args.seeds):
                k += 1
                rows += run_case(model, noise, seed, Path(tmp), geometry)
                print(f"[{k}/{total}] {model} noise={noise:g} seed={seed}  ({time.perf_counter() - t0:.1f} s)",
                      file=sys.stderr, flush=True)
    est = pd.DataFrame(rows)
    summary = summarise(est)
    elapsed = time.perf_counter() - t0
    with staged_directory(Path(args.out)) as stage:
        atomic_write_csv(stage / "estimates.csv", est)
        atomic_write_csv(stage / "summary.csv", summary)
        figure(est, stage / "errors.png")
        atomic_write_text(stage / "report.md", markdown(summary, args, elapsed))
    print(f"wrote {args.out}/report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
