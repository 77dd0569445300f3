"""What a design produced: how each IPOPT start ended, the predictions, the result; the schedule CSV.

:class:`SolverStatus` and :class:`StartReport` record each start of :func:`~.solver.design_experiment`;
:class:`Prediction` holds the predicted standard errors and correlations of a set of experiments
(:func:`~.fisher.predict`); :class:`DesignResult` the designed schedule with its prediction and
the baseline's (its ``to_dict()`` is the ``--json`` document); :func:`write_schedule` writes the
schedule as CSV for ``generate-data --schedule``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from workbench.identification.design.options import DesignOptions
from workbench.identification.experiments import Schedule
from workbench.run_warnings import RunWarning, WarningCode


class SolverStatus(str, enum.Enum):
    """How an IPOPT start ended (the value is what JSON carries; ``ipopt_status`` keeps IPOPT's own)."""

    CONVERGED = "converged"               #: Solve_Succeeded
    ACCEPTABLE = "acceptable"             #: Solved_To_Acceptable_Level (IPOPT's acceptable tolerances)
    MAX_ITERATIONS = "max_iterations"     #: Maximum_Iterations_Exceeded
    INFEASIBLE = "infeasible"             #: Infeasible_Problem_Detected, restoration failed
    INTERRUPTED = "interrupted"           #: User_Requested_Stop (SIGINT/SIGTERM): never a result
    FAILED = "failed"                     #: any other end (numerical trouble, evaluation errors, ...)

    @property
    def converged(self) -> bool:
        return self in (SolverStatus.CONVERGED, SolverStatus.ACCEPTABLE)

    @classmethod
    def from_ipopt(cls, status: str) -> "SolverStatus":
        return {"Solve_Succeeded": cls.CONVERGED, "Solved_To_Acceptable_Level": cls.ACCEPTABLE,
                "Maximum_Iterations_Exceeded": cls.MAX_ITERATIONS,
                "Infeasible_Problem_Detected": cls.INFEASIBLE, "Restoration_Failed": cls.INFEASIBLE,
                "User_Requested_Stop": cls.INTERRUPTED}.get(str(status), cls.FAILED)


@dataclass(frozen=True)
class StartReport:
    """One IPOPT start: its status, IPOPT's own status string, iterations, the design model's
    ``log det`` at its end, its worst constraint value (``<= 1e-6``: feasible) and its time."""

    start: int
    status: SolverStatus
    ipopt_status: str
    iterations: int
    log_det: float
    max_constraint: float
    seconds: float

    @property
    def feasible(self) -> bool:
        return self.max_constraint <= 1e-6

    def to_dict(self) -> dict:
        return {"start": self.start, "status": self.status.value, "ipopt_status": self.ipopt_status,
                "iterations": self.iterations, "log_det": _finite_or_none(self.log_det),
                "max_constraint": _finite_or_none(self.max_constraint), "feasible": self.feasible,
                "seconds": round(self.seconds, 3)}


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class Prediction:
    """Predicted standard errors and correlation of the parameters for one experiment set."""

    names: tuple
    values: tuple
    std_error: dict
    correlation: tuple
    log_det: float

    @property
    def max_abs_correlation(self) -> float:
        c = np.array(self.correlation)
        off = np.abs(c[~np.eye(len(c), dtype=bool)])
        return float(off.max()) if off.size else 0.0

    def to_dict(self) -> dict:
        return {"names": list(self.names), "std_error": {n: _finite_or_none(v) for n, v in self.std_error.items()},
                "correlation": [list(r) for r in self.correlation]}

    def __repr__(self) -> str:
        from workbench.results import format_number

        se = ", ".join(f"{n} {format_number(self.std_error.get(n), '.3g')}" for n in self.names)
        return (f"Prediction: standard errors {se}; max |correlation| {self.max_abs_correlation:.3f}; "
                f"log det {format_number(self.log_det)}")


@dataclass(frozen=True)
class DesignResult:
    """The designed schedule, its prediction and the baseline's, and how the optimiser ended:
    every start (:class:`StartReport`) and the one whose levels were kept (``chosen``)."""

    schedule: Schedule
    predicted: Prediction
    baseline: Prediction
    baseline_experiments: tuple
    options: DesignOptions
    starts: tuple
    chosen: int

    @property
    def status(self) -> SolverStatus:
        """The overall status: that of the start whose levels were kept."""
        return self.starts[self.chosen].status

    def _rows(self) -> list:
        from workbench.results import format_number as f

        o, s = self.options, self.starts[self.chosen]
        rows = [("model", o.model.value),
                ("status", f"{self.status.value} ({s.ipopt_status}, {s.iterations} iterations; "
                           f"start {s.start + 1} of {len(self.starts)})"),
                ("schedule", f"{len(self.schedule.levels)} levels over {self.schedule.duration:g} s, "
                             f"|U| ≤ {o.u_max:g} V, {o.rate:g} Hz"),
                ("log det (design / baseline)", f"{f(self.predicted.log_det)} / {f(self.baseline.log_det)}"),
                ("max |correlation| (design / baseline)", f"{self.predicted.max_abs_correlation:.3f} / "
                                                          f"{self.baseline.max_abs_correlation:.3f}")]
        rows += [(f"std error {n} (design / baseline)", f"{f(self.predicted.std_error.get(n), '.3g')} / "
                                                        f"{f(self.baseline.std_error.get(n), '.3g')}")
                 for n in self.predicted.names]
        return rows

    def __repr__(self) -> str:
        from workbench.results import text_summary

        rows = self._rows()
        return text_summary(f"DesignResult {rows[0][1]}: {rows[1][1]}", [f"{k}: {v}" for k, v in rows[2:]]
                            + [f"{len(self.warnings)} warning(s); schedule.rows(), to_dict()"])

    def _repr_html_(self) -> str:
        from workbench.results import html_table

        return html_table(self._rows(), caption="designed experiment (D-optimal)")

    @property
    def solver_status(self) -> str:
        """IPOPT's own status string of the kept start."""
        return self.starts[self.chosen].ipopt_status

    @property
    def warnings(self) -> tuple:
        """A :data:`~workbench.run_warnings.WarningCode.SOLVER_NOT_CONVERGED` warning when the kept
        levels are not a converged optimum."""
        if self.status.converged:
            return ()
        s = self.starts[self.chosen]
        return (RunWarning(WarningCode.SOLVER_NOT_CONVERGED,
                           f"IPOPT did not converge on any of {len(self.starts)} start(s): the schedule is the "
                           f"end of start {s.start + 1} (JSON start {s.start}), feasible but not shown optimal "
                           f"({s.ipopt_status} after {s.iterations} iterations, max_iter {self.options.max_iter})"),)

    def to_dict(self) -> dict:
        """The ``--json`` document: schedule, predictions, the criterion, the solver, every setting
        and the warnings."""
        from workbench.run_warnings import warnings_document

        def pred(p):
            return {**p.to_dict(), "log_det": _finite_or_none(p.log_det)}

        crit = {"name": "log_det", "definition": "log det of the nuisance-reduced Fisher information of the relative "
                "parameters p/|p_prior| (identification model, sigma_c-weighted), per unit noise as given",
                "design": _finite_or_none(self.predicted.log_det), "baseline": _finite_or_none(self.baseline.log_det)}
        solver = {"status": self.status.value, "converged": self.status.converged, "ipopt_status": self.solver_status,
                  "iterations": self.starts[self.chosen].iterations, "chosen_start": self.starts[self.chosen].start,
                  "starts": [s.to_dict() for s in self.starts]}
        return {"schedule": self.schedule.rows(), "predicted": pred(self.predicted), "baseline": pred(self.baseline),
                "criterion": crit, "solver": solver, "settings": self.options.to_dict(),
                "warnings": warnings_document(self.warnings)}


def write_schedule(schedule: Schedule, path) -> None:
    """The schedule as CSV (``t,U`` or ``t,U_R,U_L``), the last row ending it with the input off."""
    import pandas as pd

    from workbench.identification.experiments import SCHEDULE_COLUMNS
    from workbench.io import atomic_write_csv

    cols = ("t",) + SCHEDULE_COLUMNS[schedule.model]
    atomic_write_csv(path, pd.DataFrame(schedule.rows(), columns=list(cols)))
