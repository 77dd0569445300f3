"""thesis-5.4 (Section 5.4) meets the issue's targets, and its error is the closed-form forced
response of the linearised WMRs.

Run with (145): it never leaves the box ±50 of Table 15 (asserted), so it is the solution of
(146) at every step -- the check the engine's dual strategy makes per step.
"""

import math

import numpy as np
import pytest

from workbench.config.scenario import read_scenario
from workbench.systems import wmr_swarm as W


@pytest.fixture(scope="module")
def run54():
    raw, name = read_scenario("thesis-5.4", {"allocation.method": "pinv"})
    return W.simulate(W.load(raw, name))


def test_thesis_5_4_targets(run54):
    s = run54.summary()
    assert run54.u_ext_max <= 50.0  # Table 15's box never left: (145) = (146)
    assert max(s["wmr"]["rms_error"]) < 0.2
    assert s["steady_state"]["T_rms_rel_error"] < 0.05 and s["steady_state"]["J_rms_rel_error"] < 0.05
    assert s["wmr"]["singularity_resets"] == 0


def test_thesis_5_4_error_is_the_forced_response(run54):
    # ë + k_d ė + k_p e = -d with d = [sin 2t, sin 2t] (ERRATA 10) and (177): amplitude 1/|4 - 4 + 8i| per
    # axis; the re-synchronisation every T_swarm = 1 s resets e = ė = 0, so the largest error is
    # the forced response's norm, reached within each second
    forced = math.sqrt(2) / abs(complex(4.0 - 4.0, 8.0))
    err = run54.summary()["wmr"]["max_error"]
    assert np.allclose(err, err[0], rtol=1e-3)  # one common disturbance: one common error
    assert err[0] == pytest.approx(forced, rel=0.05)
