"""``workbench identify DATA.csv``: servo (157) or WMR (156) identification (thesis Ch. 4)."""

from __future__ import annotations

import argparse
import contextlib
import json

import numpy as np

from workbench.cli._common import add_figure_arguments, add_force_argument, figure_options, finish, output_folder

#: IdentifyOptions field -> the flag that sets it (errors from the library name the field)
FLAGS = {"method": "--method", "shooting": "--shooting", "interval": "--interval", "substeps": "--substeps",
         "loss": "--loss", "eps": "--epsilon", "fix": "--fix", "bounds": "--bounds", "initial": "--initial"}


@contextlib.contextmanager
def flags_for_fields(flags: dict):
    """An :class:`~workbench.errors.InputError` raised in the block naming an options field
    (``u_max``, or ``fix a1``: a field and a parameter) re-raised naming its flag (``--u-max``,
    ``--fix a1``); the message is kept."""
    from workbench.errors import InputError

    try:
        yield
    except InputError as exc:
        field, sep, rest = str(exc.key).partition(" ")
        if field not in flags:
            raise
        raise InputError(flags[field] + sep + rest, exc.message) from None


def add_geometry_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("WMR geometry (always required for a WMR; never assumed)")
    g.add_argument("--wheel-radius", type=float, metavar="R", help="both wheel radii (m)")
    g.add_argument("--wheel-radius-right", type=float, metavar="R", help="right wheel radius R_R (m)")
    g.add_argument("--wheel-radius-left", type=float, metavar="R", help="left wheel radius R_L (m)")
    g.add_argument("--axle-length", type=float, metavar="L", help="axle length l (m)")
    g.add_argument("--geometry", metavar="FILE.toml", help="TOML with wheel_radius[_right|_left], axle_length")


def geometry_from(args):
    from workbench.identification import make_geometry

    if all(getattr(args, k) is None for k in ("wheel_radius", "wheel_radius_right", "wheel_radius_left",
                                              "axle_length", "geometry")):
        return None
    return make_geometry(args.wheel_radius, args.wheel_radius_right, args.wheel_radius_left, args.axle_length,
                         args.geometry)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from workbench.cli._common import JIT_EPILOG
    from workbench.identification import Model

    parser.epilog = ("Prints the parameter table, the fit and the identifiability; --json prints the result "
                     "document. Output error compiles its sensitivity functions on long records. " + JIT_EPILOG)
    parser.add_argument("data", metavar="DATA.csv", help="servo (t,U,angle|omega) or WMR (t,U_R,U_L,x,y,theta) CSV")
    parser.add_argument("--model", choices=[m.value for m in Model], help="default: detected from the columns")
    parser.add_argument("--output", choices=("angle", "omega"), help="servo measurement to fit (default: angle if present)")
    parser.add_argument("--method", default="output-error", choices=("output-error", "equation-error", "thesis"),
                        help="output-error (default); thesis: the literal (159)-(161); equation-error: its "
                             "ZOH-consistent improvement")
    parser.add_argument("--shooting", default="single", choices=("single", "multiple"))
    parser.add_argument("--interval", type=float, metavar="S",
                        help="multiple-shooting node spacing (s, default 1; only with --shooting multiple)")
    parser.add_argument("--loss", default="least-squares", metavar="LOSS",
                        help="least-squares (default) or huber[:DELTA] (DELTA in robust std devs, default 1.345)")
    parser.add_argument("--epsilon", type=float, default=1e-3, metavar="EPS",
                        help="sgn(w) -> tanh(w/EPS) in the output-error model, rad/s; reached by continuation "
                             "from 0.05 (default 1e-3)")
    parser.add_argument("--substeps", type=int, metavar="N", help="RK4 substeps per sample (default: automatic)")
    parser.add_argument("--fix", action="append", metavar="NAME=VALUE", help="hold a parameter fixed, e.g. a3=0")
    parser.add_argument("--bounds", action="append", metavar="NAME=LO:HI", help="bound a parameter, e.g. a2=0:100")
    parser.add_argument("--initial", action="append", metavar="NAME=VALUE", help="initial value (output error)")
    parser.add_argument("--validate", metavar="OTHER.csv", help="held-out data: simulate the fit and report NRMSE")
    parser.add_argument("--report", "--out", dest="report", metavar="DIR",
                        help="write plots and tables to DIR (checked before fitting; --out is the same option)")
    parser.add_argument("--compare", metavar="FIGURE",
                        help="write the compare figure (measured against simulated, fit %% per experiment; with "
                             "--validate the held-out data too) to FIGURE (one file per --format, default PNG; checked "
                             "before fitting, replaced only with --force) and print the fit %% = "
                             "100 (1 - |y - yhat|/|y - mean y|)")
    add_force_argument(parser)
    add_figure_arguments(parser)
    parser.add_argument("--no-per-experiment", action="store_true", help="skip the per-experiment fits")
    parser.add_argument("--json", action="store_true", help="print one JSON document instead of the table")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_geometry_arguments(parser)


