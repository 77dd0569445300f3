"""What went wrong in a run that finished: one mechanism for every verb.

A run can reach its end and still be no good: two members passed closer than the safety threshold,
the regulation missed its targets, a solver stopped without converging, a fit's parameters are not
identifiable.  The library reports each cause as a :class:`RunWarning` (a :class:`WarningCode` and a
one-line message) on the result object, and in the result's JSON as
``"warnings": [{"code": ..., "message": ...}, ...]``.  The CLI prints one line per warning on
stderr (``workbench VERB: warning [code]: message``) and, under ``--strict``, exits with code 3
(see ``docs/cli.md``).

Codes are stable strings (the enum's values); a script may match on them.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Iterable


class WarningCode(str, enum.Enum):
    """Why a finished run is not a clean result (the value is what JSON carries)."""

    #: two swarm members (or two robots) came closer than the scenario's safety threshold
    NEAR_COLLISION = "near_collision"
    #: steady-state T or J error over its documented limit
    REGULATION_MISSED = "regulation_missed"
    #: the swarm centre (or a robot) off its path in the steady window by more than the limit
    TRACKING_MISSED = "tracking_missed"
    #: steps at which the saturated allocation (146) was infeasible (best effort used)
    BEST_EFFORT = "best_effort"
    #: an optimiser or solver stopped without converging (IPOPT, least squares, a probe)
    SOLVER_NOT_CONVERGED = "solver_not_converged"
    #: a fit whose parameters are not identifiable from the data (standard errors, correlations)
    UNIDENTIFIABLE = "unidentifiable"
    #: the data a fit was given has a problem (dropped frames, outliers, a quantised channel, ...)
    DATA_QUALITY = "data_quality"
    #: robots at their voltage limit for a large share of the run
    ACTUATOR_SATURATED = "actuator_saturated"
    #: the singularity guard (178) of the low-level controller fired
    SINGULARITY_GUARD = "singularity_guard"
    #: the run did not reach its end (diverged, or a bound violated)
    INCOMPLETE = "incomplete"


@dataclass(frozen=True)
class RunWarning:
    """One cause of a finished run not being clean."""

    code: WarningCode
    message: str

    def __post_init__(self):
        object.__setattr__(self, "code", WarningCode(self.code))

    def to_dict(self) -> dict:
        return {"code": self.code.value, "message": self.message}

    @classmethod
    def from_dict(cls, d: dict) -> "RunWarning":
        return cls(WarningCode(d["code"]), str(d["message"]))

    def line(self, verb: str) -> str:
        """The stderr line: ``workbench VERB: warning [code]: message``."""
        from workbench.errors import one_line

        return f"workbench {verb}: warning [{self.code.value}]: {one_line(self.message)}"


def warnings_document(warnings: Iterable[RunWarning]) -> list[dict]:
    """The ``"warnings"`` entry of a result's JSON."""
    return [w.to_dict() for w in warnings]


__all__ = ["WarningCode", "RunWarning", "warnings_document"]
