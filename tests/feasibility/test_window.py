"""The window runner is step for step the core's closed loop, and the witness claim holds.

1 s horizons: these check identities, not the map.
"""

import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.feasibility import WindowRunner
from workbench.simulation.closed_loop import ClosedLoop


@pytest.fixture(scope="module")
def loop15():
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 1.0, "allocation.method": "saturated",
                                      "allocation.u_max": 15.0})
    return ClosedLoop(sc)


def test_window_run_equals_closed_loop_run(loop15):
    ref = loop15.run()
    n = loop15.scenario.simulation.n_steps
    w = WindowRunner(loop15).run(loop15.initial_state(), 0, n, 15.0, 1e-6, stop_on_violation=False, record=True)
    assert w.steps_run == n
    assert np.allclose(w.u_inf, ref.step_u_inf, rtol=1e-9, atol=1e-12)
    assert np.allclose(w.z_end[:12], ref.x[-1].ravel(), rtol=1e-9, atol=1e-12)


def test_stops_at_first_violation(loop15):
    n = loop15.scenario.simulation.n_steps
    w = WindowRunner(loop15).run(loop15.initial_state(), 0, n, 5.0, 1e-6, stop_on_violation=True)
    assert not w.feasible and w.steps_run < n and w.first_violation_t is not None


def test_run_at_the_witness_is_the_same_run(loop15):
    """A feasible run at U that used at most m = max|u| < U is the run at m (bracket.py's witness)."""
    n = loop15.scenario.simulation.n_steps
    runner = WindowRunner(loop15)
    a = runner.run(loop15.initial_state(), 0, n, 40.0, 1e-6, stop_on_violation=False, record=True)
    assert a.feasible
    b = runner.run(loop15.initial_state(), 0, n, a.u_inf_max, 1e-6, stop_on_violation=False, record=True)
    assert b.feasible
    assert np.allclose(a.u_inf, b.u_inf, rtol=1e-7) and np.allclose(a.z_end, b.z_end, rtol=1e-7)
