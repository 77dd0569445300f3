"""The per-step log, by name: one record from which the step Function's ``log`` output, the Python
reference path's log column, :class:`StepLog` and the lane kernels' C (``NLOG``) take their layout.

Every step logs one column of :data:`LOG_FIELDS`: the allocation's rows
(:data:`ALLOCATION_LOG_FIELDS`), then the closest approach of each group of
:data:`workbench.simulation.separation.GROUPS` (``[d_min, i, j]``, NaN where the system has none).
Code reads a row by its name, :class:`LogRow` (``logs[LogRow.NU_NORM]``), and builds a column from
named values (:func:`allocation_column`), never by its number.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from workbench.simulation import separation

#: rows of the per-step log of the allocation, in order
ALLOCATION_LOG_FIELDS = ("residual", "u_inf", "active", "feasible", "iterations", "nu_norm", "kept")
#: rows of the per-step log, in order: the allocation's, then the closest approach of each group
LOG_FIELDS = ALLOCATION_LOG_FIELDS + ("min_distance", "min_i", "min_j",
                                      "robot_min_distance", "robot_min_i", "robot_min_j")
#: a row of the log by its name: ``LogRow.NU_NORM`` is the row of ``nu_norm``
LogRow = IntEnum("LogRow", [name.upper() for name in LOG_FIELDS], start=0)
#: rows of the log (the C side's ``NLOG``)
N_LOG = len(LOG_FIELDS)
#: rows of the allocation's part of the log
N_ALLOCATION_LOG = len(ALLOCATION_LOG_FIELDS)
#: the closest approach's part is the layout of separation_function
SEPARATION_ROWS = slice(N_ALLOCATION_LOG, N_LOG)
if N_LOG - N_ALLOCATION_LOG != separation.SIZE:
    raise ImportError("the step log's closest-approach rows do not match workbench.simulation.separation")


def allocation_column(**values) -> list:
    """The allocation's rows of one step's log, in the record's order, from values named by
    :data:`ALLOCATION_LOG_FIELDS` (numbers or symbols; every field must be given)."""
    missing = set(ALLOCATION_LOG_FIELDS) - set(values)
    unknown = set(values) - set(ALLOCATION_LOG_FIELDS)
    if missing or unknown:
        raise TypeError(f"allocation log: missing {sorted(missing)}, unknown {sorted(unknown)}")
    return [values[name] for name in ALLOCATION_LOG_FIELDS]


@dataclass(frozen=True)
class StepLog:
    """The log of every step of a window (arrays of length K): the allocation and the closest
    approach.

    ``residual`` ‖Bu − ν‖, ``u_inf`` max|u|, ``active`` bounds within 1e-9 relative,
    ``feasible`` whether (146) itself was solved (False: best effort), ``iterations`` of the
    allocator, ``nu_norm`` ‖ν‖, ``kept`` whether u is (145) itself (the pseudo-inverse lay in the
    box and met ν, so the allocator kept it: the step is then the same for every box containing
    that u -- the prefix argument of the feasibility scan).

    ``min_distance`` the smallest distance between two of the swarm's members at the state the
    step starts from (before its reset), ``min_pair`` (K, 2) that pair (0-based, i < j); the same
    for the robots of Chapter 5 (``robot_min_distance``, ``robot_min_pair``).  NaN for a group the
    system does not have (:mod:`workbench.simulation.separation`).
    """

    t: np.ndarray
    residual: np.ndarray
    u_inf: np.ndarray
    active: np.ndarray
    feasible: np.ndarray
    iterations: np.ndarray
    nu_norm: np.ndarray
    kept: np.ndarray
    min_distance: np.ndarray | None = None
    min_pair: np.ndarray | None = None
    robot_min_distance: np.ndarray | None = None
    robot_min_pair: np.ndarray | None = None

    @classmethod
    def from_matrix(cls, t: np.ndarray, m: np.ndarray) -> "StepLog":
        """From the log's matrix (:data:`N_LOG` rows, one column a step)."""
        m = np.asarray(m, float).reshape(N_LOG, -1)
        R = LogRow
        return cls(np.asarray(t, float), m[R.RESIDUAL], m[R.U_INF], m[R.ACTIVE].astype(int), m[R.FEASIBLE] > 0.5,
                   m[R.ITERATIONS].astype(int), m[R.NU_NORM], m[R.KEPT] > 0.5,
                   m[R.MIN_DISTANCE], m[R.MIN_I : R.MIN_J + 1].T,
                   m[R.ROBOT_MIN_DISTANCE], m[R.ROBOT_MIN_I : R.ROBOT_MIN_J + 1].T)

    def closest(self, group: str = "members"):
        """``(d_min, pair (i, j) 0-based, t)`` of the closest approach over the window's steps, of a
        group of :data:`~workbench.simulation.separation.GROUPS`; None without steps or values."""
        d, pair = (self.min_distance, self.min_pair) if group == "members" else \
            (self.robot_min_distance, self.robot_min_pair)
        if d is None or not d.size or not np.isfinite(d).any():
            return None
        k = int(np.nanargmin(d))
        return float(d[k]), (int(pair[k, 0]), int(pair[k, 1])), float(self.t[k])

    @property
    def best_effort_steps(self) -> int:
        return int(np.count_nonzero(~self.feasible))

    def met(self, rtol: float) -> np.ndarray:
        """Steps that met ν: ‖Bu − ν‖ ≤ rtol·‖ν‖ (all finite)."""
        return met(self.residual, self.nu_norm, rtol)


def met(residual, nu_norm, rtol: float):
    """Steps that met ν: ‖Bu − ν‖ ≤ rtol·‖ν‖ (all finite)."""
    return np.isfinite(residual) & (residual <= rtol * nu_norm)


__all__ = ["ALLOCATION_LOG_FIELDS", "LOG_FIELDS", "LogRow", "N_LOG", "N_ALLOCATION_LOG", "SEPARATION_ROWS",
           "StepLog", "allocation_column", "met"]
