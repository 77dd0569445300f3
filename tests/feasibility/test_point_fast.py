"""One grid point of the map, interpreted and short, in the fast tier (issue 20).

Every map test of this directory runs JIT maps in a subprocess and is ``slow``
(tests/feasibility/test_acceptance.py holds the thesis-grid checks); this is their short variant:
one point (T, J) = (5, 5) of thesis-3.4 with ``simulation.t_final`` = 0.4 s (steady window
[0.2, 0.4] s), resolution 5 and tolerance 1 (refinement and bisection), computed in this process by
``compute_point`` (no worker, no compiler), so that ``feasibility/point.py`` runs in the fast tier.
What the readings must satisfy holds at any horizon: the chain of bounds, the scan's readings
read off its own probes, and the bisection landing where the scan says the feasible set starts.
"""

import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.config.settings import Compile
from workbench.feasibility import FeasibilitySettings, compute_point
from workbench.feasibility.point import OK
from workbench.feasibility.settings import Method

RESOLUTION, TOLERANCE = 5.0, 1.0


@pytest.fixture(scope="module")
def points():
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.4})
    out = {}
    for method in (Method.SCAN, Method.BISECTION):
        settings = FeasibilitySettings.from_scenario(sc, method=method, resolution=RESOLUTION, tolerance=TOLERANCE,
                                                     compile=Compile.NONE)  # fast tier: no JIT build
        out[method] = compute_point(settings, 5.0, 5.0)
    return out


def test_the_chain_of_bounds(points):
    """u_lp_steady_max ≤ u_sat_min ≤ u_sat_robust ≤ u_pinv_steady_max (the LP floor, the least
    working U, the least U above which all work, the unsaturated run's max |u|)."""
    p = points[Method.SCAN]
    assert p.status is OK and p.method is Method.SCAN
    assert 0 < p.u_lp_steady_max <= p.u_sat_min <= p.u_sat_robust <= p.u_pinv_steady_max + 1e-9
    assert 0 < p.u_sat_min_transient <= p.u_sat_robust_transient
    assert p.n_intervals >= 1 and p.n_runs > 0


def test_the_scans_readings_are_its_probes(points):
    """The readings follow from the probes: the least working U; the U after the last failing one;
    the disjoint runs of working probes; scanned U a resolution apart; each boundary refined to
    the tolerance (1 here: the scan's refinement and the bisection's end)."""
    p = points[Method.SCAN]
    for scan, u_min, u_robust in ((p.scan, p.u_sat_min, p.u_sat_robust),
                                  (p.scan_transient, p.u_sat_min_transient, p.u_sat_robust_transient)):
        vs = sorted(scan.verdicts, key=lambda v: v.U)
        U = np.array([v.U for v in vs])
        ok = np.array([v.feasible for v in vs])
        assert U[ok].min() == u_min
        bad = np.flatnonzero(~ok)
        assert (U[bad[-1] + 1] if bad.size else U[0]) == u_robust
        assert scan.n_intervals == int(np.sum(ok[1:] & ~ok[:-1]) + ok[0])
        scanned = np.sort([v.U for v in vs if v.source == "scan"])
        assert np.allclose(np.diff(scanned), RESOLUTION)
        for i in np.flatnonzero(ok[1:] != ok[:-1]):
            assert U[i + 1] - U[i] <= TOLERANCE + 1e-9
        for v in vs:  # a failing probe says when; a working one never violates
            assert (v.t_violation is None) == v.feasible or v.source == "witness"


def test_the_bisection_lands_where_the_scan_starts(points):
    """The bisection (monotonicity assumed) ends within its tolerance above a boundary of the
    feasible set the scan found: between the scan's u_sat_min (less its refinement) and its
    u_sat_robust (plus the tolerance)."""
    s, b = points[Method.SCAN], points[Method.BISECTION]
    assert b.status is OK and b.method is Method.BISECTION and b.u_sat_robust is None
    assert s.u_sat_min - TOLERANCE - 1e-9 <= b.u_sat_min <= s.u_sat_robust + TOLERANCE + 1e-9
    assert b.u_pinv_steady_max == pytest.approx(s.u_pinv_steady_max, rel=1e-12)  # the same unsaturated run


def test_probe_batches_are_bounded_and_change_no_reading(monkeypatch, points):
    """A scan's probes run PROBE_BATCH members a call at most (memory bounded by the slice, not
    by the number of probes, issue 25); slicing them three at a time gives the same verdicts, bit
    for bit, as the default slices (members of a batch run independently)."""
    from workbench.feasibility import point as P
    from workbench.simulation.engine import Engine

    sizes = []
    original = Engine.run_batch

    def spy(self, state0, k0, k1, bounds_list, **kw):
        sizes.append(len(list(bounds_list)))
        return original(self, state0, k0, k1, bounds_list, **kw)

    monkeypatch.setattr(Engine, "run_batch", spy)
    monkeypatch.setattr(P, "PROBE_BATCH", 3)
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.4})
    settings = FeasibilitySettings.from_scenario(sc, method=Method.SCAN, resolution=RESOLUTION, tolerance=TOLERANCE,
                                                 compile=Compile.NONE)
    sliced = compute_point(settings, 5.0, 5.0)
    assert sizes and max(sizes) <= 3 and any(n == 3 for n in sizes)
    ref = points[Method.SCAN]
    for a, b in ((ref.scan, sliced.scan), (ref.scan_transient, sliced.scan_transient)):
        assert [(v.U, v.feasible, v.t_violation, v.u_used) for v in a.verdicts] == \
               [(v.U, v.feasible, v.t_violation, v.u_used) for v in b.verdicts]
    assert (sliced.u_sat_min, sliced.u_sat_robust) == (ref.u_sat_min, ref.u_sat_robust)
