"""When the engine's step is compiled: what ``Compile.AUTO`` (``simulation.compile = "auto"``, the
default) means for a job.

``NONE`` and ``JIT`` are what they say.  ``AUTO`` compiles where the build pays for itself: a
feasibility map, a study's sweep and a batch of runs (``pays=True``), and one run of at least
:data:`~workbench.config.settings.JIT_PAYS_STEPS` steps (:func:`for_run`); a shorter run stays
``AUTO``, which the engine reads as "the compiled step where the cache holds it, else
interpreted".

A large swarm (:func:`workbench.systems.energetic.large`) compiles its O(M·K) pair kernel -- u^in
(91) and the closest pair over neighbour lists (or all pairs), :mod:`workbench.codegen.pairs` -- by
work rather than by steps (:func:`for_kernels`): its C code does not grow with M (a cold build
takes about 0.3 s), while interpreted it costs about 50 µs more per agent and step (swarm-1000:
55 against about 1 ms a step), so the build pays from :data:`KERNEL_PAYS_WORK` agent-steps on (20
steps of swarm-1000).  The rest of such a step (the controller's scalar graph, which grows
with M) follows :func:`for_run`.  The compiling itself is :mod:`workbench.codegen.compile`'s, which knows nothing of
settings; this policy reads the settings and asks it whether there is a compiler.
"""

from __future__ import annotations

from workbench.codegen import compile as codegen
from workbench.config.settings import JIT_PAYS_STEPS, Compile


#: a large swarm's kernels compile cold under ``Compile.AUTO`` from this many agent-steps (steps × M)
#: on (see the module docstring; settings.JIT_PAYS_STEPS counts steps, for steps whose build and
#: cost both scale with the step's graph)
KERNEL_PAYS_WORK = 20_000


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


def for_kernels(requested: Compile, n_steps: int, agents: int) -> Compile:
    """:func:`resolve` for a large swarm's interaction and closest-pair kernels over a run of
    ``n_steps`` steps of ``agents`` agents: a cold build pays from :data:`KERNEL_PAYS_WORK`
    agent-steps on."""
    return resolve(requested, pays=n_steps * agents >= KERNEL_PAYS_WORK)
