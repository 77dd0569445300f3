"""The layout of ``workbench/`` against ``../shared/DESIGN.md`` ("Directions that must never exist")
and ``docs/architecture.md`` (issue 22), read from the source with :mod:`ast` -- nothing is imported.

Each module belongs to a *room*: the first package under ``workbench/`` (``workbench/allocation/
dual/ops.py`` is in ``allocation``), or, for a top-level module (``workbench/results.py``), itself.
Every import counts -- at module level and inside functions, ``import x`` and ``from x import y``,
relative imports resolved; imports by computed name (``importlib.import_module(KINDS[kind])`` in
``systems/__init__.py``, the figure module in ``cli/simulate.py``) are not seen.  The checks:

- **forbidden directions**: ``models`` imports nothing from ``control``, ``allocation``,
  ``simulation``, ``cli`` (DESIGN.md) nor ``config`` (docs/architecture.md); ``allocation``,
  ``identification`` and ``config`` never import ``simulation``; and the tiers -- the library
  (every room but the ones below), then ``plots``, then ``reports`` (which may draw with plots),
  then the entry points ``cli`` and ``__main__`` -- are imported only downwards: the library never
  imports plots, reports, cli or the ``studies`` scripts; ``codegen`` is a leaf, which imports no
  room but ``errors``;
- **no two rooms import each other** (a cycle of length 2 between rooms);
- **no private name from another module**: ``from m import _x``, ``import m._x``, ``m._x`` on an
  imported module; a private *module* (``allocation/_quiet.py``, ``cli/_common.py``,
  ``workbench/_toml.py``) is for the modules of the package it sits in;
- **sizes**: no library function or method over 80 lines (``end_lineno - lineno + 1`` of the
  ``def``), no file in ``workbench/`` over 600 lines, except on the allow-lists below.

What the renovation has not reached yet is on :data:`KNOWN_VIOLATIONS` and the allow-lists, each
entry with its reason.  The tests fail on anything new, and also on an entry that no longer
occurs: the lists only shrink.  :func:`check` runs on any package folder; the synthetic tests give
it a fake ``workbench`` under ``tmp_path``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "workbench"

#: the longest function or method of the library, in lines of its ``def`` (issue 22)
MAX_FUNCTION_LINES = 80
#: the longest file in ``workbench/`` (issue 22)
MAX_FILE_LINES = 600

#: rooms each room must never import (``../shared/DESIGN.md``; ``config`` for models: docs/architecture.md)
FORBIDDEN = {
    "models": {"control", "allocation", "simulation", "cli", "config"},
    "allocation": {"simulation"},
    "identification": {"simulation"},
    "config": {"simulation"},
}
#: leaf rooms and the only rooms each may import: ``codegen`` (the JIT and the lane vectoriser) is
#: used by every room and uses none of them but ``errors`` (docs/architecture.md)
ONLY = {"codegen": {"errors"}}
#: rooms above the library, by tier; every other room is the library (tier 0).  A room imports
#: only rooms of its own tier or below.
TIERS = {"plots": 1, "reports": 2, "cli": 3, "__main__": 3}
#: packages outside ``workbench/``, by tier: nothing in ``workbench/`` imports the study scripts
OUTSIDE = {"studies": 4}

#: violations that exist today, each with the plan that removes it.  Keys as :class:`Violation`
#: ``key``: ``("forbidden", importer, imported)`` and ``("private", importer, name)`` by dotted
#: module name, ``("cycle", room, room)`` in sorted order.  None is left (issue 22 moved compile.py and
#: lanes.py to codegen/ and the Chapter 3 loop to systems/): a new violation is fixed, not listed.
KNOWN_VIOLATIONS: dict[tuple, str] = {}

#: library functions over MAX_FUNCTION_LINES (``module:qualname``), each with why and the plan
LONG_FUNCTIONS = {
}

#: files over MAX_FILE_LINES (path from the repository root), each with the plan
LONG_FILES = {
}


# ----------------------------------------------------------------------------- reading the source
@dataclass(frozen=True)
class Import:
    """One imported thing: ``target`` is the deepest module the statement names (``from a import
    b`` names module ``a.b`` if ``a/b.py`` or ``a/b/`` exists, else module ``a`` and ``name`` b)."""

    module: str
    line: int
    target: str
    name: str | None = None


@dataclass(frozen=True)
class Violation:
    """A broken rule: ``key`` identifies it across edits (no line numbers), ``where`` says where."""

    key: tuple
    where: str


def module_files(package: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under ``package`` (a package ``__init__.py``
    is the package's own name)."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def room(module: str) -> str:
    """``workbench.allocation.dual`` -> ``allocation``; ``workbench.results`` -> ``results``;
    ``workbench`` (the package itself) -> ``workbench``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imports_of(module: str, path: Path, nodes: list[ast.AST], modules: dict[str, Path]) -> list[Import]:
    top = module.split(".")[0]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in nodes:
        if isinstance(node, ast.Import):
            out += [Import(module, node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            else:
                base = node.module
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                out.append(Import(module, node.lineno, sub) if sub in modules
                           else Import(module, node.lineno, base, alias.name))
    return [i for i in out if i.target.split(".")[0] in (top, *OUTSIDE)]


def _module_bindings(nodes: list[ast.AST], modules: dict[str, Path]) -> dict[str, str]:
    """Local names bound to modules of the package by any import of the file."""
    names = {}
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname:
                    names[alias.asname] = alias.name
                else:
                    head = alias.name.split(".")[0]
                    names[head] = head
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            for alias in node.names:
                if f"{node.module}.{alias.name}" in modules:
                    names[alias.asname or alias.name] = f"{node.module}.{alias.name}"
    return {k: v for k, v in names.items() if v in modules}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _private_uses(module: str, nodes: list[ast.AST], imports: list[Import],
                  modules: dict[str, Path]) -> list[Violation]:
    """``from m import _x`` (a name), ``_mod`` modules from outside their package, ``m._x``."""
    found = []

    def outside(private_module: str) -> bool:
        parent = private_module.rpartition(".")[0]
        return not (module == parent or module.startswith(parent + "."))

    for imp in imports:
        if imp.name is not None and _private(imp.name):
            found.append(Violation(("private", module, f"{imp.target}.{imp.name}"),
                                   f"{module}:{imp.line} imports {imp.name} from {imp.target}"))
        parts = imp.target.split(".")
        for i, part in enumerate(parts):
            prefix = ".".join(parts[: i + 1])
            if _private(part) and outside(prefix):
                found.append(Violation(("private", module, prefix),
                                       f"{module}:{imp.line} imports the private module {prefix}"))
    bound = _module_bindings(nodes, modules)
    for node in nodes:
        if isinstance(node, ast.Attribute) and _private(node.attr):
            chain, value = [node.attr], node.value
            while isinstance(value, ast.Attribute):
                chain.append(value.attr)
                value = value.value
            if isinstance(value, ast.Name) and value.id in bound:
                parts = [bound[value.id], *reversed(chain)]
                owner = next(".".join(parts[:i]) for i in range(len(parts) - 1, 0, -1)
                             if ".".join(parts[:i]) in modules)
                target = ".".join(parts)
                if owner != module and any(_private(x) for x in target[len(owner) + 1:].split(".")):
                    found.append(Violation(("private", module, target),
                                           f"{module}:{node.lineno} uses {target}"))
    return list(dict.fromkeys(found))


def _direction(importer: str, imported: str) -> str | None:
    """Why an import from room ``importer`` of room ``imported`` must not exist, or None."""
    if imported in FORBIDDEN.get(importer, ()):
        return f"{importer}/ must never import {imported}/ (DESIGN.md)"
    if importer in ONLY and imported not in ONLY[importer]:
        return f"{importer}/ is a leaf: it imports only {', '.join(sorted(ONLY[importer]))} (docs/architecture.md)"
    tier = {**TIERS, **OUTSIDE}
    if tier.get(imported, 0) > tier.get(importer, 0):
        return f"{importer}/ imports {imported}/, a higher tier ({tier.get(importer, 0)} < {tier[imported]})"
    return None


def _long_functions(module: str, tree: ast.Module, limit: int) -> list[Violation]:
    found = []

    def visit(node, prefix: str):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    length = child.end_lineno - child.lineno + 1
                    if length > limit:
                        found.append(Violation(("long-function", f"{module}:{name}"),
                                               f"{module}:{child.lineno} {name} is {length} lines"))
                visit(child, name + ".")
            elif not isinstance(child, ast.expr):  # a def sits in a statement, never in an expression
                visit(child, prefix)

    visit(tree, "")
    return found


def check(package: Path, *, max_function_lines: int = MAX_FUNCTION_LINES,
          max_file_lines: int = MAX_FILE_LINES) -> list[Violation]:
    """Every violation of the rules above in the package folder ``package``."""
    modules = module_files(package)
    trees = {m: ast.parse(p.read_text(encoding="utf-8"), str(p)) for m, p in modules.items()}
    nodes = {m: list(ast.walk(tree)) for m, tree in trees.items()}
    imports = {m: _imports_of(m, modules[m], nodes[m], modules) for m in modules}
    found: list[Violation] = []
    arrows: dict[tuple[str, str], list[Import]] = {}
    for m, imps in imports.items():
        found += _private_uses(m, nodes[m], imps, modules)
        for imp in imps:
            head = imp.target.split(".")[0]
            a, b = room(m), (head if head in OUTSIDE else room(imp.target))
            if a == b:
                continue
            arrows.setdefault((a, b), []).append(imp)
            why = _direction(a, b)
            if why:
                found.append(Violation(("forbidden", m, imp.target), f"{m}:{imp.line} imports {imp.target}: {why}"))
    for (a, b), there in sorted(arrows.items()):
        if a < b and (b, a) in arrows:
            back = arrows[(b, a)]
            lines = ", ".join(f"{i.module}:{i.line} -> {i.target}" for i in there + back)
            found.append(Violation(("cycle", a, b), f"{a}/ and {b}/ import each other: {lines}"))
    for m, tree in trees.items():
        if room(m) not in TIERS:  # the library
            found += _long_functions(m, tree, max_function_lines)
    for path in sorted(package.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            lines = path.read_bytes().count(b"\n")
            if lines > max_file_lines:
                rel = path.relative_to(package.parent).as_posix()
                found.append(Violation(("long-file", rel), f"{rel} is {lines} lines"))
    return found


# ----------------------------------------------------------------------------- the tests
@pytest.fixture(scope="module")
def violations() -> list[Violation]:
    return check(PACKAGE)


def _of(kinds: tuple[str, ...], found: list[Violation]) -> list[Violation]:
    return [v for v in found if v.key[0] in kinds]


def test_no_new_import_violation(violations):
    new = [v.where for v in _of(("forbidden", "cycle", "private"), violations) if v.key not in KNOWN_VIOLATIONS]
    assert not new, "imports against DESIGN.md (fix them; do not list them):\n" + "\n".join(new)


def test_known_violations_still_occur(violations):
    keys = {v.key for v in violations}
    gone = [f"{k}: {why}" for k, why in KNOWN_VIOLATIONS.items() if k not in keys]
    assert not gone, "fixed: remove from KNOWN_VIOLATIONS:\n" + "\n".join(gone)


@pytest.mark.parametrize("kind, allowed", [("long-function", LONG_FUNCTIONS), ("long-file", LONG_FILES)])
def test_sizes(violations, kind, allowed):
    found = {v.key[1]: v.where for v in _of((kind,), violations)}
    new = [where for name, where in found.items() if name not in allowed]
    gone = [name for name in allowed if name not in found]
    assert not new, f"over the limit (split them; docs/architecture.md):\n" + "\n".join(new)
    assert not gone, f"no longer over the limit: remove from the allow-list:\n" + "\n".join(gone)


def test_every_module_is_read():
    """The checker sees the whole package (a parse failure or an empty walk would pass silently)."""
    modules = module_files(PACKAGE)
    assert {"workbench.allocation.dual", "workbench.results", "workbench.cli.main"} <= set(modules)
    assert {room(m) for m in modules} >= {"models", "control", "allocation", "simulation", "cli", "plots"}


# ----------------------------------------------------------------------------- the checker itself
def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "workbench"


def _fake(root: Path, **extra: str) -> Path:
    """A small fake package: models, simulation, allocation (with a private module), plots, cli."""
    files = {
        "workbench/__init__.py": "",
        "workbench/models/__init__.py": "",
        "workbench/models/swarm.py": "def dynamics():\n    return 1\n",
        "workbench/simulation/__init__.py": "",
        "workbench/simulation/engine.py": "from workbench.models import swarm\n\n\nclass Engine:\n    pass\n",
        "workbench/allocation/__init__.py": "",
        "workbench/allocation/_quiet.py": "def quiet():\n    pass\n",
        "workbench/allocation/dual.py": "from ._quiet import quiet\n\n\ndef _spd_solve():\n    pass\n",
        "workbench/plots/__init__.py": "from workbench.simulation.engine import Engine\n",
        "workbench/cli/__init__.py": "",
        "workbench/cli/main.py": "import workbench.plots\nfrom workbench.simulation import engine\n",
    }
    files.update({f"workbench/{k.replace('__', '/')}.py": v for k, v in extra.items()})
    return _tree(root, files)


def test_checker_passes_a_clean_tree(tmp_path):
    assert check(_fake(tmp_path)) == []


def test_checker_catches_a_forbidden_import(tmp_path):
    """A function-level, relative import of the engine by a model: the DESIGN.md arrow, with its line."""
    package = _fake(tmp_path, models__bad="import math\n\n\ndef f():\n    from ..simulation.engine import Engine\n")
    found = {v.key: v.where for v in check(package)}
    forbidden = ("forbidden", "workbench.models.bad", "workbench.simulation.engine")
    assert set(found) == {forbidden, ("cycle", "models", "simulation")}  # the engine imports models
    assert "workbench.models.bad:5" in found[forbidden]


def test_checker_keeps_codegen_a_leaf(tmp_path):
    """codegen/ may import errors and itself, nothing else of the package -- at module level or in a function."""
    package = _fake(tmp_path, errors="class InputError(ValueError):\n    pass\n", codegen__compile="import os\n",
                    codegen__lanes=("from workbench.codegen.compile import os\nfrom workbench.errors import InputError\n"
                                    "\n\ndef f():\n    from workbench.config import settings\n"),
                    config__settings="")
    found = {v.key: v.where for v in check(package)}
    assert set(found) == {("forbidden", "workbench.codegen.lanes", "workbench.config.settings")}
    assert "workbench.codegen.lanes:6" in found[("forbidden", "workbench.codegen.lanes", "workbench.config.settings")]


def test_checker_catches_the_library_importing_plots_or_cli(tmp_path):
    package = _fake(tmp_path, allocation__api="import workbench.plots\nfrom workbench.cli.main import x\n")
    keys = {v.key for v in check(package)}
    assert keys == {("forbidden", "workbench.allocation.api", "workbench.plots"),
                    ("forbidden", "workbench.allocation.api", "workbench.cli.main")}


def test_checker_catches_two_rooms_importing_each_other(tmp_path):
    package = _fake(tmp_path, models__loop="from workbench import allocation\n",
                    allocation__uses="from workbench.models.swarm import dynamics\n")
    found = {v.key: v.where for v in check(package)}
    assert ("cycle", "allocation", "models") in found
    assert "workbench.allocation.uses:1" in found[("cycle", "allocation", "models")]
    assert "workbench.models.loop:1" in found[("cycle", "allocation", "models")]


def test_checker_catches_private_imports(tmp_path):
    package = _fake(tmp_path, simulation__step=("from workbench.allocation.dual import _spd_solve as solve\n"
                                                "from workbench.allocation import _quiet\n"
                                                "from workbench.allocation import dual as D\n"
                                                "D.Solver._helper()\n"))
    keys = {v.key for v in check(package)}
    assert keys == {("private", "workbench.simulation.step", "workbench.allocation.dual._spd_solve"),
                    ("private", "workbench.simulation.step", "workbench.allocation._quiet"),
                    ("private", "workbench.simulation.step", "workbench.allocation.dual.Solver._helper")}


def test_checker_catches_long_functions_and_files(tmp_path):
    body = "".join(f"    x{i} = {i}\n" for i in range(7))
    method = body.replace("    ", "        ")
    package = _fake(tmp_path, models__big=f"class K:\n    def m(self):\n{method}\n\n\ndef f():\n    pass\n",
                    cli__long=f"def g():\n{body}")
    keys = {v.key for v in check(package, max_function_lines=5, max_file_lines=10)}
    assert keys == {("long-function", "workbench.models.big:K.m"), ("long-file", "workbench/models/big.py")}
