"""Gains of (172) from python-control: the poles asked for, and (177) by default (Section 5.2)."""

import numpy as np
import pytest

from workbench.control.gains import A_AXIS, B_AXIS, GainDesign, GainMethod, design_gains


def _closed_loop_poles(g):
    K = np.array([[g.kp[0], g.kd[0]]])
    return np.sort_complex(np.linalg.eigvals(A_AXIS - B_AXIS @ K))


def test_defaults_reproduce_177():
    for method in GainMethod:
        g = design_gains(GainDesign(method))
        assert g.kp == pytest.approx((4.0, 4.0), abs=1e-9) and g.kd == pytest.approx((4.0, 4.0), abs=1e-9), method


@pytest.mark.parametrize("poles", [(-1.0, -3.0), (-2.0, -2.0), (-0.5, -7.0), (-4.0, -4.0)])
def test_place_gives_the_poles(poles):
    g = design_gains(GainDesign(GainMethod.PLACE, poles=poles))
    assert _closed_loop_poles(g) == pytest.approx(np.sort_complex(np.array(poles, complex)), abs=1e-9)
    # s^2 + kd s + kp = (s - p1)(s - p2)
    assert g.kp[0] == pytest.approx(poles[0] * poles[1]) and g.kd[0] == pytest.approx(-(poles[0] + poles[1]))


def test_place_complex_pair():
    poles = (-1 + 2j, -1 - 2j)
    g = design_gains(GainDesign(GainMethod.PLACE, poles=poles))
    assert _closed_loop_poles(g) == pytest.approx(np.sort_complex(np.array(poles)), abs=1e-9)
    assert g.decay_rate == pytest.approx(1.0)


def test_lqr_closed_form():
    # double integrator: k_p = sqrt(q1/r), k_d = sqrt(q2/r + 2 k_p)
    g = design_gains(GainDesign(GainMethod.LQR, Q=(9.0, 1.0), R=1.0))
    assert g.kp[0] == pytest.approx(3.0, rel=1e-9) and g.kd[0] == pytest.approx(np.sqrt(7.0), rel=1e-9)


def test_unstable_poles_refused():
    with pytest.raises(ValueError):
        design_gains(GainDesign(GainMethod.PLACE, poles=(1.0, -2.0)))
