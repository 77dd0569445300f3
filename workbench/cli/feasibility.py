"""``workbench feasibility --grid``: the map u_sat_min(T, J) of Section 3.5 (Figs. 14-15)."""

from __future__ import annotations

from pathlib import Path

from workbench.feasibility.settings import (DEFAULT_RESOLUTION, DEFAULT_SCAN_TOLERANCE, DEFAULT_SCENARIO, DEFAULT_SPEC,
                                           DEFAULT_TOLERANCE, DEFAULT_U_UPPER)

DEFAULT_OUT = Path("runs") / "feasibility"


def add_arguments(p) -> None:
    p.add_argument("--grid", action="store_true", help="compute the map over a (T, J) grid (the only mode)")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help=f"built-in name or TOML path (default {DEFAULT_SCENARIO}, ERRATA 8)")
    p.add_argument("--T", dest="T_spec", default=DEFAULT_SPEC, metavar="SPEC",
                   help=f"T_des values: start:stop:count or a comma list (default {DEFAULT_SPEC}, (147))")
    p.add_argument("--J", dest="J_spec", default=DEFAULT_SPEC, metavar="SPEC",
                   help=f"J_des values (default {DEFAULT_SPEC}, (148))")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder DIR (default {DEFAULT_OUT})")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://host:8786")
    p.add_argument("--resume", action="store_true", help="continue DIR: skip points already in feasibility.csv")
    p.add_argument("--force", action="store_true", help="replace the results in DIR")
    p.add_argument("--u-upper", type=float, default=DEFAULT_U_UPPER,
                   help=f"largest bound searched; a point infeasible there is out of reach (default {DEFAULT_U_UPPER:g})")
    p.add_argument("--u-transient", type=float, metavar="U",
                   help="allowed bound before the steady-state window while it is searched (default --u-upper)")
    p.add_argument("--method", choices=("scan", "bisection"), default="scan",
                   help="scan: every U at --resolution, boundaries refined (default); bisection: today's map definition")
    p.add_argument("--resolution", type=float, default=DEFAULT_RESOLUTION,
                   help=f"step of the scan of U (default {DEFAULT_RESOLUTION:g})")
    p.add_argument("--tolerance", type=float, default=None,
                   help=f"scan: width to which each boundary is refined (default {DEFAULT_SCAN_TOLERANCE:g}); "
                        f"bisection: its tolerance (default {DEFAULT_TOLERANCE:g})")
    p.add_argument("--t-settle", type=float, default=0.0, metavar="T",
                   help="leave [0, T) out of the transient reading (it runs at the allowed bound there; default 0)")
    p.add_argument("--shape-lower", metavar="VALUES", default=None,
                   help="bounds at scan value U are U*lower <= u <= U*upper: lower as 1, M (per agent) or N "
                        "(per input) comma-separated values <= 0 (default -1: the symmetric ±U)")
    p.add_argument("--shape-upper", metavar="VALUES", default=None, help="upper, values >= 0 (default 1)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. simulation.t_final=10 (repeatable)")
    p.add_argument("--jit", action="store_true",
                   help="compile the closed-loop step with the C compiler (cached on disk; once per machine)")
    p.add_argument("--no-plots", action="store_true", help="skip surface.png and contour.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON document (points, fit) instead of the table")


def run(args) -> int:
    from workbench.config.scenario import load_scenario, parse_set_options
    from workbench.config.settings import Compile
    from workbench.errors import InputError
    from workbench.cli._common import output_folder
    from workbench.feasibility import FeasibilitySettings, parse_spec, run_grid
    from workbench.feasibility.grid import RESUME_HINT, check_grid_size
    from workbench.feasibility.settings import BoundShape, Method

    if not args.grid:
        raise InputError("--grid", "required (the map over a grid is the only mode)")
    T_values = parse_spec(args.T_spec, "--T", "T")
    J_values = parse_spec(args.J_spec, "--J", "J")
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", f"must be >= 1, got {args.workers}")
    if args.resume and args.force:
        raise InputError("--resume", "give either --resume or --force, not both")
    scenario = load_scenario(args.scenario, parse_set_options(args.overrides))
    shape = BoundShape(_values(args.shape_lower, "--shape-lower"), _values(args.shape_upper, "--shape-upper"))
    shape.arrays(scenario.dimension * scenario.M, scenario.dimension)  # checked before anything runs
    settings = FeasibilitySettings.from_scenario(scenario, u_upper=args.u_upper, tolerance=args.tolerance,
                                                 transient_bound=args.u_transient,
                                                 compile=Compile.JIT if args.jit else scenario.simulation.compile,
                                                 method=Method(args.method), resolution=args.resolution,
                                                 t_settle=args.t_settle, shape=shape)
    check_grid_size(T_values, J_values, settings)
    with output_folder(args, args.out, keep=args.resume, hint=RESUME_HINT) as out:
        grid = run_grid(settings, T_values, J_values, out, workers=args.workers, scheduler=args.scheduler,
                        resume=args.resume, force=args.force, progress=not args.quiet)
        if not args.no_plots:
            from workbench.plots.feasibility import write_map_figures

            write_map_figures(grid.results, grid.fit, grid.out)
    if args.json:
        _print_json(grid)
    else:
        _print_summary(grid)
    return 1 if grid.failed else 0


def _values(text, key):
    """A comma list of numbers (None: not given)."""
    from workbench.errors import InputError

    if text is None:
        return None
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise InputError(key, f"expected comma-separated numbers, got {text!r}") from None
    if not all(v == v and abs(v) != float("inf") for v in vals):
        raise InputError(key, "values must be finite")
    return vals


def _print_json(grid) -> None:
    import dataclasses
    import json

    rows = [{k: v for k, v in dataclasses.asdict(r).items() if k not in ("scan", "scan_transient")} for r in grid.results]
    doc = {"out": str(grid.out), "points": rows, "fit": grid.fit,
           "computed": len(grid.computed), "taken_from_file": len(grid.skipped),
           "failed": [{"T_des": T, "J_des": J, "message": msg} for T, J, msg in grid.failed]}
    print(json.dumps(doc, indent=2))


def _fmt(v) -> str:
    return "" if v is None else f"{v:.3f}"


def _print_summary(grid) -> None:
    print(f"{'T_des':>8} {'J_des':>8} {'u_sat_min':>10} {'robust':>10} {'intervals':>9} {'tr_min':>10} {'tr_robust':>10} "
          f"{'u_lp_ss':>10} {'u_pinv_ss':>10}  status")
    for r in grid.results:
        print(f"{r.T_des:8.3g} {r.J_des:8.3g} {_fmt(r.u_sat_min):>10} {_fmt(r.u_sat_robust):>10} "
              f"{'' if r.n_intervals is None else r.n_intervals:>9} {_fmt(r.u_sat_min_transient):>10} "
              f"{_fmt(r.u_sat_robust_transient):>10} {_fmt(r.u_lp_steady_max):>10} {_fmt(r.u_pinv_steady_max):>10}  {r.status}")
    fit = grid.fit
    for name in ("tight", "least_squares", "thesis"):
        c = fit.get(name)
        if c:
            mv = c.get("max_violation")
            print(f"{name:>14}: c0={c['c0']:.3f} c1={c['c1']:.3f} c2={c['c2']:.3f} "
                  f"max_violation={'n/a' if mv is None else format(mv, '.3g')}")
    print(f"computed {len(grid.computed)}, taken from the file {len(grid.skipped)}, failed {len(grid.failed)}; "
          f"results in {grid.out}")
    for T, J, msg in grid.failed:
        print(f"FAILED T={T:g} J={J:g}: {msg}")
