"""The scan against an independent closed loop (tests/feasibility/independent.py: numpy RK4, its own
controller formulas, its own dual-Newton QP and its own LP), at (5, 5) on the 8 s horizon.

- u_pinv_steady_max: exact (1e-6 relative): the same (145) run;
- u_lp: the workbench's facet enumeration (linf.u_lp_many) against the independent primal LP at
  instants of the independent (145) run (1e-6), and u_lp_steady_max along the run at u_sat_min (1e-4);
- the scan's intervals: the independent loop's verdict at both probes of every boundary of the
  workbench's steady scan (the last failing and the first working U of each interval, ≤ 0.025 apart);
- u_sat_min to 5 %: the independent loop works at the workbench's u_sat_min and fails at 5 % below it
  unless the workbench's own scan has a working probe within its resolution of that U.
"""

import math

import numpy as np
import pytest

from tests.feasibility import independent as ind
from tests.feasibility.conftest import RESOLUTION, T_FINAL
from workbench.allocation.linf import u_lp_many
from workbench.config.scenario import load_scenario
from workbench.feasibility.store import point_filename, read_point_scan

POINT = (5.0, 5.0)


@pytest.fixture(scope="module")
def setup(grid):
    T, J = POINT
    sc = load_scenario("thesis-3.4", {"targets.T_des": T, "targets.J_des": J, "simulation.t_final": T_FINAL})
    sw = ind.IndependentSwarm(sc)
    x, v, k_ss, n = ind.steady_start(sw)
    row = grid[2][POINT]
    scan = sorted(read_point_scan(grid[0] / "points" / point_filename(T, J))["steady"], key=lambda r: r["U"])
    return sw, x, v, k_ss, n, row, scan


def test_u_pinv_and_u_lp(setup):
    sw, x, v, k_ss, n, row, _ = setup
    r = ind.run(sw, x, v, k_ss, n, math.inf, record=True)
    assert r.ok
    assert math.isclose(r.umax, float(row["u_pinv_steady_max"]), rel_tol=1e-6)
    picks = list(range(0, len(r.rec), 250))
    Bs = np.array([r.rec[i][0] for i in picks])
    nus = np.array([r.rec[i][1] for i in picks])
    ours = u_lp_many(Bs, nus)
    theirs = np.array([ind.u_lp_primal(B, nu) for B, nu in zip(Bs, nus)])
    np.testing.assert_allclose(ours, theirs, rtol=1e-6)


def test_u_lp_steady_max_along_the_run_at_u_sat_min(setup):
    sw, x, v, k_ss, n, row, _ = setup
    U = float(row["u_sat_min"])
    r = ind.run(sw, x, v, k_ss, n, U, record=True)
    assert r.ok  # the independent loop works at the workbench's u_sat_min
    assert math.isclose(ind.lp_max(r.rec), float(row["u_lp_steady_max"]), rel_tol=1e-4)


def _boundaries(scan):
    return [(a, b) for a, b in zip(scan, scan[1:]) if a["feasible"] != b["feasible"]]


def test_the_scans_boundaries(setup):
    """The boundary that sets u_sat_min (the last failing probe below it and the first working
    one, ≤ the tolerance apart) and the one that sets u_sat_robust, by the independent loop (each
    probe an 8 s run of it, about 10 s: the other boundaries, when there are more, are the scan's
    own and covered by tests/feasibility/test_scan.py)."""
    sw, x, v, k_ss, n, row, scan = setup
    pairs = _boundaries(scan)
    assert pairs and int(row["n_intervals"]) >= 1
    u_min, u_rob = float(row["u_sat_min"]), float(row["u_sat_robust"])
    headline = [(a, b) for a, b in pairs if b["U"] in (u_min, u_rob) and b["feasible"]]
    assert headline and headline[0][1]["U"] == u_min, (pairs, u_min)
    for a, b in headline:
        for probe in (a, b):
            r = ind.run(sw, x, v, k_ss, n, probe["U"])
            assert r.ok == probe["feasible"], probe
            if not r.ok:
                assert math.isclose(r.violation * sw.dt, probe["t_violation"], abs_tol=2e-3), probe


def test_u_sat_min_to_five_percent(setup):
    sw, x, v, k_ss, n, row, scan = setup
    u = float(row["u_sat_min"])
    below = 0.95 * u
    near = [s for s in scan if abs(s["U"] - below) <= RESOLUTION]
    if any(s["feasible"] for s in near):  # the workbench itself has a working probe there: not a 5 % claim
        pytest.skip("a working probe lies within the resolution of 0.95·u_sat_min")
    assert not ind.run(sw, x, v, k_ss, n, below).ok
