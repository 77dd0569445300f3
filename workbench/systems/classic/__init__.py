"""The classic swarm models of Section 2.1 as engine systems: kinds ``aggregation``, ``formation``
and ``foraging`` (registered in :data:`workbench.systems.KINDS`).

- ``aggregation`` (1)-(22): state ``z = vec(x)`` (n·M), ``u`` of size 0, ``ż`` = (1) with the
  Gaussian (2) (bounds (6), (7), (15)) or the unbounded-repulsion class (18)-(19) (bound (22)).
- ``foraging`` (35)-(41): ``ż`` = (35) with a profile ``plane`` (37), ``quadratic`` (38),
  ``gaussian`` (41) or ``expression`` (σ(y) as text in ``y1 … yn``, parsed safely); bounds (6)-(7)
  for the plane (a uniform field leaves the errors ``x_i - x̄`` unchanged), r_1 (40) for the
  quadratic.
- ``formation`` (23)-(34): ``z = [vec(x); vec(ẋ)]``, the sliding-mode law (30) evaluated inside
  the dynamics (continuous feedback, no allocator); reaching time (32).

The package's rooms: :mod:`~workbench.systems.classic.settings` (the settings, declared once, and
:func:`load`), :mod:`~workbench.systems.classic.build` (the engine System and its named
measurements), :mod:`~workbench.systems.classic.results` (:class:`ClassicResult` and the bounds
measured on it) and :mod:`~workbench.systems.classic.loop` (:class:`ClassicLoop`, :func:`simulate`).

Every run is one :meth:`~workbench.simulation.engine.Engine.run_window`.  :class:`ClassicLoop` sets
the engine up once, so many initial conditions (the bound checks over random starts) share one
step Function.  Results: :class:`ClassicResult` writes ``agents.csv`` (long format), ``swarm.csv``
and ``summary.json`` with ``"bounds"``: each analytic bound next to the value measured.
"""

from workbench.systems.classic.build import ClassicSystem, build, profile_values
from workbench.systems.classic.loop import ClassicLoop, initial_conditions, simulate
from workbench.systems.classic.results import ClassicResult, SlidingRows, measure_bounds, safety_threshold
from workbench.systems.classic.settings import (ClassicFamily, ClassicInteraction, ClassicKind, ClassicScenario,
                                                FormationSettings, ProfileKind, ProfileSettings, load)

__all__ = ["ClassicKind", "ClassicFamily", "ProfileKind", "ClassicInteraction", "ProfileSettings", "FormationSettings",
           "ClassicScenario", "ClassicSystem", "ClassicLoop", "ClassicResult", "SlidingRows", "load", "simulate",
           "initial_conditions", "profile_values", "build", "measure_bounds", "safety_threshold"]
