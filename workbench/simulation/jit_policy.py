"""When the engine's step is compiled: what ``Compile.AUTO`` (``simulation.compile = "auto"``, the
default) means for a job.

``NONE`` and ``JIT`` are what they say.  ``AUTO`` compiles where the build pays for itself: a
feasibility map, a study's sweep and a batch of runs (``pays=True``), and one run of at least
:data:`~workbench.config.settings.JIT_PAYS_STEPS` steps (:func:`for_run`); a shorter run stays
``AUTO``, which the engine reads as "the compiled step where the cache holds it, else
interpreted".  The compiling itself is :mod:`workbench.codegen.compile`'s, which knows nothing of
settings; this policy reads the settings and asks it whether there is a compiler.
"""

from __future__ import annotations

from workbench.codegen import compile as codegen
from workbench.config.settings import JIT_PAYS_STEPS, Compile


def resolve(requested: Compile, *, pays: bool) -> Compile:
    """What ``requested`` means for a job: ``NONE`` and ``JIT`` as they are; ``AUTO`` is ``JIT``
    when compiling ``pays`` (a map, a study's sweep, a batch of runs, a run of at least
    :data:`~workbench.config.settings.JIT_PAYS_STEPS` steps), else ``AUTO`` (for the engine: the compiled step where the cache
    holds it, else interpreted).  Without a C compiler ``AUTO`` is ``NONE``, with one warning
    (:func:`~workbench.codegen.compile.warn_unavailable`, once per process) where it would have compiled."""
    if requested is not Compile.AUTO:
        return requested
    if codegen.compiler() is None:
        if pays:
            codegen.warn_unavailable("no C compiler found (set CC or install gcc): running interpreted, which is slower")
        return Compile.NONE
    return Compile.JIT if pays else Compile.AUTO


def for_run(requested: Compile, n_steps: int) -> Compile:
    """:func:`resolve` for one run of ``n_steps`` steps: a cold build pays from
    :data:`~workbench.config.settings.JIT_PAYS_STEPS` steps on."""
    return resolve(requested, pays=n_steps >= JIT_PAYS_STEPS)
