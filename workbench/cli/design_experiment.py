"""``workbench design-experiment servo|wmr``: a D-optimal input schedule (identification, Ch. 4)."""

from __future__ import annotations

import argparse
import json

from workbench.cli.identify import add_geometry_arguments, geometry_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", choices=("servo", "wmr"))
    parser.add_argument("--duration", type=float, default=15.0, metavar="S", help="experiment length (default 15 s)")
    parser.add_argument("--rate", type=float, default=25.0, metavar="HZ", help="camera rate (default 25 Hz)")
    parser.add_argument("--u-max", type=float, default=1.0, metavar="U", help="amplitude limit |U| (default 1 V)")
    parser.add_argument("--noise", type=float, default=0.01, metavar="SIGMA",
                        help="camera noise std: rad (servo angle) or m (WMR x, y) (default 0.01)")
    parser.add_argument("--noise-theta", type=float, metavar="SIGMA", help="WMR theta noise std, rad (default --noise)")
    parser.add_argument("--prior", metavar="FILE|a1,a2,a3",
                        help="prior parameters: a result.json / identify --json file, or values in the model's "
                             "order (default Table 4 right motor / Table 9)")
    parser.add_argument("--segments", type=int, default=None, metavar="K", help="number of held levels")
    parser.add_argument("--max-correlation", type=float, default=0.85, metavar="R",
                        help="cap on every predicted |correlation| (default 0.85)")
    parser.add_argument("--max-iter", type=int, default=150, metavar="N", help="IPOPT iteration limit per start (default 150)")
    parser.add_argument("--out", metavar="FILE", help="write the schedule CSV (t,U or t,U_R,U_L; zero-order held)")
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    add_geometry_arguments(parser)


def format_table(result) -> str:
    p, b = result.predicted, result.baseline
    lines = [f"D-optimal {result.options.model} schedule: {len(result.schedule.levels)} levels over "
             f"{result.options.duration:g} s at {result.options.rate:g} Hz, |U| <= {result.options.u_max:g}, noise "
             f"{result.options.noise:g} (solver: {result.solver_status})", "",
             f"{'parameter':<10}{'prior':>12}{'SE design':>12}{'SE step pair':>14}{'ratio':>8}"]
    for n, v in zip(p.names, p.values):
        ratio = b.std_error[n] / p.std_error[n] if p.std_error[n] > 0 else float("inf")
        lines.append(f"{n:<10}{v:>12.6g}{p.std_error[n]:>12.4g}{b.std_error[n]:>14.4g}{ratio:>8.3g}")
    for label, pred in (("design", p), ("step pair", b)):
        lines += ["", f"predicted correlation, {label} (max |corr| {pred.max_abs_correlation:.4f}):",
                  " " * 10 + "".join(f"{n:>9}" for n in pred.names)]
        for n, row in zip(pred.names, pred.correlation):
            lines.append(f"{n:<10}" + "".join(f"{c:>9.4f}" for c in row))
    lines += ["", "schedule (t, U...):"] + ["  " + ", ".join(f"{x:.4g}" for x in r) for r in result.schedule.rows()]
    return "\n".join(lines)


def run(args) -> int:
    from workbench.identification.design import DesignOptions, design_experiment, parse_prior, write_schedule

    geometry = geometry_from(args)
    prior = parse_prior(args.prior, args.model)
    kw = {} if args.segments is None else {"segments": args.segments}
    opts = DesignOptions(args.model, args.duration, args.rate, args.u_max, args.noise, args.noise_theta, prior,
                         geometry=geometry, max_correlation=args.max_correlation, max_iter=args.max_iter, **kw)
    if args.out:
        from workbench.io import atomic_write_text  # noqa: F401 (fail early on a bad path below)
    result = design_experiment(opts)
    if args.out:
        write_schedule(result.schedule, args.out)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2, allow_nan=False))
    else:
        print(format_table(result))
        if args.out:
            print(f"\nschedule written to {args.out}")
    return 0
