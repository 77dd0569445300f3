"""The closed-loop engine (:mod:`.engine`): one step Function per system, run over windows and
batches; the integrators (:mod:`.integrators`), the closest approach (:mod:`.separation`) and when
the step is compiled (:mod:`.jit_policy`).

The loops built on it are per system kind, in :mod:`workbench.systems` (the Chapter 3 swarm's:
:mod:`workbench.systems.closed_loop`); nothing here imports them.
"""

from workbench.simulation.engine import BoundSchedule, Engine, EngineOptions, StepLog, System, Trajectory

__all__ = ["Engine", "EngineOptions", "System", "BoundSchedule", "Trajectory", "StepLog"]
