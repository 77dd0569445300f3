"""``workbench simulate``: run one scenario (any kind) and write its results.

Option handling: each kind takes the options of :data:`workbench.systems.SIMULATE_OPTIONS` (any
other is an error naming it); an option and its ``--set`` twin (:data:`TWINS`) must agree; the
bounds ``--u-max``/``--u-max-transient`` are finite, > 0 and capped; an error about a key an
option set names the option.  See docs/cli.md, "Scenario keys and flags per kind".
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from workbench.cli._common import (JIT_EPILOG, add_animation_arguments, add_figure_arguments, add_force_argument,
                                   add_jit_arguments, add_json_argument, add_quiet_argument, animation_options,
                                   compile_requested, figure_options, finish, jit_notices, output_folder, progress)

def add_arguments(p) -> None:
    p.epilog = ("Prints a short summary (status, regulation errors, closest approach, where the files went); "
                "--json prints summary.json instead. " + JIT_EPILOG)
    p.add_argument("scenario", nargs="?", default="thesis-3.4",
                   help="built-in name (see `workbench scenarios`) or TOML path (default thesis-3.4)")
    p.add_argument("--out", help="output folder (default ./runs/<scenario>-<timestamp>/)")
    add_force_argument(p)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. T_des=40, dt=1e-3, agents.m=[...] (repeatable)")
    p.add_argument("--allocation", choices=["pinv", "saturated"], help="allocation (145) or (146)")
    p.add_argument("--u-max", type=float, help="symmetric input bound ±U of (146) (implies --allocation saturated)")
    p.add_argument("--u-max-transient", type=float, help="bound used for t < --t-transient (Fig. 14)")
    p.add_argument("--t-transient", type=float, help="end of the transient window [s] (default t_final/2)")
    add_jit_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    add_figure_arguments(p)
    add_quiet_argument(p)
    add_json_argument(p, "summary.json with the output folder")
    w = p.add_argument_group("WMR swarm (kind wmr-swarm: thesis-5.2, thesis-5.4)")
    w.add_argument("--plant", choices=["kinematic", "actuated"], help="the unicycle (165) or the actuated WMR (156)")
    w.add_argument("--low-level", choices=["dfl", "io"], help="dynamic feedback linearisation (168)-(178) or the point ahead (74)-(76)")
    w.add_argument("--servo-params", metavar="FILE", help="servo parameters (157): the JSON of `workbench identify --json` for a WMR")
    w.add_argument("--camera", metavar="RATE,NOISE", help="feed back the WMR state sampled at RATE Hz with NOISE m of noise")
    w.add_argument("--animate", action="store_true", help="also write animation.gif (members and WMRs)")
    add_animation_arguments(w)


#: each option of ``simulate`` that sets a scenario value, and the dotted keys it sets (its
#: ``--set`` twins): giving both with different values is a contradiction, refused
TWINS: dict[str, tuple[str, ...]] = {
    "--allocation": ("allocation.method",),
    "--u-max": ("allocation.u_max",),
    "--u-max-transient": ("allocation.u_max_transient",),
    "--t-transient": ("allocation.t_transient",),
    "--jit": ("simulation.compile",),
    "--no-jit": ("simulation.compile",),
    "--plant": ("wmr.plant",),
    "--low-level": ("lowlevel.controller",),
    "--servo-params": ("wmr.servo_params",),
    "--camera": ("camera.rate", "camera.noise"),
}
#: option -> attribute of the parsed arguments, for the options that apply to some kinds only
#: (see :data:`workbench.systems.SIMULATE_OPTIONS`)
KIND_OPTIONS: dict[str, str] = {
    "--allocation": "allocation", "--u-max": "u_max", "--u-max-transient": "u_max_transient",
    "--t-transient": "t_transient", "--plant": "plant", "--low-level": "low_level",
    "--servo-params": "servo_params", "--camera": "camera", "--animate": "animate",
}


def _given(args, option: str) -> bool:
    value = getattr(args, KIND_OPTIONS.get(option, option.lstrip("-").replace("-", "_")), None)
    return value is not None and value is not False


def _refuse_foreign_options(args, kind) -> None:
    """An option that does not apply to the scenario's kind is an error naming it (``--u-max`` on a
    Chapter 2 model, which has no allocation; ``--servo-params`` on the energetic swarm)."""
    from workbench.errors import InputError
    from workbench.systems import SIMULATE_OPTIONS, option_reason

    allowed = SIMULATE_OPTIONS.get(kind)
    if allowed is None:  # an unknown kind: kind_module names it
        return
    for option in KIND_OPTIONS:
        if _given(args, option) and option not in allowed:
            own = ", ".join(allowed) if allowed else \
                "none beyond --out, --force, --set, --jit, --no-jit, --no-plots, --quiet, --json"
            raise InputError(option, f"does not apply to a scenario of kind {kind.value!r}: {option_reason(kind, option)} "
                                     f"(its options: {own})")


def _bound_option(option: str, value: float) -> float:
    """``--u-max`` / ``--u-max-transient``: a finite bound > 0, at most MAX_INPUT_BOUND.  ``inf``
    is refused: the unbounded allocation is the pseudo-inverse (145), ``--allocation pinv``."""
    from workbench.config.limits import MAX_INPUT_BOUND
    from workbench.errors import InputError

    if math.isnan(value):
        raise InputError(option, "must be a number, got nan")
    if math.isinf(value):
        raise InputError(option, f"must be finite, got {value} (a bound of {value} is no bound: for an unbounded "
                                 "allocation use --allocation pinv (145))")
    if not value > 0:
        raise InputError(option, f"must be > 0 (the box of (146) is -U <= u <= U), got {value:g}")
    if value > MAX_INPUT_BOUND:
        raise InputError(option, f"{value:g} is above the cap {MAX_INPUT_BOUND:g} on input bounds (a bound that large "
                                 "never binds: use --allocation pinv (145))")
    return value


def _refuse_twins(option: str, values: dict, ov: dict) -> None:
    """``option`` sets ``values`` (dotted key -> value); a ``--set`` of one of them to something
    else is a contradiction."""
    from workbench.errors import InputError

    for key, value in values.items():
        if key in ov and not _same(ov[key], value):
            raise InputError(option, f"contradicts --set {key}={ov[key]!r} ({option} sets {key} = {value!r}): "
                                     "give one of them")


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    return a == b


def _overrides(args) -> dict:
    """``--set`` and the allocation options as dotted-key overrides (validated: bounds finite,
    > 0 and capped; an option and its ``--set`` twin never both, unless they agree)."""
    from workbench.config.scenario import parse_set_options
    from workbench.errors import InputError

    ov = parse_set_options(args.overrides)
    for option in ("--u-max", "--u-max-transient"):
        value = getattr(args, KIND_OPTIONS[option])
        if value is not None:
            _bound_option(option, value)
    if args.t_transient is not None and not (math.isfinite(args.t_transient) and args.t_transient >= 0):
        raise InputError("--t-transient", f"must be a finite time >= 0, got {args.t_transient:g}")
    if args.allocation == "pinv":
        for flag, value in (("--u-max", args.u_max), ("--u-max-transient", args.u_max_transient),
                            ("--t-transient", args.t_transient)):
            if value is not None:
                raise InputError(flag, "the pseudo-inverse (145) applies no bound: --allocation pinv contradicts it "
                                       "(use --allocation saturated)")
    if args.t_transient is not None and args.u_max_transient is None:
        raise InputError("--t-transient", "has no effect without --u-max-transient")
    flags = {}
    if args.allocation:
        flags["--allocation"] = {"allocation.method": args.allocation}
    if args.u_max is not None:
        flags["--u-max"] = {"allocation.u_max": args.u_max}
    if args.u_max_transient is not None:
        flags["--u-max-transient"] = {"allocation.u_max_transient": args.u_max_transient}
    if args.t_transient is not None:
        flags["--t-transient"] = {"allocation.t_transient": args.t_transient}
    if getattr(args, "jit", False):
        flags["--jit"] = {"simulation.compile": "jit"}
    if getattr(args, "no_jit", False):
        flags["--no-jit"] = {"simulation.compile": "none"}
    for option, values in flags.items():
        _refuse_twins(option, values, ov)
    implied = {}
    if (args.u_max is not None or args.u_max_transient is not None) and not args.allocation:
        implied = {"allocation.method": "saturated"}  # --u-max implies (146) unless --set says otherwise
    for option, values in flags.items():
        if option not in ("--jit", "--no-jit"):  # passed as compile= (compile_requested), not a value
            ov.update(values)
    return {**implied, **ov}


def _with_default_t_transient(args, overrides: dict) -> dict:
    """``u_max_transient`` without ``t_transient``: the window ends at the steady-state start
    (``steady_state_fraction · t_final``), as documented for ``--t-transient``."""
    from workbench.config.scenario import read_scenario, simulation_settings
    from workbench.config import validate as V

    if "allocation.u_max_transient" not in overrides or "allocation.t_transient" in overrides:
        return overrides
    raw, _ = read_scenario(args.scenario, {k: v for k, v in overrides.items() if k != "allocation.u_max_transient"})
    sim = simulation_settings(V.table(raw.get("simulation", {}), "simulation"))
    return {**overrides, "allocation.t_transient": sim.steady_state_start}


def _kind_overrides(args, kind) -> dict:
    """The overrides of a scenario of another kind than the energetic swarm: ``--set``, and for a
    wmr-swarm (an energetic swarm underneath) the allocation and WMR options."""
    from workbench.config.scenario import parse_set_options

    from workbench.config.settings import ModelKind

    _refuse_foreign_options(args, kind)
    if kind is not ModelKind.WMR_SWARM:
        return parse_set_options(args.overrides)
    ov = _overrides(args)
    wmr = _wmr_overrides(args)
    option_of = {"wmr.plant": "--plant", "lowlevel.controller": "--low-level", "wmr.servo_params": "--servo-params",
                 "camera.rate": "--camera", "camera.noise": "--camera"}
    for key, value in wmr.items():
        _refuse_twins(option_of[key], {key: value}, ov)
    return _with_default_t_transient(args, {**ov, **wmr})


class _OptionNames:
    """Context manager: an InputError about a key that an option set is re-raised naming the option
    (``--u-max: must be > 0`` rather than ``allocation.u_max: ...``)."""

    def __init__(self, args):
        self.names = {key: option for option, keys in TWINS.items() if _given(args, option) for key in keys}

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        from workbench.errors import InputError

        if isinstance(exc, InputError):
            option = self.names.get(exc.key) or self.names.get(str(exc.key).split("[")[0])
            if option is not None:
                raise InputError(option, exc.message) from None
        return False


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


def _refuse_unapplied_bound(scenario) -> None:
    """A bound beside the pseudo-inverse (145), which applies none, is a contradiction."""
    from workbench.errors import InputError

    ignored = scenario.allocation.unapplied_bound
    if ignored is not None:
        raise InputError(f"allocation.{ignored}", "the pseudo-inverse (145) applies no bound: allocation.method = "
                                                  "pinv contradicts it (use saturated (146), or drop the bound)")


def _load_kind(module, args, raw: dict, name: str):
    """``module.load`` with option names in its errors, and (wmr-swarm) the bound check of the
    swarm underneath."""
    with _OptionNames(args):
        settings = module.load(raw, name)
        swarm = getattr(settings, "swarm", None)
        if swarm is not None:
            _refuse_unapplied_bound(swarm)
    return settings


def run(args) -> int:
    from workbench.config.scenario import load_scenario
    from workbench.errors import InputError
    from workbench.systems.closed_loop import ClosedLoop

    from workbench.config.scenario import DEFAULT_KIND, read_scenario, scenario_kind

    figures = figure_options(args, off="with --no-plots" if args.no_plots else None)
    animation = animation_options(args, off=None if getattr(args, "animate", False) else "without --animate")
    raw, _ = read_scenario(args.scenario)
    kind = scenario_kind(raw)
    _refuse_foreign_options(args, kind)
    _refuse_shape_contradiction(args, raw)
    if kind is not DEFAULT_KIND:
        return _run_kind(args, kind, figures, animation)
    with _OptionNames(args):
        overrides = _with_default_t_transient(args, _overrides(args))
        scenario = load_scenario(args.scenario, overrides)
        _refuse_unapplied_bound(scenario)
    with output_folder(args, args.out, default=("runs", scenario.name)) as out, jit_notices(args):
        loop = ClosedLoop(scenario, compile=compile_requested(args))
        with progress(args, scenario.simulation.t_final, f"simulate {scenario.name}", unit="s") as bar:
            traj = loop.trajectory(bar)
        with args._stop.deferred(_WRITING):  # computed: a stop from here on waits until the run is written
            result = loop.result(traj)
            with out.staged() as stage:
                result.write(stage, scenario)
                if not args.no_plots:
                    from workbench.plots.swarm import all_figures

                    alloc = scenario.allocation
                    bound = alloc.bound_at if (math.isfinite(alloc.u_max) or alloc.u_max_transient is not None) \
                        and not alloc.shaped else None  # a per-input box has no one ±bound line
                    all_figures(result, stage, bound=bound, formats=figures.formats, dpi=figures.dpi)
            summary = json.loads((out.path / "summary.json").read_text(encoding="utf-8"))
    summary["out"] = str(out.path)
    _print(args, summary)
    return _stopped_after_writing(args, _finish(args, result, summary))


#: printed when a stop request comes while a computed run is written (it then waits)
_WRITING = "workbench simulate: stopping once the finished run is written (Ctrl-C again: stop now, keep nothing)"


def _stopped_after_writing(args, code: int) -> int:
    """130 if a stop request came while a computed run was being written (:class:`StopRequest.deferred
    <workbench.interrupts.StopRequest>`): it was written whole first, and the command says so."""
    if args._stop.requested and code != 130:
        import sys

        print(f"workbench {args.verb}: interrupted ({args._stop.name}) while writing the finished run; "
              "its results were written whole", file=sys.stderr)
        return 130
    return code


def _g(x, spec: str = ".3g") -> str:
    return format(x, spec) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else str(x)


def _closest(safety: dict, who: str) -> str:
    pair = safety.get("pair") or safety.get("agents") or []
    below = safety.get("n_pairs_below") or 0
    return (f"{who} {' and '.join(str(a) for a in pair)}, {_g(safety.get('min_distance'))} apart at t = "
            f"{_g(safety.get('t'))} s (safety threshold {_g(safety.get('threshold'))}; "
            f"{below} pair{'' if below == 1 else 's'} below it)")


#: files of a run folder named first in the summary (the rest are counted)
_MAIN_FILES = ("summary.json", "swarm.csv", "agents.csv", "wmr.csv", "scenario.toml")


def format_summary(summary: dict, kind: str | None = None) -> str:
    """The short summary ``simulate`` prints without ``--json`` (about ten lines): status,
    allocation, regulation errors of T (97) and J (101) and the centre in the steady window,
    closest approach, the WMR layer or the bounds of Ch. 2, warnings and where the files went."""
    kind = kind or summary.get("kind", "energetic-swarm")
    lines = [f"{summary.get('scenario')} ({kind}, M = {summary.get('M')}): {summary.get('status')}"
             + (f" ({summary['message']})" if summary.get("message") else "")
             + f"; t_final {_g(summary.get('t_final'))} s at dt {_g(summary.get('dt'))} s, "
               f"wall {_g(summary.get('wall_time_s'))} s"]
    alloc = summary.get("allocation")
    if isinstance(alloc, dict):
        text = f"allocation: {alloc.get('method')}"
        if str(alloc.get("u_max")) not in ("inf", "None"):
            text += f", |u| <= {_g(alloc.get('u_max'))}"
        if alloc.get("u_max_transient") is not None:
            text += f" (|u| <= {_g(alloc['u_max_transient'])} before t = {_g(alloc.get('t_transient'))} s)"
        text += f", solver {alloc.get('solver')}; best-effort steps {summary.get('best_effort_steps', 0)}"
        lines.append(text)
    ss = summary.get("steady_state")
    if isinstance(ss, dict):
        pct = lambda v: f"{_g(100 * v)} %" if isinstance(v, (int, float)) else str(v)  # noqa: E731
        lines.append(f"steady window t >= {_g(ss.get('t_start'))} s: T (97) off its target {_g(summary.get('T_des'))} "
                     f"by {pct(ss.get('T_rms_rel_error'))} RMS, J (101) off {_g(summary.get('J_des'))} by "
                     f"{pct(ss.get('J_rms_rel_error'))} RMS, centre {_g(ss.get('centre_rms_error'))} RMS off its path; "
                     f"max |u| {_g(ss.get('u_inf_max'))}")
    if isinstance(summary.get("bounds"), dict):
        nums = [(k, v) for k, v in summary["bounds"].items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
        lines.append("bounds (Ch. 2) against the measured: " + ", ".join(f"{k} {_g(v)}" for k, v in nums))
    if isinstance(summary.get("safety"), dict):
        who = "agents" if kind in ("aggregation", "foraging", "formation") else "members"
        lines.append("closest approach: " + _closest(summary["safety"], who))
    wmr = summary.get("wmr")
    if isinstance(wmr, dict):
        rms = [v for v in wmr.get("rms_error") or [] if isinstance(v, (int, float))]
        text = (f"WMRs ({wmr.get('plant')}, low level {wmr.get('low_level')}, T_swarm {_g(wmr.get('T_swarm'))}): "
                f"tracking error RMS up to {_g(max(rms)) if rms else '-'} m")
        if isinstance(wmr.get("safety"), dict):
            text += "; closest robots: " + _closest(wmr["safety"], "WMRs")
        lines.append(text)
    n_warn = len(summary.get("warnings") or [])
    lines.append(f"{n_warn} warning{'' if n_warn == 1 else 's'}" + (" (on stderr)" if n_warn else ""))
    out = summary.get("out")
    if out:
        folder = Path(out)
        names = sorted(p.name for p in folder.iterdir() if p.name != "run.json") if folder.is_dir() else []
        first = [n for n in _MAIN_FILES if n in names]
        rest = len(names) - len(first)
        lines.append(f"results in {folder}: {', '.join(first)}" + (f" and {rest} more" if rest > 0 else "")
                     + " (--json prints summary.json)")
    return "\n".join(lines)


def _print(args, summary: dict, kind: str | None = None) -> None:
    """The summary document with ``--json``, else :func:`format_summary`."""
    if getattr(args, "json", False):
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary, kind))


def _finish(args, result, summary: dict) -> int:
    """One stderr line per warning of the run (those its summary.json records: near collision,
    regulation or tracking missed, best effort, incomplete) and the exit code: 0, 1 for a run
    that did not finish (130 interrupted), 3 with --strict and a warning (cli._common.finish)."""
    from workbench.run_warnings import RunWarning
    from workbench.status import RunStatus

    code = 0 if result.status.finished else 130 if result.status is RunStatus.INTERRUPTED else 1
    return finish(args, [RunWarning.from_dict(w) for w in summary.get("warnings", [])], code)


def _run_kind(args, kind, figures, animation) -> int:
    """``simulate`` for a model kind other than the energetic swarm (see :mod:`workbench.systems`),
    with the same output-folder rules, progress and provenance; ``figures``, ``animation``: the
    :class:`~workbench.cli._common.FigureOptions` and ``AnimationOptions`` of the command line."""
    import tomli_w

    from workbench.config.scenario import parse_set_options, read_scenario
    from workbench.io import atomic_write_text
    from workbench.systems import kind_module

    from workbench.provenance import source_provenance

    module = kind_module(kind)
    with _OptionNames(args):
        overrides = _kind_overrides(args, kind)
        raw, name = read_scenario(args.scenario, overrides, schema=getattr(module, "SCHEMA", None))
    settings = _load_kind(module, args, raw, name)
    provenance = source_provenance(args.scenario, overrides)
    with output_folder(args, args.out, default=("runs", name)) as out, jit_notices(args):
        with progress(args, 1.0, f"simulate {name}", unit="s") as bar:  # the run sets the total
            result = module.simulate(settings, compile=compile_requested(args), progress=bar)
        with args._stop.deferred(_WRITING), out.staged() as stage:  # a stop waits until the run is written
            result.write(stage, provenance=provenance)
            atomic_write_text(stage / "scenario.toml", tomli_w.dumps(raw))
            animate = getattr(args, "animate", False)
            if not args.no_plots or animate:
                import importlib

                plots = importlib.import_module("workbench.plots." + module.__name__.rsplit(".", 1)[-1])
                if not args.no_plots:
                    plots.figures(result, stage, formats=figures.formats, dpi=figures.dpi)
                if animate:
                    with progress(args, 1, "animation.gif", unit=" frames") as bar:  # animate sets the total
                        plots.animate(result, stage, fps=animation.fps, max_frames=animation.frames, progress=bar)
    summary = result.summary(provenance=provenance)
    summary["out"] = str(out.path)
    _print(args, summary, kind.value)
    return _stopped_after_writing(args, _finish(args, result, summary))


def _wmr_overrides(args) -> dict:
    """The WMR options as scenario overrides (for a wmr-swarm scenario; :func:`_refuse_foreign_options`
    refuses them for any other kind)."""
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
    return ov
