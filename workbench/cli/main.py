"""Entry point of the ``workbench`` console script.

Each verb lives in its own module ``workbench.cli.<verb>`` exposing ``add_arguments(parser)`` and
``run(args) -> int``.  Modules are imported lazily: the parser declares every verb from
:data:`VERBS` (name -> module, one-line help), and only the module of the verb being run is
imported (``workbench --help`` imports none; ``workbench simulate ...`` never imports SciPy's
statistics for ``identify``).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys

from workbench.errors import InputError, one_line

#: verb -> (module, one-line help)
VERBS: dict[str, tuple[str, str]] = {
    "simulate": ("workbench.cli.simulate", "simulate a built-in or TOML scenario of any kind (Ch. 2, 3, 5)"),
    "feasibility": ("workbench.cli.feasibility", "map the minimum allowable saturation u_sat_min(T, J) (Sec. 3.5)"),
    "identify": ("workbench.cli.identify", "identify servo or WMR parameters from a CSV (Ch. 4)"),
    "generate-data": ("workbench.cli.generate_data", "generate synthetic servo or WMR identification data (Ch. 4)"),
    "design-experiment": ("workbench.cli.design_experiment", "D-optimal input schedule for identification (Ch. 4)"),
    "scenarios": ("workbench.cli.scenarios", "list the built-in scenarios; 'show NAME': one with every key"),
}


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors exit with code 2 and one line."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")


def build_parser(verbs=None) -> argparse.ArgumentParser:
    """The ``workbench`` parser.  Every verb of :data:`VERBS` is declared with its help; the
    options of ``verbs`` only (default: all) are added, which imports their modules -- ``main``
    passes the one verb it runs, so starting the CLI imports nothing else."""
    from workbench import __version__

    parser = _Parser(prog="workbench", description="Energetic swarm control workbench")
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    loaded = set(VERBS) if verbs is None else set(verbs)
    for verb, (module_name, help_text) in VERBS.items():
        p = sub.add_parser(verb, help=help_text, description=help_text)
        if verb not in loaded:
            p.set_defaults(_module=None)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:  # a verb not implemented yet
            if exc.name != module_name:
                raise
            p.set_defaults(_module=None)
            continue
        module.add_arguments(p)
        if not any("--strict" in a.option_strings for a in p._actions):
            from workbench.cli._common import add_strict_argument

            add_strict_argument(p)
        p.set_defaults(_module=module)
    return parser


#: verbs whose interrupted run keeps what it computed (a simulation's rows, a map's finished
#: points); the others (an optimisation, a fit, generated data) write nothing when interrupted
KEEPS_PARTIAL = frozenset({"simulate", "feasibility"})


def _headless_figures() -> bool:
    """The CLI draws its figures off-screen: unless ``MPLBACKEND`` names a backend already,
    matplotlib is told to use Agg through ``MPLBACKEND``, which it reads when first imported (so
    nothing is imported here, and a verb that draws nothing pays nothing).  A matplotlib imported
    before (``main`` called from a notebook) is left as it is: the figures are made without
    pyplot and need no backend.  Returns whether ``MPLBACKEND`` was set (``main`` unsets it when
    it returns)."""
    import os

    if "MPLBACKEND" in os.environ or "matplotlib" in sys.modules:
        return False
    os.environ["MPLBACKEND"] = "Agg"
    return True


def main(argv: list[str] | None = None) -> int:
    """Run one verb: the exit code (0 done, 1 failed, 2 bad input, 3 a warning under --strict,
    130 interrupted; ``docs/cli.md``).  SIGTERM (a batch system's stop, ``kill``) ends any verb
    like Ctrl-C (:mod:`workbench.interrupts`): a simulation keeps what it computed, a feasibility
    grid stops its workers and keeps every finished point.  The signal handlers and
    ``MPLBACKEND`` are put back as they were when it returns (an in-process call leaves the
    caller's handling alone)."""
    import os

    from workbench.interrupts import StopRequest

    stop = StopRequest()
    headless = _headless_figures()  # before any verb imports matplotlib
    try:
        with stop.installed():  # before the verbs' imports: a SIGTERM at start-up is exit 130 too
            return _main(argv, stop)
    finally:
        if headless:
            os.environ.pop("MPLBACKEND", None)


def _main(argv: list[str] | None, stop) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser([argv[0]] if argv and argv[0] in VERBS else [])
    except KeyboardInterrupt:
        print("workbench: interrupted", file=sys.stderr)
        return 130
    if not argv:
        print(f"usage: workbench [--version] VERB [options]  (VERB: {', '.join(VERBS)}; "
              "workbench VERB --help)", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_usage(sys.stderr)
        return 2
    args._argv = argv
    args._stop = stop
    if args._module is None:
        print(f"workbench: error: '{args.verb}' is not implemented yet", file=sys.stderr)
        return 2
    try:
        with _one_line_warnings(args.verb):
            return int(args._module.run(args) or 0)
    except InputError as exc:
        print(f"workbench {args.verb}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted(args.verb)
    except OSError as exc:  # a disk full or a folder removed under the run: one line, no traceback
        if stop.requested:
            return _interrupted(args.verb)
        where = f": {exc.filename}" if exc.filename else ""
        print(f"workbench {args.verb}: error: {one_line(f'{exc.strerror or exc}{where}')}", file=sys.stderr)
        return 1
    except Exception:
        if stop.requested:  # the interrupt, come out of a CasADi call as another error (workbench.interrupts)
            return _interrupted(args.verb)
        raise


@contextlib.contextmanager
def _one_line_warnings(verb: str):
    """While a verb runs, a Python warning (``warnings.warn``: the library's "no C compiler", a
    numerical warning) is one line on stderr, ``workbench VERB: warning: message``, not Python's
    two lines with a source line; the caller's warning settings are put back afterwards."""
    import warnings

    with warnings.catch_warnings():
        warnings.showwarning = lambda message, *_a, **_k: print(
            f"workbench {verb}: warning: {one_line(str(message))}", file=sys.stderr)
        yield


def _interrupted(verb: str) -> int:
    kept = "results computed so far were kept" if verb in KEEPS_PARTIAL else "nothing was written"
    print(f"workbench {verb}: interrupted; {kept}", file=sys.stderr)
    return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
