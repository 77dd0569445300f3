"""``workbench scenarios``: the built-in scenarios, one line each; ``scenarios show NAME``: one of
them as TOML with every key its kind reads and the default of each key the file leaves out.

The listing comes from :func:`workbench.config.scenario.builtin_scenarios` (name, kind and the
file's leading comment).  ``show`` prints the file's keys and, marked ``# default``, the keys the
kind's loader falls back on (:func:`workbench.config.scenario.defaults_read`: the energetic swarm's
:func:`~workbench.config.scenario.from_dict`, or ``workbench.systems.<kind>.load``), which are the
defaults its settings declare (:mod:`workbench.config.schema`); an optional key without a value is
a comment line.  The printed TOML loads to the same scenario.
"""

from __future__ import annotations

import json
import re

from workbench.cli._common import add_json_argument, add_quiet_argument, finish


def add_arguments(p) -> None:
    p.epilog = ("Any listed name is a SCENARIO for `workbench simulate SCENARIO` (and `feasibility --scenario`); "
                "`scenarios show NAME > mine.toml` is a starting point for a scenario file of your own.")
    p.add_argument("action", nargs="?", choices=("list", "show"), default="list",
                   help="list (default): one line per built-in scenario; show NAME: its resolved TOML")
    p.add_argument("name", nargs="?", metavar="NAME", help="the built-in scenario to show")
    add_json_argument(p, "list: name, kind, description, path; show: the file's tables and the defaults")
    add_quiet_argument(p)


def run(args) -> int:
    from workbench.errors import InputError

    if args.action == "list":
        if args.name is not None:
            raise InputError("NAME", f"only `scenarios show NAME` takes a name (got {args.name!r})")
        return _list(args)
    if args.name is None:
        raise InputError("NAME", "`scenarios show` needs the name of a built-in scenario (see `workbench scenarios`)")
    return _show(args)


def _list(args) -> int:
    from workbench.config.scenario import builtin_scenarios

    items = builtin_scenarios()
    if args.json:
        print(json.dumps([{"name": s.name, "kind": s.kind.value, "description": s.description, "path": str(s.path)}
                          for s in items], indent=2))
        return finish(args)
    name_w = max(len(s.name) for s in items)
    kind_w = max(len(s.kind.value) for s in items)
    for s in items:
        print(f"{s.name:<{name_w}}  {s.kind.value:<{kind_w}}  {s.description}")
    return finish(args)


def resolved(name: str) -> tuple[dict, dict]:
    """(the file's tables, the defaults its kind's loader falls back on) of a built-in scenario."""
    from workbench.config.scenario import (DEFAULT_KIND, defaults_read, describe_builtin, from_dict, read_scenario,
                                           scenario_kind)

    describe_builtin(name)  # an InputError for an unknown name
    raw, label = read_scenario(name)
    kind = scenario_kind(raw)
    if kind is DEFAULT_KIND:
        def load(tables):
            return from_dict(tables, name=label)
    else:
        from workbench.systems import kind_module

        module = kind_module(kind)

        def load(tables):
            return module.load(tables, label)
    return raw, defaults_read(raw, load)


def _show(args) -> int:
    from workbench.config.scenario import describe_builtin

    info = describe_builtin(args.name)
    raw, defaults = resolved(args.name)
    if args.json:
        print(json.dumps({"name": info.name, "kind": info.kind.value, "file": raw,
                          "defaults": {k: v for k, v in defaults.items() if v != {}}},
                         indent=2, default=str))
        return finish(args)
    print(format_toml(info, raw, defaults))
    return finish(args)


# --------------------------------------------------------------------------- TOML text
_BARE = re.compile(r"[A-Za-z0-9_-]+\Z")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k)


def _value(v) -> str:
    """A TOML value on one line (arrays and tables inline; scalars as tomli_w writes them)."""
    import tomli_w

    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }" if v else "{}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return tomli_w.dumps({"v": v}).strip()[len("v = "):]


def _merged(raw: dict, defaults: dict) -> tuple[dict, set, list]:
    """The file's tables with the defaults filled in, the dotted keys that are defaults, and the
    optional keys without a value (dotted)."""
    import copy

    tables = copy.deepcopy(raw)
    filled, unset = set(), []
    for dotted, value in defaults.items():
        if value is None:
            unset.append(dotted)
            continue
        *parents, last = dotted.split(".")
        node = tables
        for part in parents:
            node = node.setdefault(part, {})
        if value == {}:  # a table the file leaves out: its keys follow (or are comments)
            node.setdefault(last, {})
            continue
        node[last] = copy.deepcopy(value)
        filled.add(dotted)
    return tables, filled, unset


def format_toml(info, raw: dict, defaults: dict) -> str:
    """The resolved scenario as TOML: every key of the file, every default its loader reads
    (``# default``), each optional key without a value as a comment in its table."""
    tables, filled, unset = _merged(raw, defaults)
    lines = [f"# {info.name} ({info.kind.value}): {info.description}.",
             f"# Built-in file: {info.path}",
             "# Every key the loader reads; '# default' marks a value the file leaves out (the loader's default).",
             "# Save it (`workbench scenarios show NAME > mine.toml`), edit it and run `workbench simulate mine.toml`."]

    def emit(node: dict, path: str) -> None:
        if path:
            lines.extend(["", f"[{path}]"])
        for k, v in node.items():
            if isinstance(v, dict):
                continue
            dotted = f"{path}.{k}" if path else k
            lines.append(f"{_key(k)} = {_value(v)}" + ("  # default" if dotted in filled else ""))
        for dotted in unset:
            parent, _, leaf = dotted.rpartition(".")
            if parent == path:
                lines.append(f"# {leaf} = ...  (optional; not set)")
        for k, v in node.items():
            if isinstance(v, dict):
                emit(v, f"{path}.{_key(k)}" if path else _key(k))

    emit(tables, "")
    return "\n".join(lines)