def _fmt(x, width=12):
    return f"{x:>{width}.6g}" if x is not None and np.isfinite(x) else f"{'-':>{width}}"


def _g(x, spec: str = ".4g") -> str:
    """``x`` formatted by ``spec``, or ``-`` for a value the result does not have (None, NaN, inf:
    the JSON document carries those as null)."""
    return format(x, spec) if isinstance(x, (int, float)) and np.isfinite(x) else "-"


def format_table(res: dict) -> str:
    """The human-readable summary printed without ``--json``."""
    lines = []
    d = res["data"]
    shooting = f" ({res['settings']['shooting']} shooting)" if res["settings"].get("shooting") else ""
    lines.append(f"{res['model']} identification, {res['method']}{shooting}: {len(d['experiments'])} experiment(s), "
                 f"{d['samples']} samples, median sample time {_g(d['sample_time_median'])} s")
    ee = res.get("equation_error") or {}
    if res.get("robust"):
        r = res["robust"]
        lines.append(f"loss huber:{r['delta']:g}: {r['downweighted_frames']} of {r['frames']} frames down-weighted, "
                     f"{len(r['outliers'])} outlier residual(s) beyond {r['outlier_threshold_sigma']:g} robust std devs")
        for o in r["outliers"][:10]:
            lines.append(f"  outlier: experiment {o['experiment']} t={_g(o['t'])} s {o['channel']} residual "
                         f"{_g(o['residual'], '+.4g')}")
    for name, g in d.get("gaps", {}).items():
        lines.append(f"dropped frames in {name}: {g['missing_frames']} in {g['count']} gap(s), longest {_g(g['longest'])} s")
    head = f"{'parameter':<10}{'value':>12}{'std error':>12}{'ci95 low':>12}{'ci95 high':>12}"
    head += f"{'avg per-exp':>12}" if res["averaged"] else ""
    head += f"{'EE start':>12}" if ee else ""
    lines += ["", head]
    for name, p in res["parameters"].items():
        row = f"{name:<10}{_fmt(p['value'])}{_fmt(p['std_error'])}{_fmt(p['ci95'][0])}{_fmt(p['ci95'][1])}"
        if res["averaged"]:
            row += _fmt(res["averaged"][name]["value"])
        if ee:
            row += _fmt(ee[name])
        lines.append(row)
    f = res["fit"]
    lines += ["", f"fit: NRMSE {_g(f['nrmse'])}, residual RMS {_g(f['residual_rms'])}"]
    for name, e in f["per_experiment"].items():
        lines.append(f"  {name:<12} n={e['n']:<5} NRMSE {_g(e['nrmse'])}  residual RMS {_g(e['residual_rms'])}")
    if res.get("validation"):
        v = res["validation"]
        lines.append(f"validation on {v['source']}: NRMSE {_g(v['nrmse'])}, residual RMS {_g(v['residual_rms'])}")
    idf = res["identifiability"]
    lines += ["", f"condition number {_g(idf['condition_number'])}; correlation:"]
    lines.append(" " * 10 + "".join(f"{n:>9}" for n in idf["names"]))
    for n, row in zip(idf["names"], idf["correlation"]):
        lines.append(f"{n:<10}" + "".join(f"{_g(c, '.4f'):>9}" for c in row))
    if idf["warnings"]:
        lines += ["", "warnings:"] + [f"  - {w}" for w in idf["warnings"]]
    return "\n".join(lines)


