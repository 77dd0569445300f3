"""thesis-3.4-heterogeneous: a disturbance that reaches T (97) and J (101), rejected by (121), (130).

Full length (t_final = 20 s, steady window [10, 20] s): T and J within 2 % RMS of their targets
(the issue's acceptance), while the same disturbance with the controller off changes them by
more than 10 % RMS (the open-loop contrast is in the Section 3.4 study).
"""

import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.status import RunStatus
from workbench.systems.closed_loop import ClosedLoop


def test_disturbances_unequal_and_within_beta():
    s = load_scenario("thesis-3.4-heterogeneous")
    t = np.linspace(0, 20, 2001)
    d = np.array([[e.values(t=t) for e in row] for row in s.agents.disturbance])  # (M, n, K)
    norms = np.linalg.norm(d, axis=1)
    assert (norms.max(axis=1) <= np.asarray(s.agents.beta)).all()  # |d_i| <= beta_i (ERRATA 7)
    assert len({round(float(a), 6) for a in norms.max(axis=1)}) == s.M  # unequal amplitudes
    assert np.ptp(d[:, 0, 0]) > 0.5  # unequal phases at t = 0


@pytest.mark.slow
def test_T_and_J_regulated_within_2_percent():
    r = ClosedLoop(load_scenario("thesis-3.4-heterogeneous")).run()
    ss = r.steady_state()
    assert r.status is RunStatus.COMPLETED
    assert ss["T_rms_rel_error"] < 0.02 and ss["J_rms_rel_error"] < 0.02
    # and the disturbance is really there: the errors are well above the base case's sampling error
    assert ss["T_rms_rel_error"] > 1e-3
