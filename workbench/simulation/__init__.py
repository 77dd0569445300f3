"""The closed-loop engine (:mod:`.engine`): one step Function per system, run over windows and
batches.  Its parts: the step builder (:mod:`.step`), the allocation strategies
(:mod:`.strategies`), the kernel cache (:mod:`.kernels`), the runner with its one cut-and-record
(:mod:`.runner`; the loops :mod:`.loops` and :mod:`.batch`), the step log (:mod:`.steplog`) and
the trajectory (:mod:`.trajectory`); the integrators (:mod:`.integrators`), the closest approach
(:mod:`.separation`) and when the step is compiled (:mod:`.jit_policy`).

The loops built on it are per system kind, in :mod:`workbench.systems` (the Chapter 3 swarm's:
:mod:`workbench.systems.closed_loop`); nothing here imports them.
"""

from workbench.simulation.engine import BoundSchedule, Engine, EngineOptions, System
from workbench.simulation.steplog import StepLog
from workbench.simulation.trajectory import Trajectory

__all__ = ["Engine", "EngineOptions", "System", "BoundSchedule", "Trajectory", "StepLog"]
