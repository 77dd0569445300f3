"""The closed-loop engine (:mod:`.engine`) and the Chapter 3 closed loop built on it (:mod:`.closed_loop`).

``ClosedLoop`` and ``simulate`` are imported lazily, so that system builders
(:mod:`workbench.systems`) can import the engine without a cycle.
"""

from workbench.simulation.engine import BoundSchedule, Engine, EngineOptions, StepLog, System, Trajectory

__all__ = ["ClosedLoop", "simulate", "Engine", "EngineOptions", "System", "BoundSchedule", "Trajectory", "StepLog"]


def __getattr__(name):
    if name in ("ClosedLoop", "simulate"):
        from workbench.simulation import closed_loop

        return getattr(closed_loop, name)
    raise AttributeError(name)
