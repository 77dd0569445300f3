"""How a run ended: :class:`RunStatus`, shared by the engine that decides it and the result
objects that report it.

It sits below both :mod:`workbench.simulation` and :mod:`workbench.results` (it imports nothing
of the package), so that a result object can read its status without importing the engine.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["RunStatus"]


class RunStatus(str, Enum):
    """How a run (or a window) ended."""

    COMPLETED = "completed"
    COMPLETED_BEST_EFFORT = "completed_best_effort"  # finished, but (146) was infeasible at some steps
    INFEASIBLE = "infeasible"  # stopped at the first step that did not meet ν (stop_on_infeasible)
    DIVERGED = "diverged"  # non-finite state
    INTERRUPTED = "interrupted"  # Ctrl-C / SIGTERM; what was computed is kept
    LISTS_FULL = "lists_full"  # an agent crowded by more neighbours than its list holds; what was computed is kept

    @property
    def finished(self) -> bool:
        """The run reached t_final (possibly with best-effort steps)."""
        return self in (RunStatus.COMPLETED, RunStatus.COMPLETED_BEST_EFFORT)

    @property
    def stopped(self) -> bool:
        """The run stopped early at a state it had computed (which is kept as its last row)."""
        return self in (RunStatus.INTERRUPTED, RunStatus.LISTS_FULL)
