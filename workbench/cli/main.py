"""Entry point of the ``workbench`` console script.

Each verb lives in its own module ``workbench.cli.<verb>`` exposing ``add_arguments(parser)`` and
``run(args) -> int``.  Modules are imported lazily so that one verb's dependencies never slow down
another.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from workbench.errors import InputError

#: verb -> (module, one-line help)
VERBS: dict[str, tuple[str, str]] = {
    "simulate": ("workbench.cli.simulate", "simulate an energetic swarm scenario (Ch. 3)"),
    "feasibility": ("workbench.cli.feasibility", "map the minimum allowable saturation u_sat_min(T, J) (Sec. 3.5)"),
    "identify": ("workbench.cli.identify", "identify servo or WMR parameters from a CSV (Ch. 4)"),
    "generate-data": ("workbench.cli.generate_data", "generate synthetic servo or WMR identification data (Ch. 4)"),
    "design-experiment": ("workbench.cli.design_experiment", "D-optimal input schedule for identification (Ch. 4)"),
}


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors exit with code 2 and one line."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="workbench", description="Energetic swarm control workbench")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    sub.required = True
    for verb, (module_name, help_text) in VERBS.items():
        p = sub.add_parser(verb, help=help_text, description=help_text)
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:  # a verb not implemented yet
            if exc.name != module_name:
                raise
            p.set_defaults(_module=None)
            continue
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args._module is None:
        print(f"workbench: error: '{args.verb}' is not implemented yet", file=sys.stderr)
        return 2
    try:
        return int(args._module.run(args) or 0)
    except InputError as exc:
        print(f"workbench {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"workbench {args.verb}: interrupted; results computed so far were kept", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
