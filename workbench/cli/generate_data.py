"""``workbench generate-data servo|wmr``: synthetic camera data for the Chapter 4 experiments."""

from __future__ import annotations

import argparse

from workbench.cli._common import add_json_argument, add_quiet_argument, finish
from workbench.cli.identify import add_geometry_arguments, geometry_from

#: flags that describe a WMR (refused on a servo) and a servo (refused on a WMR)
WMR_ONLY = ("--wheel-radius", "--wheel-radius-right", "--wheel-radius-left", "--axle-length", "--geometry",
            "--noise-theta")
SERVO_ONLY = ("--motor", "--output")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from workbench.identification import Model

    parser.add_argument("model", choices=[m.value for m in Model])
    parser.add_argument("--experiment", nargs="+", metavar="NAME",
                        help="IC1 IC2 IC3 (servo), IC4 IC5 IC6 (wmr), presets servo-multi / wmr-multi, "
                             "step:A[,A_L], sine:A[,A_L]")
    parser.add_argument("--schedule", metavar="FILE",
                        help="replay an input schedule CSV (t,U or t,U_R,U_L, zero-order held; e.g. from "
                             "design-experiment --out) instead of --experiment")
    parser.add_argument("--noise", type=float, default=0.01, metavar="SIGMA",
                        help="camera noise std: rad (angle), rad/s (omega) or m (x, y) (default 0.01)")
    parser.add_argument("--noise-theta", type=float, metavar="SIGMA", help="WMR theta noise std, rad (default --noise)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="random seed, 0 ... 2**64-1 (default 0)")
    parser.add_argument("--out", required=True, metavar="FILE", help="CSV to write (atomically; checked first)")
    parser.add_argument("--force", action="store_true", help="replace --out if it exists")
    add_quiet_argument(parser)
    add_json_argument(parser, "the file written, its rows and experiments, the true parameters")
    parser.add_argument("--rate", type=float, default=25.0, metavar="HZ", help="camera rate (default 25 Hz)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="length of each experiment (s, default 15; a schedule has its own)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a true parameter")
    parser.add_argument("--motor", choices=("right", "left"), help="servo: Table 4 column (default right)")
    parser.add_argument("--output", choices=("angle", "omega"), help="servo measurement (default angle)")
    parser.add_argument("--wrap", action="store_true", help="wrap angles to (-pi, pi] like a camera")
    add_geometry_arguments(parser)


def run(args) -> int:
    from workbench.identification import Model, generate
    from workbench.identification.simulate import SPECS
    from workbench.identification.specs import parse_assignments
    from workbench.identification.synthetic import check_seed, plan_work, true_parameters
    from workbench.io import atomic_write_csv, check_output_file

    from workbench.errors import InputError
    from workbench.identification.experiments import load_schedule

    model = Model(args.model)
    if args.schedule is None and not args.experiment:
        raise InputError("--experiment", "give --experiment NAME [NAME ...] or --schedule FILE")
    if args.schedule is not None and args.experiment:
        raise InputError("--schedule", "replays its own inputs; it contradicts --experiment")
    if args.schedule is not None and args.duration is not None:
        raise InputError("--duration", "a schedule has its own length (its last row); drop --duration")
    not_here = SERVO_ONLY if model is Model.WMR else WMR_ONLY
    for flag in not_here:
        if getattr(args, flag.lstrip("-").replace("-", "_")) is not None:
            other = Model.SERVO.value if model is Model.WMR else "WMR"
            raise InputError(flag, f"applies to a {other} only, not to a {model.value}")
    motor = args.motor or "right"
    output = args.output or "angle"
    check_seed(args.seed)
    overrides = parse_assignments("--set", args.set, SPECS[model].param_names)
    true_parameters(model, overrides, motor)  # the physical limits of (157), before anything else
    geometry = geometry_from(args)
    check_output_file(args.out, force=args.force)
    exps = [load_schedule(args.schedule, model)] if args.schedule else args.experiment
    duration = 15.0 if args.duration is None else args.duration
    from workbench.identification.experiments import expand
    from workbench.progress import Progress

    expanded = list(expand(exps, model))
    n_exps = len(expanded)
    plan_work(expanded, args.rate, duration)  # the work estimated before anything is allocated
    with Progress(total=n_exps, label="generate-data", unit=" experiments", enabled=not args.quiet) as bar:
        frame = generate(model, exps, overrides, args.noise, args.seed, args.rate, duration,
                         geometry, output, args.noise_theta, args.wrap, motor,
                         progress=lambda done, total, note: bar.update_to(done, note=note))
        bar.update_to(n_exps)
    atomic_write_csv(args.out, frame)
    truth = true_parameters(model, overrides, motor)
    exps = list(dict.fromkeys(frame["experiment"]))
    if args.json:
        import json

        print(json.dumps({"out": str(args.out), "model": model.value, "rows": len(frame), "experiments": exps,
                          "truth": truth, "noise": args.noise, "seed": args.seed, "rate": args.rate}, indent=2))
    else:
        print(f"wrote {args.out}: {len(frame)} rows, experiments {', '.join(exps)}; truth "
              + ", ".join(f"{k}={v:g}" for k, v in truth.items()))
    return finish(args, ())
