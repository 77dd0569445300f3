"""Closed loop: saturated vs pseudo-inverse, divergence handling, n = 3, sgn switching."""

import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.status import RunStatus
from workbench.systems.closed_loop import ClosedLoop


def _short(**over):
    base = {"simulation.t_final": 4.0}
    base.update(over)
    return load_scenario("thesis-3.4", base)


def test_saturated_with_loose_bound_equals_pinv():
    """When ±U never binds, (146) has the solution (145): both runs coincide."""
    a = ClosedLoop(_short()).run()
    b = ClosedLoop(_short(**{"allocation.method": "saturated", "allocation.u_max": 1e3})).run()
    np.testing.assert_allclose(a.x, b.x, atol=1e-7)


@pytest.mark.slow  # a saturated run of the dual solver (~3 s); test_step_allocators checks a saturated closed loop fast
def test_saturated_bound_holds_and_residual_logged():
    r = ClosedLoop(_short(**{"allocation.method": "saturated", "allocation.u_max": 5.0})).run()
    assert r.completed
    assert np.abs(r.u).max() <= 5.0
    assert np.nanmax(r.step_u_inf) <= 5.0
    assert np.nanmax(r.step_residual) > 1.0  # ±5 is far below the minimum allowable value (Fig. 13)
    assert r.best_effort_steps > 0
    assert r.step_active_bounds.max() > 0


def test_two_stage_limits():
    r = ClosedLoop(_short(**{"allocation.method": "saturated", "allocation.u_max": 30.0,
                             "allocation.u_max_transient": 8.0, "allocation.t_transient": 1.0})).run()
    early = r.step_t < 1.0
    assert np.nanmax(r.step_u_inf[early]) <= 8.0 + 1e-12
    assert np.nanmax(r.step_u_inf[~early]) <= 30.0 + 1e-12


def test_divergence_stops_with_message_and_keeps_results():
    # finite over the horizon (an input check), too large for the state to stay finite
    sc = _short(**{"agents.disturbance": ["exp(t*354)", "0"], "simulation.t_final": 2.0})
    r = ClosedLoop(sc).run()
    assert r.status is RunStatus.DIVERGED and "non-finite" in r.message
    assert len(r.t) >= 2 and np.all(np.isfinite(r.x))


def test_three_dimensional_swarm():
    """n = 3: the same controllers regulate T and J (dimension-general model)."""
    sc = _short(**{
        "dimension": 3,
        "agents.x0": [[0, 0, 0], [5, 5, 1], [1, 1, -1], [3, -3, 2], [-2, -2, 0], [4, 2, -2]],
        "agents.v0": [[2, 2, 0], [1, 1, 1], [3, -3, 0], [-2, 0, 1], [-5, 5, 0], [8, 8, -1]],
        "agents.disturbance": ["2*sin(t)", "2*sin(t)", "cos(t)"],
        "targets.centre": ["5*cos(t)", "5*sin(t)", "1"],
        "sliding.lambda_c": [2, 2, 2], "sliding.eps_c": [1, 1, 1],
        "agents.beta": 4.0, "simulation.t_final": 8.0,
    })
    r = ClosedLoop(sc).run()
    ss = r.steady_state()
    assert ss["T_rms_rel_error"] < 0.01 and ss["J_rms_rel_error"] < 0.02
    assert r.x.shape[2] == 3


def test_sign_switching_runs_and_regulates():
    r = ClosedLoop(_short(**{"sliding.switching": "sgn", "simulation.t_final": 6.0})).run()
    ss = r.steady_state()
    assert ss["T_rms_rel_error"] < 0.02 and ss["J_rms_rel_error"] < 0.02
