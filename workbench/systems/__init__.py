"""System builders: each model kind a scenario can name, turned into an engine System.

A scenario file names its model kind (:class:`~workbench.config.settings.ModelKind`) with
``kind = "..."`` (default ``"energetic-swarm"``, the
swarm of Chapter 3, built by :mod:`workbench.systems.energetic` and run by
:mod:`workbench.systems.closed_loop`).  Every other kind is a module
registered in :data:`KINDS` that exposes

- ``load(raw: dict, name: str) -> settings`` -- validated, frozen settings (errors are
  :class:`~workbench.errors.InputError` naming the key);
- ``simulate(settings, compile: Compile | None = None, progress=None) -> result`` -- through the
  engine's ``run_window`` (never a loop of its own); the result has ``summary() -> dict``,
  ``write(folder)``, ``completed`` and ``status``;
- ``figures(result, folder)`` -- optional, in :mod:`workbench.plots` (the library never imports plots);
- ``SCHEMA`` -- optional: the file's top-level :class:`~workbench.config.schema.Table`, against
  which ``workbench simulate`` checks ``--set`` (the keys and tables it declares optional may be
  added; default the energetic swarm's :data:`~workbench.config.scenario.ENERGETIC`).

``workbench simulate`` dispatches on the kind.
"""

from __future__ import annotations

import importlib

from workbench.config.settings import ModelKind

#: kind -> module (imported lazily); the energetic swarm is :mod:`workbench.systems.closed_loop`'s
KINDS: dict[ModelKind, str] = {
    ModelKind.WMR_SWARM: "workbench.systems.wmr_swarm",  # Chapter 5: the two-layer WMR swarm
    ModelKind.AGGREGATION: "workbench.systems.classic",  # Section 2.1 A-B, (1)-(22)
    ModelKind.FORAGING: "workbench.systems.classic",  # Section 2.1 D, (35)-(41)
    ModelKind.FORMATION: "workbench.systems.classic",  # Section 2.1 C, (23)-(34)
}


def kind_module(kind: ModelKind | str):
    """The module of a registered kind (a member, or its TOML spelling; InputError for any other)."""
    from workbench.errors import InputError

    if kind not in KINDS:
        known = ", ".join(k.value for k in ModelKind)
        raise InputError("kind", f"unknown model kind {getattr(kind, 'value', kind)!r}; known: {known}")
    return importlib.import_module(KINDS[ModelKind(kind)])


#: the ``workbench simulate`` options each kind takes beyond those of every kind (``--out``,
#: ``--force``, ``--set``, ``--jit``, ``--no-plots``, ``--quiet``, ``--strict``).  Any other of
#: them is an error naming it (``workbench.cli.simulate``); docs/cli.md lists them per kind.
_ALLOCATION_OPTIONS = ("--allocation", "--u-max", "--u-max-transient", "--t-transient")
SIMULATE_OPTIONS: dict[ModelKind, tuple[str, ...]] = {
    ModelKind.ENERGETIC_SWARM: _ALLOCATION_OPTIONS,  # Chapter 3: (145)/(146)
    ModelKind.WMR_SWARM: (*_ALLOCATION_OPTIONS, "--plant", "--low-level", "--servo-params", "--camera", "--animate"),
    ModelKind.AGGREGATION: (),  # Section 2.1 A-B: no inputs, nothing to allocate
    ModelKind.FORAGING: (),  # Section 2.1 D
    ModelKind.FORMATION: (),  # Section 2.1 C: the law (30) acts directly, no allocator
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


def option_reason(kind: ModelKind, option: str) -> str:
    """Why ``option`` does not apply to ``kind`` (for the error message)."""
    return _WHY.get(option, "not an option of this kind")
