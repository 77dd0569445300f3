"""``workbench simulate``: run one energetic-swarm scenario and write its results."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from workbench.cli._common import add_force_argument, output_folder, progress

#: statuses of a run that reached t_final
_COMPLETED = ("completed", "completed_best_effort")


def add_arguments(p) -> None:
    p.add_argument("scenario", nargs="?", default="thesis-3.4", help="built-in name or TOML path (default thesis-3.4)")
    p.add_argument("--out", type=Path, help="output folder (default ./runs/<scenario>-<timestamp>/)")
    add_force_argument(p)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. T_des=40, dt=1e-3, agents.m=[...] (repeatable)")
    p.add_argument("--allocation", choices=["pinv", "saturated"], help="allocation (145) or (146)")
    p.add_argument("--u-max", type=float, help="symmetric input bound ±U of (146) (implies --allocation saturated)")
    p.add_argument("--u-max-transient", type=float, help="bound used for t < --t-transient (Fig. 14)")
    p.add_argument("--t-transient", type=float, help="end of the transient window [s] (default t_final/2)")
    p.add_argument("--jit", action="store_true",
                   help="compile the closed-loop step with the C compiler (cached on disk; once per machine)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    w = p.add_argument_group("WMR swarm (kind wmr-swarm: thesis-5.2, thesis-5.4)")
    w.add_argument("--plant", choices=["kinematic", "actuated"], help="the unicycle (165) or the actuated WMR (156)")
    w.add_argument("--low-level", choices=["dfl", "io"], help="dynamic feedback linearisation (168)-(178) or the point ahead (74)-(76)")
    w.add_argument("--servo-params", metavar="FILE", help="servo parameters (157): the JSON of `workbench identify --json` for a WMR")
    w.add_argument("--camera", metavar="RATE,NOISE", help="feed back the WMR state sampled at RATE Hz with NOISE m of noise")
    w.add_argument("--animate", action="store_true", help="also write animation.gif (members and WMRs)")


def _overrides(args) -> dict:
    from workbench.config.scenario import parse_set_options
    from workbench.errors import InputError

    ov = parse_set_options(args.overrides)
    if args.allocation == "pinv":
        for flag, value in (("--u-max", args.u_max), ("--u-max-transient", args.u_max_transient),
                            ("--t-transient", args.t_transient)):
            if value is not None:
                raise InputError(flag, "the pseudo-inverse (145) applies no bound: --allocation pinv contradicts it "
                                       "(use --allocation saturated)")
    if args.t_transient is not None and args.u_max_transient is None:
        raise InputError("--t-transient", "has no effect without --u-max-transient")
    if args.allocation:
        ov["allocation.method"] = args.allocation
    if args.u_max is not None:
        ov["allocation.u_max"] = args.u_max
        ov.setdefault("allocation.method", "saturated")
    if args.u_max_transient is not None:
        ov["allocation.u_max_transient"] = args.u_max_transient
        ov.setdefault("allocation.method", "saturated")
    if args.t_transient is not None:
        ov["allocation.t_transient"] = args.t_transient
    return ov


def _refuse_shape_contradiction(args, raw: dict) -> None:
    """``--u-max U`` is the symmetric box ±U; a scenario whose [allocation] gives a per-input box
    (``u_min``, or ``u_max`` as an array) says otherwise: refuse rather than pick one."""
    from workbench.config.scenario import apply_overrides, parse_set_options
    from workbench.errors import InputError

    if args.u_max is None:
        return
    raw = apply_overrides(raw, parse_set_options(args.overrides))  # the file with its --set edits
    alloc = raw.get("allocation") if isinstance(raw, dict) else None
    if not isinstance(alloc, dict):
        return
    if "u_min" in alloc or isinstance(alloc.get("u_max"), list):
        raise InputError("--u-max", "the scenario's [allocation] gives a per-input box (u_min / an array u_max); "
                                    "the symmetric --u-max contradicts it: edit it with --set allocation.u_max=... "
                                    "(and allocation.u_min=...), or drop --u-max")


def _status(result) -> str:
    return str(getattr(result.status, "value", result.status))


def run(args) -> int:
    from workbench.config.scenario import load_scenario
    from workbench.config.settings import Compile
    from workbench.errors import InputError
    from workbench.simulation import ClosedLoop

    overrides = _overrides(args)
    from workbench.config.scenario import DEFAULT_KIND, read_scenario, scenario_kind

    raw, _ = read_scenario(args.scenario)
    if scenario_kind(raw) != DEFAULT_KIND:
        return _run_kind(args, scenario_kind(raw))
    _wmr_overrides(args, refuse=True)
    _refuse_shape_contradiction(args, raw)
    if "allocation.u_max_transient" in overrides and "allocation.t_transient" not in overrides:
        base = load_scenario(args.scenario, {k: v for k, v in overrides.items() if k != "allocation.u_max_transient"})
        overrides["allocation.t_transient"] = base.simulation.steady_state_start
    scenario = load_scenario(args.scenario, overrides)
    ignored = scenario.allocation.unapplied_bound
    if ignored is not None:
        raise InputError(f"allocation.{ignored}", "the pseudo-inverse (145) applies no bound: allocation.method = "
                                                  "pinv contradicts it (use saturated (146), or drop the bound)")
    with output_folder(args, args.out, default=("runs", scenario.name)) as out:
        loop = ClosedLoop(scenario, compile=Compile.JIT if args.jit else None)
        with progress(args, scenario.simulation.t_final, f"simulate {scenario.name}", unit="s") as bar:
            result = loop.run(bar)
        with out.staged() as stage:
            result.write(stage, scenario)
            if not args.no_plots:
                from workbench.plots.swarm import all_figures

                alloc = scenario.allocation
                bound = alloc.bound_at if (math.isfinite(alloc.u_max) or alloc.u_max_transient is not None) \
                    and not alloc.shaped else None  # a per-input box has no one ±bound line
                all_figures(result, stage, bound=bound)
        summary = json.loads((out.path / "summary.json").read_text(encoding="utf-8"))
    summary["out"] = str(out.path)
    print(json.dumps(summary, indent=2))
    status = _status(result)
    steps = summary.get("best_effort_steps") or 0
    if status == "completed_best_effort" or (status == "completed" and steps):
        print(f"workbench simulate: warning: {steps} of {scenario.simulation.n_steps} steps were best effort: the "
              "bound made (146) infeasible there and the virtual inputs were not met (see residual in swarm.csv)",
              file=sys.stderr)
    if status not in _COMPLETED:
        print(f"workbench simulate: run {status}: {result.message}; results up to then are in {out.path}",
              file=sys.stderr)
        return 130 if status == "interrupted" else 1
    return 0


def _run_kind(args, kind: str) -> int:
    """``simulate`` for a model kind other than the energetic swarm (see :mod:`workbench.systems`),
    with the same output-folder rules, progress and provenance."""
    import tomli_w

    from workbench.config.scenario import parse_set_options, read_scenario
    from workbench.config.settings import Compile
    from workbench.io import atomic_write_text
    from workbench.systems import kind_module

    module = kind_module(kind)
    raw, name = read_scenario(args.scenario, {**parse_set_options(args.overrides), **_wmr_overrides(args)})
    settings = module.load(raw, name)
    with output_folder(args, args.out, default=("runs", name)) as out:
        with progress(args, 1.0, f"simulate {name}", unit="s") as bar:  # the run sets the total
            result = module.simulate(settings, compile=Compile.JIT if args.jit else None, progress=bar)
        with out.staged() as stage:
            result.write(stage)
            atomic_write_text(stage / "scenario.toml", tomli_w.dumps(raw))
            animate = getattr(args, "animate", False)
            if not args.no_plots or animate:
                import importlib

                plots = importlib.import_module("workbench.plots." + module.__name__.rsplit(".", 1)[-1])
                if not args.no_plots:
                    plots.figures(result, stage)
                if animate:
                    plots.animate(result, stage)
    summary = result.summary()
    summary["out"] = str(out.path)
    print(json.dumps(summary, indent=2))
    return 0 if result.completed else 1


def _wmr_overrides(args, refuse: bool = False) -> dict:
    """The WMR options as scenario overrides (``refuse``: they were given for another kind)."""
    from workbench.errors import InputError

    ov = {}
    for flag, key in (("plant", "wmr.plant"), ("low_level", "lowlevel.controller"),
                      ("servo_params", "wmr.servo_params")):
        if getattr(args, flag, None) is not None:
            ov[key] = getattr(args, flag)
    if getattr(args, "camera", None) is not None:
        parts = args.camera.split(",")
        try:
            rate, noise = (float(x) for x in parts)
        except ValueError:
            raise InputError("--camera", f"expected RATE,NOISE (e.g. 25,0.005), got {args.camera!r}") from None
        if not (math.isfinite(rate) and rate > 0 and math.isfinite(noise) and noise >= 0):
            raise InputError("--camera", f"need RATE > 0 and NOISE >= 0, got {args.camera!r}")
        ov["camera.rate"], ov["camera.noise"] = rate, noise
    if refuse and (ov or getattr(args, "animate", False)):
        raise InputError("--plant/--low-level/--servo-params/--camera/--animate", "only for wmr-swarm scenarios")
    return ov
