"""The ``--report DIR`` writer: figures, the parameter table and the JSON result.

Files written (atomically, through :func:`workbench.io.staged_directory`):

* ``report.md`` -- parameter table (pooled fit, per-experiment average, equation error),
  goodness of fit, correlation matrix and warnings, links to the figures;
* ``parameters.csv`` and ``result.json``;
* ``fit_<experiment>.png`` -- measured against simulated outputs (Figs. 22-44 style);
* ``residuals.png``, ``autocorrelation.png`` -- residuals and their autocorrelation;
* ``transfer_function.png`` -- step response of ``a1/(s + a2)`` per motor (python-control);
* ``validation_<experiment>.png`` with ``--validate``;

each figure once per format of ``formats`` (``--format``: PNG by default, also PDF, SVG).

Plotting is imported lazily, so importing this module does not load matplotlib.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

from workbench.io import OutputFolder, atomic_write_csv, atomic_write_json, atomic_write_text, staged_directory


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", name).strip("_") or "experiment"


def _g(x) -> str:
    return "-" if x is None else f"{x:.6g}"


def parameter_frame(doc: dict) -> pd.DataFrame:
    rows = []
    for n, p in doc["parameters"].items():
        rows.append({"parameter": n, "value": p["value"], "std_error": p["std_error"], "ci95_low": p["ci95"][0],
                     "ci95_high": p["ci95"][1],
                     "per_experiment_average": (doc["averaged"].get(n) or {}).get("value"),
                     "equation_error": (doc.get("equation_error") or {}).get(n)})
    return pd.DataFrame(rows)


def write_report(result, data, out_dir, geometry=None, validation_data=None, *, formats=("png",),
                 dpi: float | None = None) -> Path:
    """Write the report folder for ``result`` fitted on ``data``; returns its path.

    ``out_dir`` is an :class:`~workbench.io.OutputFolder` opened before the fit (the CLI's
    ``--report``: checked and locked before computing) or a path, replaced like a study's report.
    ``formats``, ``dpi``: of the figures (:func:`workbench.plots.save_figure`; default PNG at its
    default resolution); report.md shows the PNG (else the SVG, else links the PDF).
    """
    from workbench.identification.options import Model
    from workbench.identification.validation import predictions
    from workbench.plots import identification as plots
    from workbench.plots import DEFAULT_DPI, check_formats, save_figure

    formats = check_formats(formats)
    shown = next(f for f in ("png", "svg", "pdf") if f in formats)
    save_options = {"formats": formats, "dpi": DEFAULT_DPI if dpi is None else dpi}

    doc = result.to_dict()
    if isinstance(out_dir, OutputFolder):
        staging, out_dir = out_dir.staged(), out_dir.path
    else:
        out_dir = Path(out_dir)
        staging = staged_directory(out_dir)
    with staging as stage:
        yh = predictions(result, data, geometry)
        figs = []
        for e in data.experiments:
            name = f"fit_{_safe(e.name)}.png"
            save_figure(plots.fit_figure(e, yh[e.name], data.output_names,
                                         f"{result.model.value} {result.method.value}: experiment {e.name}"), stage / name,
                        **save_options)
            figs.append(name)
        save_figure(plots.residual_figure(data.experiments, yh, data.output_names), stage / "residuals.png",
                    **save_options)
        save_figure(plots.autocorrelation_figure(data.experiments, yh, data.output_names),
                    stage / "autocorrelation.png", **save_options)
        v = result.values()
        motors = ({"servo": (v["a1"], v["a2"])} if result.model is Model.SERVO
                  else {"right": (v["a1_R"], v["a2_R"]), "left": (v["a1_L"], v["a2_L"])})
        save_figure(plots.transfer_function_figure(motors), stage / "transfer_function.png", **save_options)
        val_figs = []
        if validation_data is not None:
            yv = predictions(result, validation_data, geometry, fit_nuisance=True)
            for e in validation_data.experiments:
                name = f"validation_{_safe(e.name)}.png"
                save_figure(plots.fit_figure(e, yv[e.name], validation_data.output_names,
                                             f"validation (held out): experiment {e.name}"), stage / name,
                            **save_options)
                val_figs.append(name)
        frame = parameter_frame(doc)
        atomic_write_csv(stage / "parameters.csv", frame)
        atomic_write_json(stage / "result.json", doc)
        atomic_write_text(stage / "report.md", _markdown(doc, motors, figs, val_figs, frame, shown))
    return out_dir


def _markdown(doc, motors, figs, val_figs, frame, shown: str = "png") -> str:
    """report.md; the figures as ``shown`` files (``png``, ``svg``: images; ``pdf``: links)."""

    def figure(name: str, alt: str | None = None) -> str:
        name = name[: -len(".png")] + "." + shown
        alt = alt or name
        return f"[{alt}]({name})" if shown == "pdf" else f"![{alt}]({name})"

    L = [f"# {doc['model']} identification ({doc['method']})", "",
         f"Data: `{doc['data']['source']}`, experiments {', '.join(doc['data']['experiments'])}, "
         f"{doc['data']['samples']} samples, median sample time {doc['data']['sample_time_median']:.4g} s.", ""]
    for w in doc["data"]["warnings"]:
        L.append(f"- data warning: {w}")
    for name, g in (doc["data"].get("gaps") or {}).items():
        L.append(f"- dropped frames in {name}: {g['missing_frames']} in {g['count']} gap(s), longest {g['longest']:.4g} s")
    if doc.get("robust"):
        r = doc["robust"]
        L += ["", f"Loss huber:{r['delta']:g}: {r['downweighted_frames']} of {r['frames']} frames down-weighted; "
              f"{len(r['outliers'])} residual(s) beyond {r['outlier_threshold_sigma']:g} robust standard deviations "
              "(likely mis-detections):", "", "| experiment | t (s) | channel | residual |", "|---|---|---|---|"]
        L += [f"| {o['experiment']} | {o['t']:.4g} | {o['channel']} | {o['residual']:+.4g} |" for o in r["outliers"]]
        L.append("")
    L += ["## Parameters", "",
          "Pooled fit over all experiments; the per-experiment average is the thesis's way (Tables 2-4, 8-9).", "",
          "| parameter | value | std error | 95 % interval | per-experiment average | equation-error start |",
          "|---|---|---|---|---|---|"]
    for _, r in frame.iterrows():
        L.append(f"| {r['parameter']} | {_g(r['value'])} | {_g(r['std_error'])} | [{_g(r['ci95_low'])}, "
                 f"{_g(r['ci95_high'])}] | {_g(r['per_experiment_average'])} | {_g(r['equation_error'])} |")
    L += ["", "Linear part of (157) as a transfer function (python-control): "
          + "; ".join(f"{k}: G(s) = {a1:.5g}/(s + {a2:.5g}), gain {a1 / a2:.4g} rad/s/V, time constant "
                      f"{1 / a2:.4g} s" for k, (a1, a2) in motors.items() if a2 != 0), "",
          figure("transfer_function.png", "step response"), "", "## Fit", "",
          f"NRMSE {doc['fit']['nrmse']:.4g}, residual RMS {doc['fit']['residual_rms']:.4g}.", "",
          "| experiment | samples | NRMSE | residual RMS |", "|---|---|---|---|"]
    for n, e in doc["fit"]["per_experiment"].items():
        L.append(f"| {n} | {e['n']} | {e['nrmse']:.4g} | {e['residual_rms']:.4g} |")
    if doc.get("validation"):
        v = doc["validation"]
        L += ["", f"Validation on held-out `{v['source']}`: NRMSE {v['nrmse']:.4g}, residual RMS "
              f"{v['residual_rms']:.4g}."]
    L += ["", "## Identifiability", "", f"Condition number {doc['identifiability']['condition_number']:.4g}.", "",
          "| | " + " | ".join(doc["identifiability"]["names"]) + " |",
          "|---" * (len(doc["identifiability"]["names"]) + 1) + "|"]
    for n, row in zip(doc["identifiability"]["names"], doc["identifiability"]["correlation"]):
        L.append(f"| {n} | " + " | ".join(f"{c:+.4f}" for c in row) + " |")
    L += [""] + [f"- **warning**: {w}" for w in doc["identifiability"]["warnings"]]
    L += ["", "## Figures", ""] + [figure(f) for f in figs + ["residuals.png", "autocorrelation.png"] + val_figs]
    L += ["", "Settings: `" + json.dumps(doc["settings"]) + "`", ""]
    return "\n".join(L)
