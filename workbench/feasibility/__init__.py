"""The feasibility map of Section 3.5: the least symmetric saturation u_sat_min(T_des, J_des).

Public API:

- :func:`run_grid` — the map over a grid, durable and resumable, on a process pool or Dask;
- :func:`compute_point` — one grid point;
- :func:`parse_spec` — ``start:stop:count`` or comma lists;
- :func:`fit_planes` — the tight, least-squares and thesis planes (150);
- :func:`read_results` — rows of a ``feasibility.csv``;
- :class:`FeasibilitySettings`, :class:`PointResult`, :class:`GridRun`; the enums of a point's
  ``status`` and ``method``, :class:`PointStatus` and :class:`Method`.

Definitions and the algorithm are in ``docs/feasibility.md``.
"""

from workbench.feasibility.bracket import Bracket, BisectionOutcome, bisect
from workbench.feasibility.fit import THESIS, fit_planes
from workbench.feasibility.grid import GridRun, fit_results, run_grid
from workbench.feasibility.point import PointResult, PointStatus, compute_point, point_scenario
from workbench.feasibility.settings import FeasibilitySettings, Method
from workbench.feasibility.spec import parse_spec
from workbench.feasibility.store import COLUMNS, read_results
from workbench.feasibility.window import lp_max, probe_feasible

__all__ = [
    "Bracket", "BisectionOutcome", "bisect", "THESIS", "fit_planes", "GridRun", "fit_results", "run_grid",
    "PointResult", "PointStatus", "compute_point", "point_scenario", "FeasibilitySettings", "Method", "parse_spec",
    "COLUMNS",
    "read_results", "lp_max", "probe_feasible",
]
