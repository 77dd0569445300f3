"""``workbench design-experiment servo|wmr``: a D-optimal input schedule (identification, Ch. 4)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from workbench.cli.identify import add_geometry_arguments, flags_for_fields, geometry_from

#: DesignOptions field -> the flag that sets it (errors from the library name the field)
FLAGS = {"duration": "--duration", "rate": "--rate", "u_max": "--u-max", "noise": "--noise",
         "noise_theta": "--noise-theta", "prior": "--prior", "segments": "--segments",
         "max_correlation": "--max-correlation", "starts": "--starts", "max_iter": "--max-iter"}
#: flags that describe a WMR (refused on a servo)
WMR_ONLY = ("--wheel-radius", "--wheel-radius-right", "--wheel-radius-left", "--axle-length", "--geometry",
            "--noise-theta")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from workbench.identification import Model
    from workbench.identification.design import DesignOptions

    d = DesignOptions()
    parser.add_argument("model", choices=[m.value for m in Model])
    parser.add_argument("--duration", type=float, metavar="S", help=f"experiment length (default {d.duration:g} s)")
    parser.add_argument("--rate", type=float, metavar="HZ", help=f"camera rate (default {d.rate:g} Hz)")
    parser.add_argument("--u-max", type=float, metavar="U", help=f"amplitude limit |U| (default {d.u_max:g} V)")
    parser.add_argument("--noise", type=float, metavar="SIGMA",
                        help=f"camera noise std: rad (servo angle) or m (WMR x, y) (default {d.noise:g})")
    parser.add_argument("--noise-theta", type=float, metavar="SIGMA", help="WMR theta noise std, rad (default --noise)")
    parser.add_argument("--prior", metavar="FILE|a1,a2,a3",
                        help="prior parameters: a result.json / identify --json file, or values in the model's "
                             "order (default Table 4 right motor / Table 9)")
    parser.add_argument("--segments", type=int, default=None, metavar="K",
                        help=f"number of held levels (default {d.segments})")
    parser.add_argument("--max-correlation", type=float, metavar="R",
                        help=f"cap on every predicted |correlation| (default {d.max_correlation:g})")
    parser.add_argument("--starts", type=int, metavar="N",
                        help=f"IPOPT starts tried until one converges (default {d.starts})")
    parser.add_argument("--max-iter", type=int, metavar="N", help=f"IPOPT iteration limit per start (default {d.max_iter})")
    parser.add_argument("--out", metavar="FILE", help="write the schedule CSV (t,U or t,U_R,U_L; zero-order held); "
                                                      "checked before computing")
    parser.add_argument("--force", action="store_true", help="replace --out if it is an existing regular file")
    from workbench.cli._common import add_json_argument, add_quiet_argument

    add_json_argument(parser, "options, schedule, predicted standard errors and correlations, solver starts")
    add_quiet_argument(parser)
    add_geometry_arguments(parser)


def options_from(args):
    """The :class:`~workbench.identification.design.DesignOptions` of the command line (flags not
    given keep the library's defaults); errors name the flag."""
    from workbench.errors import InputError
    from workbench.identification import Model
    from workbench.identification.design import DesignOptions, parse_prior

    model = Model(args.model)
    if model is Model.SERVO:
        for flag in WMR_ONLY:
            if getattr(args, flag.lstrip("-").replace("-", "_")) is not None:
                raise InputError(flag, "applies to a WMR only, not to a servo")
    kw = {f: getattr(args, f) for f in FLAGS if f != "prior" and getattr(args, f) is not None}
    geometry = geometry_from(args)
    if model is Model.WMR and geometry is None:
        raise InputError("--wheel-radius", "a WMR design needs --wheel-radius (or --wheel-radius-right and "
                                           "--wheel-radius-left) and --axle-length, or --geometry FILE")
    with flags_for_fields(FLAGS):
        prior = parse_prior(args.prior, model)
        return DesignOptions(model, prior=prior, geometry=geometry, **kw)


def _missing_parents(path: str) -> list:
    """The ancestors of ``path`` that do not exist yet (deepest first): removed again, if still
    empty, when the run ends without writing (nothing is left behind)."""
    out, anc = [], Path(path).parent
    while not os.path.lexists(anc) and anc != anc.parent:
        out.append(anc)
        anc = anc.parent
    return out


def _remove_empty(folders) -> None:
    for d in folders:
        try:
            d.rmdir()
        except OSError:
            break


def _cell(x, spec: str, width: int) -> str:
    """``x`` formatted by ``spec``, right-aligned in ``width``; a value that does not fit is given in
    fewer significant digits (``.3g``, then ``.2g``) -- columns never run together (a single space
    separates them in any case)."""
    for s in (spec, ".3g", ".2g"):
        text = format(x, s)
        if len(text) <= width:
            break
    return f"{text:>{width}}"


def format_table(result) -> str:
    p, b = result.predicted, result.baseline
    lines = [f"D-optimal {result.options.model.value} schedule: {len(result.schedule.levels)} levels over "
             f"{result.options.duration:g} s at {result.options.rate:g} Hz, |U| <= {result.options.u_max:g}, noise "
             f"{result.options.noise:g}",
             f"solver: {result.status.value} (IPOPT {result.solver_status} after "
             f"{result.starts[result.chosen].iterations} iterations, start {result.starts[result.chosen].start + 1} "
             f"of {len(result.starts)} tried)",
             f"criterion log det (relative parameters): design {p.log_det:.6g}, step pair {b.log_det:.6g}", "",
             f"{'parameter':<10} {'prior':>12} {'SE design':>12} {'SE step pair':>12} {'SE ratio':>10}"]
    for n, v in zip(p.names, p.values):
        ratio = b.std_error[n] / p.std_error[n] if p.std_error[n] > 0 else float("inf")
        lines.append(f"{n:<10} {_cell(v, '.6g', 12)} {_cell(p.std_error[n], '.4g', 12)} "
                     f"{_cell(b.std_error[n], '.4g', 12)} {_cell(ratio, '.3g', 10)}")
    for label, pred in (("design", p), ("step pair", b)):
        lines += ["", f"predicted correlation, {label} (max |corr| {pred.max_abs_correlation:.4f}):",
                  " " * 10 + "".join(f" {n:>8}" for n in pred.names)]
        for n, row in zip(pred.names, pred.correlation):
            lines.append(f"{n:<10}" + "".join(f" {_cell(c, '.4f', 8)}" for c in row))
    lines += ["", "schedule (t, U...):"] + ["  " + ", ".join(f"{x:.4g}" for x in r) for r in result.schedule.rows()]
    return "\n".join(lines)


def run(args) -> int:
    """Check every option and the output location, design, then print and write (see
    ``docs/cli.md``, ``design-experiment``): exit 0, 2 (bad input, nothing written), 3 (a warning
    under ``--strict``), 130 (SIGINT/SIGTERM: nothing written)."""
    from workbench.cli._common import finish
    from workbench.errors import InputError
    from workbench.identification.design import design_experiment, write_schedule
    from workbench.io import check_output_file

    opts = options_from(args)
    if args.force and args.out is None:
        raise InputError("--force", "replaces the --out file; there is no --out")
    target, created = None, []
    if args.out is not None:
        created = _missing_parents(args.out) if args.out else []
        target = check_output_file(args.out, force=args.force, key="--out")
    from workbench.progress import Progress

    try:
        with Progress(total=opts.starts, label="design-experiment", unit=" starts", enabled=not args.quiet) as bar:
            result = design_experiment(opts, progress=lambda done, total, note: bar.update_to(done, note=note))
        if target is not None:
            write_schedule(result.schedule, target)
    except BaseException:
        _remove_empty(created)
        raise
    if args.json:
        print(json.dumps(result.to_dict(), indent=2, allow_nan=False))
    else:
        print(format_table(result))
        if args.out:
            print(f"\nschedule written to {args.out}")
    return finish(args, result.warnings)
