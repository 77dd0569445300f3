"""What Section 3.5's map must show, on the 2×2 grid T, J ∈ {5, 20} (issue 8), by the scan.

Shortened horizon: ``simulation.t_final`` = 8 s, steady-state window [4, 8] s (the second half),
instead of 20 s, and resolution 0.1 (conftest.RESOLUTION; the default is 0.05), to keep this
directory within a few minutes on 2 cores.  Refinement 0.025 (the default).  The full-length,
default-resolution values are in the report.
"""

import math

import numpy as np
import pytest

from tests.feasibility.conftest import RESOLUTION, T_FINAL
from workbench.config.scenario import load_scenario
from workbench.feasibility.store import COLUMNS, POINT_COLUMNS, point_filename, read_point_scan

pytestmark = pytest.mark.slow  # the map fixture (a JIT map in a subprocess) and JIT closed loops


def val(row, key):
    return float(row[key])


def test_outputs(grid):
    out, rows, _, fit, err = grid
    assert tuple(rows[0].keys()) == COLUMNS
    assert len(rows) == 4 and all(r["status"] == "ok" and r["method"] == "scan" for r in rows)
    for name in ("tight", "least_squares", "thesis"):
        assert set(fit[name]) >= {"c0", "c1", "c2", "max_violation"}
        assert set(fit["readings"]["u_sat_robust"][name]) >= {"c0", "c1", "c2", "max_violation"}
    assert (fit["thesis"]["c0"], fit["thesis"]["c1"], fit["thesis"]["c2"]) == (12.0, 1.45, -0.20)
    for f in ("surface.png", "contour.png", "surface_robust.png"):
        assert (out / f).stat().st_size > 0
    for r in rows:
        p = out / "points" / point_filename(val(r, "T_des"), val(r, "J_des"))
        assert p.read_text().splitlines()[0] == ",".join(POINT_COLUMNS)
    assert "4/4 points" in err and "ETA" in err  # progress on stderr


def test_ordering(grid):
    u = grid[2]
    for key in ("u_sat_min", "u_sat_robust"):
        assert val(u[20, 5], key) > val(u[5, 5], key) > val(u[5, 20], key)


def test_chain_of_bounds(grid):
    """u_lp_steady_max ≤ u_sat_min ≤ u_sat_robust ≤ u_pinv_steady_max at every point."""
    for r in grid[1]:
        lp, a, b, p = (val(r, k) for k in ("u_lp_steady_max", "u_sat_min", "u_sat_robust", "u_pinv_steady_max"))
        assert 0 < lp <= a <= b <= p + 1e-9, r
        assert int(r["n_intervals"]) >= 1 and int(r["n_intervals_transient"]) >= 1


def test_readings_are_the_scans(grid):
    """The row's readings follow from the scan in points/T_J.csv: the least working U, and the least
    U above which every probe works; the scan's step is the resolution; refined edges within 0.025."""
    out, rows = grid[0], grid[1]
    for r in rows:
        sc = read_point_scan(out / "points" / point_filename(val(r, "T_des"), val(r, "J_des")))
        for window, kmin, krob, kn in (("steady", "u_sat_min", "u_sat_robust", "n_intervals"),
                                       ("transient", "u_sat_min_transient", "u_sat_robust_transient",
                                        "n_intervals_transient")):
            vs = sorted(sc[window], key=lambda x: x["U"])
            ok = np.array([x["feasible"] for x in vs])
            U = np.array([x["U"] for x in vs])
            assert U[ok].min() == val(r, kmin)
            last_bad = np.flatnonzero(~ok)
            assert (U[last_bad[-1] + 1] if last_bad.size else U[0]) == val(r, krob)
            assert int(r[kn]) == int(np.sum(ok[1:] & ~ok[:-1]) + ok[0])
            scanned = np.sort([x["U"] for x in vs if x["source"] == "scan"])
            assert np.allclose(np.diff(scanned), RESOLUTION)
            for i in np.flatnonzero(ok[1:] != ok[:-1]):  # every boundary refined to 0.025
                assert U[i + 1] - U[i] <= 0.025 + 1e-9


def test_tight_planes(grid):
    _, rows, _, fit, _ = grid
    for key, c in (("u_sat_min", fit["tight"]), ("u_sat_robust", fit["readings"]["u_sat_robust"]["tight"])):
        assert c["c1"] > 0 > c["c2"]
        assert c["max_violation"] <= 1e-9  # zero up to rounding
        for r in rows:
            assert c["c0"] + c["c1"] * val(r, "T_des") + c["c2"] * val(r, "J_des") >= val(r, key) - 1e-9


@pytest.mark.parametrize("T, J", [(5.0, 5.0), (20.0, 5.0), (5.0, 20.0), (20.0, 20.0)])
def test_plain_closed_loop_confirms_the_scan(grid, T, J):
    """20 scanned U drawn from a seed per point, re-run as plain closed loops from t = 0 (the window
    ``ClosedLoop.run`` runs; bounds ±200 before t_ss and ±U after, i.e. ``workbench simulate --u-max U
    --set allocation.u_max_transient=200 --set allocation.t_transient=4``): same classification."""
    from workbench.config.settings import Compile
    from workbench.simulation.engine import BoundSchedule
    from workbench.systems.closed_loop import ClosedLoop

    out = grid[0]
    rows = [x for x in read_point_scan(out / "points" / point_filename(T, J))["steady"] if x["source"] != "witness"]
    rng = np.random.default_rng(int(1000 * T + J))
    ok = [x for x in rows if x["feasible"]]
    bad = [x for x in rows if not x["feasible"]]
    n_bad = min(10, len(bad))  # half failing where the scan has that many, the rest working
    pick = [bad[i] for i in rng.choice(len(bad), n_bad, replace=False)]
    pick += [ok[i] for i in rng.choice(len(ok), 20 - n_bad, replace=False)]
    assert len(pick) == 20
    sc = load_scenario("thesis-3.4", {"targets.T_des": T, "targets.J_des": J, "simulation.t_final": T_FINAL,
                                      "allocation.method": "saturated", "allocation.u_max": 1.0,
                                      "allocation.u_max_transient": 200.0, "allocation.t_transient": T_FINAL / 2})
    loop = ClosedLoop(sc, compile=Compile.JIT)
    e, n, k_ss = loop.engine, sc.simulation.n_steps, int(round(T_FINAL / 2 / sc.simulation.dt))
    for x in pick:
        loop.bounds = BoundSchedule.symmetric(x["U"], e.N, U_transient=200.0, t_switch=T_FINAL / 2)
        traj = e.run_window(e.initial_state(loop.initial_state()), 0, n, loop.bounds)
        met = traj.log.met(1e-6)[k_ss:]
        assert bool(met.all()) == x["feasible"], x
        if not x["feasible"]:  # the same first violation instant
            assert math.isclose(traj.log.t[k_ss:][~met][0], x["t_violation"], abs_tol=1e-9)