def run(args) -> int:
    from workbench.identification import IdentifyOptions, Loss, Model, identify, load_data, validate
    from workbench.identification.api import check_interval, check_size
    from workbench.identification.simulate import SPECS
    from workbench.identification.specs import parse_assignments, parse_bounds

    figures = figure_options(args, off=None if args.report is not None or args.compare is not None
                             else "without --report or --compare")
    with flags_for_fields(FLAGS):
        options = IdentifyOptions(method=args.method, shooting=args.shooting, interval=args.interval,
                                  loss=Loss.parse(args.loss), eps=args.epsilon, substeps=args.substeps,
                                  fix=parse_assignments("--fix", args.fix), bounds=parse_bounds(args.bounds),
                                  initial=parse_assignments("--initial", args.initial),
                                  per_experiment=not args.no_per_experiment)
    geometry = geometry_from(args)
    data = load_data(args.data, None if args.model is None else Model(args.model), args.output)
    names = SPECS[data.model].param_names
    from workbench.errors import InputError

    if data.model is Model.WMR and geometry is None:
        raise InputError("geometry", "a WMR file needs --wheel-radius (or --wheel-radius-right/--wheel-radius-left)"
                         " and --axle-length, or --geometry FILE.toml")
    if data.model is Model.SERVO and geometry is not None:
        flag = next(f for f in ("--wheel-radius", "--wheel-radius-right", "--wheel-radius-left", "--axle-length",
                                "--geometry") if getattr(args, f[2:].replace("-", "_")) is not None)
        raise InputError(flag, f"describes a WMR; {args.data} holds servo data")
    if data.model is Model.WMR and args.output is not None:
        raise InputError("--output", f"chooses a servo measurement; {args.data} holds WMR data (x, y, theta)")
    held_out = load_data(args.validate, data.model) if args.validate else None
    from dataclasses import replace

    options = replace(options, geometry=geometry)
    check_size(data)
    with flags_for_fields(FLAGS):
        options.parameter_setup(names)
        check_interval(data, options, float(np.median(np.concatenate([np.diff(e.t) for e in data.experiments]))))
    report = output_folder(args, args.report, key="--report") if args.report is not None else None  # checked before fitting
    compare_paths = compare_targets(args) if args.compare is not None else None
    from workbench.progress import Progress

    n_fits = 1 + (len(data.experiments) if options.per_experiment and len(data.experiments) > 1 else 0)
    from workbench.cli._common import jit_notices

    with Progress(total=n_fits, label="identify", unit=" fits", enabled=not args.quiet) as bar, jit_notices(args):
        result = identify(data, options, progress=lambda done, total, note: bar.update_to(done, note=note))
    if held_out is not None:
        from workbench.run_warnings import RunWarning, WarningCode

        held = tuple(RunWarning(WarningCode.DATA_QUALITY, f"--validate {args.validate}: {w}") for w in held_out.warnings)
        result = replace(result, validation=validate(result, held_out, geometry), warnings=result.warnings + held)
    if args.report:
        from workbench.reports.identification import write_report

        write_report(result, data, report, geometry=geometry, validation_data=held_out, formats=figures.formats,
                     dpi=figures.dpi)
        report.close()
    comparisons = write_compare(args, result, data, held_out, geometry, compare_paths) if compare_paths else None
    doc = result.to_dict()
    if comparisons is not None:
        doc["compare"] = {k: c.to_dict() for k, c in comparisons.items()}
    if args.json:
        print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        print(format_table(doc))
        if comparisons is not None:
            print("\n" + format_compare(comparisons))
            print(f"compare figure written to {', '.join(map(str, compare_paths))}")
        if args.report:
            print(f"\nreport written to {args.report}")
    return finish(args, result.warnings)


def compare_targets(args) -> list:
    """The files ``--compare FIGURE`` will write (one per ``--format``, named as
    :func:`workbench.plots.save_figure` names them), each checked now, before fitting
    (:func:`workbench.io.check_output_file`: an existing file only with --force)."""
    from pathlib import Path

    from workbench.cli._common import figure_options
    from workbench.io import check_location, check_output_file
    from workbench.plots import FORMATS

    path = check_location(args.compare, "--compare", what="file")
    base = path.with_suffix("") if path.suffix.lower().lstrip(".") in FORMATS else path
    out = [base.with_name(f"{base.name}.{fmt}") for fmt in figure_options(args).formats]
    for target in out:
        check_output_file(target, force=args.force, key="--compare")
    return [Path(t) for t in out]


def write_compare(args, result, data, held_out, geometry, paths) -> dict:
    """``--compare``: :func:`workbench.identification.compare` on the fitted data (and the held-out
    data), drawn by :func:`workbench.plots.identification.plot_compare` and saved."""
    from workbench.cli._common import figure_options
    from workbench.identification import compare
    from workbench.plots import new_figure, save_figure
    from workbench.plots.identification import plot_compare

    comparisons = {"fitted": compare(result, data, geometry=geometry)}
    if held_out is not None:
        comparisons["validation"] = compare(result, held_out, geometry=geometry)
    ny = len(data.output_names)
    fig = new_figure((9.0, 2.4 * ny * len(comparisons) + 0.6))
    axes = fig.subplots(ny * len(comparisons), 1, squeeze=False)[:, 0]
    for k, c in enumerate(comparisons.values()):
        plot_compare(c, ax=list(axes[k * ny:(k + 1) * ny]))
    opts = figure_options(args)
    save_figure(fig, paths[0], formats=opts.formats, dpi=opts.dpi)
    return comparisons


def format_compare(comparisons: dict) -> str:
    """The fit % lines printed by ``--compare``."""
    lines = ["compare: fit % = 100 (1 - |y - yhat| / |y - mean(y)|) per output"]
    for label, c in comparisons.items():
        how = "initial angle/pose estimated" if c.initial_estimated else "fitted initial angle/pose"
        lines.append(f"{'fitted data' if label == 'fitted' else 'held-out data'} {c.source} ({how}):")
        for e in c.experiments:
            fits = ", ".join(f"{k} {_g(v, '.2f')} %" for k, v in e.fit_percent.items())
            lines.append(f"  {e.name:<12} n={e.n:<5} {fits}")
    return "\n".join(lines)
