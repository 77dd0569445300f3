"""System builders: each model kind a scenario can name, turned into an engine System.

A scenario file names its model kind with ``kind = "..."`` (default ``"energetic-swarm"``, the
swarm of Chapter 3, built by :mod:`workbench.systems.energetic`).  Every other kind is a module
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
