"""System builders: each model kind a scenario can name, turned into an engine System.

A scenario file names its model kind with ``kind = "..."`` (default ``"energetic-swarm"``, the
swarm of Chapter 3, built by :mod:`workbench.systems.energetic` and run by
:mod:`workbench.systems.closed_loop`).  Every other kind is a module
registered in :data:`KINDS` that exposes

- ``load(raw: dict, name: str) -> settings`` -- validated, frozen settings (errors are
  :class:`~workbench.errors.InputError` naming the key);
- ``simulate(settings, compile: Compile | None = None, progress=None) -> result`` -- through the
  engine's ``run_window`` (never a loop of its own); the result has ``summary() -> dict``,
  ``write(folder)``, ``completed`` and ``status``;
- ``figures(result, folder)`` -- optional, in :mod:`workbench.plots` (the library never imports plots).

``workbench simulate`` dispatches on the kind.
"""

from __future__ import annotations

import importlib

#: kind -> module (imported lazily)
KINDS: dict[str, str] = {
    "wmr-swarm": "workbench.systems.wmr_swarm",  # Chapter 5: the two-layer WMR swarm
}


def kind_module(kind: str):
    """The module of a registered kind (InputError for an unknown kind)."""
    from workbench.errors import InputError

    if kind not in KINDS:
        known = ", ".join(["energetic-swarm", *sorted(KINDS)])
        raise InputError("kind", f"unknown model kind {kind!r}; known: {known}")
    return importlib.import_module(KINDS[kind])

KINDS["aggregation"] = "workbench.systems.classic"  # Section 2.1 A-B, (1)-(22)
KINDS["foraging"] = "workbench.systems.classic"  # Section 2.1 D, (35)-(41)
KINDS["formation"] = "workbench.systems.classic"  # Section 2.1 C, (23)-(34)

#: the ``workbench simulate`` options each kind takes beyond those of every kind (``--out``,
#: ``--force``, ``--set``, ``--jit``, ``--no-plots``, ``--quiet``, ``--strict``).  Any other of
#: them is an error naming it (``workbench.cli.simulate``); docs/cli.md lists them per kind.
_ALLOCATION_OPTIONS = ("--allocation", "--u-max", "--u-max-transient", "--t-transient")
SIMULATE_OPTIONS: dict[str, tuple[str, ...]] = {
    "energetic-swarm": _ALLOCATION_OPTIONS,  # Chapter 3: (145)/(146)
    "wmr-swarm": (*_ALLOCATION_OPTIONS, "--plant", "--low-level", "--servo-params", "--camera", "--animate"),
    "aggregation": (),  # Section 2.1 A-B: no inputs, nothing to allocate
    "foraging": (),  # Section 2.1 D
    "formation": (),  # Section 2.1 C: the law (30) acts directly, no allocator
}

_WHY = {
    "--allocation": "the model has no allocation (145)/(146)",
    "--u-max": "the model has no allocation, so no input bound",
    "--u-max-transient": "the model has no allocation, so no input bound",
    "--t-transient": "the model has no allocation, so no input bound",
    "--plant": "only for wmr-swarm scenarios (this one has no WMR layer)",
    "--low-level": "only for wmr-swarm scenarios (this one has no WMR layer)",
    "--servo-params": "only for wmr-swarm scenarios with --plant actuated (this one has no WMR servos)",
    "--camera": "only for wmr-swarm scenarios (this one has no WMR layer to observe)",
    "--animate": "only for wmr-swarm scenarios (the only kind animated)",
}


def option_reason(kind: str, option: str) -> str:
    """Why ``option`` does not apply to ``kind`` (for the error message)."""
    return _WHY.get(option, "not an option of this kind")
