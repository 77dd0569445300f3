"""``workbench feasibility``: the map u_sat_min(T, J) of Section 3.5 (Figs. 14-15) over a (T, J) grid.

Every flag is checked before anything runs (an InputError naming it, exit 2): numbers are read
strictly (:func:`workbench.feasibility.spec.number_text`: ``1_0``, ``inf`` refused), the limits of
:class:`~workbench.feasibility.settings.FeasibilitySettings` hold (tolerance below ``--u-upper``,
``--u-transient`` at most ``--u-upper``, a scan of at most ``MAX_SCAN_VALUES`` values a window),
the grid's size and work are estimated, and ``--set`` may not set what the map itself sets at each
point (the targets, the allocation method, a scalar bound).  Points out of reach, diverged or
failed are warnings (stderr, ``"warnings"`` in ``--json``, exit 3 under ``--strict``); a point
that failed still gives exit 1.
"""

from __future__ import annotations

from pathlib import Path

from workbench.feasibility.settings import (DEFAULT_RESOLUTION, DEFAULT_SCAN_TOLERANCE, DEFAULT_SCENARIO, DEFAULT_SPEC,
                                           DEFAULT_TOLERANCE, DEFAULT_U_UPPER)

DEFAULT_OUT = Path("runs") / "feasibility"


def add_arguments(p) -> None:
    from workbench.cli._common import JIT_EPILOG

    p.epilog = ("Prints a table of the points and the fitted planes (150); --json prints the points and the fit "
                "as one document. Progress: one line per finished point, and inside a point the probes done / "
                "planned. " + JIT_EPILOG)
    p.add_argument("--grid", action="store_true",
                   help="accepted and ignored: the map over the (T, J) grid is what feasibility always computes")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help=f"built-in name (`workbench scenarios`) or TOML path (default {DEFAULT_SCENARIO}, ERRATA 8)")
    p.add_argument("--T", dest="T_spec", default=DEFAULT_SPEC, metavar="SPEC",
                   help=f"T_des values: start:stop:count or a comma list (default {DEFAULT_SPEC}, (147))")
    p.add_argument("--J", dest="J_spec", default=DEFAULT_SPEC, metavar="SPEC",
                   help=f"J_des values (default {DEFAULT_SPEC}, (148))")
    p.add_argument("--out", default=str(DEFAULT_OUT), help=f"output folder DIR (default {DEFAULT_OUT})")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", help="local worker processes (default: all cores)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://host:8786")
    p.add_argument("--resume", action="store_true",
                   help="continue DIR, a map a feasibility run wrote (its run.json and settings.json, same settings): "
                        "skip points already in feasibility.csv")
    p.add_argument("--force", action="store_true",
                   help="replace DIR if it holds only what a run wrote (anything else is named and kept)")
    p.add_argument("--u-upper", default=DEFAULT_U_UPPER,
                   help=f"largest bound searched; a point infeasible there is out of reach (default {DEFAULT_U_UPPER:g})")
    p.add_argument("--u-transient", metavar="U",
                   help="allowed bound before the steady-state window while it is searched (default --u-upper)")
    p.add_argument("--method", choices=("scan", "bisection"), default="scan",
                   help="scan: every U at --resolution, boundaries refined (default); bisection: today's map definition")
    p.add_argument("--resolution", default=None,
                   help=f"step of the scan of U (default {DEFAULT_RESOLUTION:g}; --method scan only)")
    p.add_argument("--tolerance", default=None,
                   help=f"scan: width to which each boundary is refined (default {DEFAULT_SCAN_TOLERANCE:g}); "
                        f"bisection: its tolerance (default {DEFAULT_TOLERANCE:g})")
    p.add_argument("--t-settle", default=0.0, metavar="T",
                   help="leave [0, T) out of the transient reading (it runs at the allowed bound there; default 0)")
    p.add_argument("--shape-lower", metavar="VALUES", default=None,
                   help="bounds at scan value U are U*lower <= u <= U*upper: lower as 1, M (per agent) or N "
                        "(per input) comma-separated values <= 0 (default -1: the symmetric ±U)")
    p.add_argument("--shape-upper", metavar="VALUES", default=None, help="upper, values >= 0 (default 1)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. simulation.t_final=10 (repeatable)")
    from workbench.cli._common import add_jit_arguments

    add_jit_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="skip the figures surface, contour (and surface_robust)")
    from workbench.cli._common import add_figure_arguments

    add_figure_arguments(p)
    from workbench.cli._common import add_json_argument, add_quiet_argument

    add_quiet_argument(p)
    add_json_argument(p, "points, fit, warnings")


