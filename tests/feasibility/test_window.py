"""The feasibility probes are engine windows: the verdict and the LP bounds they give.

1 s horizons: these check identities, not the map.
"""

import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.feasibility import probe_feasible
from workbench.feasibility.window import lp_max, lp_upper_bounds
from workbench.simulation.engine import BoundSchedule
from workbench.systems.closed_loop import ClosedLoop


@pytest.fixture(scope="module")
def loop15():
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 1.0, "allocation.method": "saturated",
                                      "allocation.u_max": 15.0})
    return ClosedLoop(sc)


def test_probe_window_is_the_closed_loop_run(loop15):
    ref = loop15.run()
    e, n = loop15.engine, loop15.scenario.simulation.n_steps
    w = e.run_window(e.initial_state(loop15.initial_state()), 0, n, BoundSchedule.symmetric(15.0, e.N),
                     record_virtual=True)
    assert len(w.log.t) == n
    np.testing.assert_allclose(w.log.u_inf, ref.step_u_inf, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w.z_end[:12], ref.x[-1].ravel(), rtol=1e-12, atol=1e-12)
    assert w.B.shape == (n, 4, 12) and w.nu.shape == (n, 4)


def test_lp_bounds_are_upper_bounds_of_u_lp(loop15):
    """max|u| of a step that met ν bounds u_lp there from above; u_lp itself ≤ U at feasible steps."""
    from workbench.allocation.linf import u_lp

    e, n = loop15.engine, 300
    w = e.run_window(e.initial_state(loop15.initial_state()), 0, n, BoundSchedule.symmetric(40.0, e.N),
                     record_virtual=True)
    assert probe_feasible(w, 1e-6)
    ub = lp_upper_bounds(w, 1e-6)
    for k in range(0, n, 37):
        assert u_lp(w.B[k], w.nu[k]) <= ub[k] + 1e-9
    assert lp_max(w, 1e-6) <= w.log.u_inf.max() * (1 + 1e-4) + 1e-9


def test_infeasible_probe(loop15):
    e, n = loop15.engine, loop15.scenario.simulation.n_steps
    w = e.run_window(e.initial_state(loop15.initial_state()), 0, n, BoundSchedule.symmetric(5.0, e.N),
                     stop_on_infeasible=True)
    assert not probe_feasible(w, 1e-6) and w.first_violation is not None and len(w.log.t) < n