def run(args) -> int:
    from workbench.config.scenario import load_scenario, parse_set_options
    from workbench.cli._common import compile_requested
    from workbench.errors import InputError
    from workbench.cli._common import output_folder
    from workbench.feasibility import FeasibilitySettings, parse_spec, run_grid
    from workbench.feasibility.grid import RESUME_HINT, check_grid_size
    from workbench.feasibility.settings import BoundShape, Method

    from workbench.feasibility.settings import DEFAULT_RESOLUTION
    from workbench.executors import parse_workers

    from workbench.cli._common import figure_options

    figures = figure_options(args, off="with --no-plots" if args.no_plots else None)
    T_values = parse_spec(args.T_spec, "--T", "T")
    J_values = parse_spec(args.J_spec, "--J", "J")
    workers = parse_workers(args.workers)
    if args.resume and args.force:
        raise InputError("--resume", "give either --resume or --force, not both")
    method = Method(args.method)
    if args.resolution is not None and method is Method.BISECTION:
        raise InputError("--resolution", "applies to --method scan only (a bisection has no resolution)")
    overrides = parse_set_options(args.overrides)
    _check_overrides(overrides)
    scenario = load_scenario(args.scenario, overrides)
    shape = BoundShape(_values(args.shape_lower, "--shape-lower"), _values(args.shape_upper, "--shape-upper"))
    shape.arrays(scenario.dimension * scenario.M, scenario.dimension)  # checked before anything runs
    settings = FeasibilitySettings.from_scenario(
        scenario, u_upper=_number(args.u_upper, "--u-upper"), tolerance=_number(args.tolerance, "--tolerance"),
        transient_bound=_number(args.u_transient, "--u-transient"),
        compile=compile_requested(args) or scenario.simulation.compile, method=method,
        resolution=DEFAULT_RESOLUTION if args.resolution is None else _number(args.resolution, "--resolution"),
        t_settle=_number(args.t_settle, "--t-settle"), shape=shape)
    check_grid_size(T_values, J_values, settings)
    with output_folder(args, args.out, keep=args.resume, hint=RESUME_HINT) as out:
        grid = run_grid(settings, T_values, J_values, out, workers=workers, scheduler=args.scheduler,
                        resume=args.resume, force=args.force, progress=not args.quiet)
        if not args.no_plots:
            from workbench.plots.feasibility import write_map_figures

            write_map_figures(grid.results, grid.fit, grid.out, formats=figures.formats, dpi=figures.dpi)
    from workbench.cli._common import finish

    if args.json:
        _print_json(grid)
    else:
        _print_summary(grid)
    return finish(args, grid.warnings, 1 if grid.failed else 0)


#: ``--set`` keys the map sets itself at every point (T_des, J_des from --T/--J; the saturated
#: allocation (146) whose bound it scans): giving them is a contradiction
_SET_BY_THE_MAP = {
    "targets.T_des": "set at each point by --T",
    "targets.J_des": "set at each point by --J",
    "allocation.u_max_transient": "the map scans the bound: use --u-transient",
    "allocation.t_transient": "the map's transient window is the scenario's steady_state_start: use --t-settle",
}


def _check_overrides(overrides: dict) -> None:
    """Refuse a ``--set`` that the map would silently replace (the key named)."""
    from workbench.errors import InputError

    for key, why in _SET_BY_THE_MAP.items():
        if key in overrides:
            raise InputError(key, f"{why}; --set {key} would be ignored")
    method = overrides.get("allocation.method")
    if method is not None and method != "saturated":
        raise InputError("allocation.method", f"the map runs the saturated allocation (146) at every point and scans "
                                              f"its bound; {method!r} would be ignored (with pinv every point saturates)")
    u_max = overrides.get("allocation.u_max")
    if u_max is not None and not isinstance(u_max, list):
        raise InputError("allocation.u_max", "the map scans the bound (--u-upper, --resolution); a scalar u_max would "
                                             "be ignored (a per-input list gives the box's shape)")


def _number(text, key):
    """A flag's number read strictly (None: not given; a number: its default)."""
    from workbench.feasibility.spec import number_text

    if text is None or isinstance(text, (int, float)):
        return text
    return number_text(text, key)


def _values(text, key):
    """A comma list of numbers (None: not given)."""
    from workbench.feasibility.spec import number_text

    if text is None:
        return None
    return tuple(number_text(x, key) for x in text.split(","))


def _print_json(grid) -> None:
    import dataclasses
    import json

    rows = [{k: v for k, v in dataclasses.asdict(r).items() if k not in ("scan", "scan_transient")} for r in grid.results]
    for row, r in zip(rows, grid.results):  # the enums as their values
        row["status"], row["method"] = r.status.value, r.method.value
    from workbench.run_warnings import warnings_document

    doc = {"out": str(grid.out), "points": rows, "fit": grid.fit,
           "computed": len(grid.computed), "taken_from_file": len(grid.skipped),
           "failed": [{"T_des": T, "J_des": J, "message": msg} for T, J, msg in grid.failed],
           "warnings": warnings_document(grid.warnings)}
    print(json.dumps(doc, indent=2))


def _fmt(v) -> str:
    return "" if v is None else f"{v:.3f}"


def _print_summary(grid) -> None:
    print(f"{'T_des':>8} {'J_des':>8} {'u_sat_min':>10} {'robust':>10} {'intervals':>9} {'tr_min':>10} {'tr_robust':>10} "
          f"{'u_lp_ss':>10} {'u_pinv_ss':>10}  status")
    for r in grid.results:
        print(f"{r.T_des:8.3g} {r.J_des:8.3g} {_fmt(r.u_sat_min):>10} {_fmt(r.u_sat_robust):>10} "
              f"{'' if r.n_intervals is None else r.n_intervals:>9} {_fmt(r.u_sat_min_transient):>10} "
              f"{_fmt(r.u_sat_robust_transient):>10} {_fmt(r.u_lp_steady_max):>10} {_fmt(r.u_pinv_steady_max):>10}  {r.status.value}")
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
