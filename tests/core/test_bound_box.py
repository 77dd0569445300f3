"""Asymmetric and per-agent bounds of (146) from the scenario's [allocation] table (issue 8):
``u_min`` / ``u_max`` as 1, M (per agent) or N (per input) values, validated through InputError,
used by ``simulate`` and ``feasibility``; a CLI shape that contradicts the file's is refused."""

import subprocess
import sys

import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.errors import InputError

SAT = {"allocation.method": "saturated"}


def test_scalar_per_agent_and_per_input_values():
    a = load_scenario("thesis-3.4", {**SAT, "allocation.u_max": 20.0}).allocation
    assert not a.shaped and a.u_max == 20.0  # the thesis's ±u_max, unchanged
    a = load_scenario("thesis-3.4", {**SAT, "allocation.u_max": [20, 25, 30, 20, 25, 30]}).allocation
    assert a.shaped and a.upper[:4] == (20.0, 20.0, 25.0, 25.0) and a.lower == tuple(-v for v in a.upper)
    per_input = list(np.arange(1.0, 13.0))
    a = load_scenario("thesis-3.4", {**SAT, "allocation.u_max": per_input, "allocation.u_min": -2.0}).allocation
    assert a.upper == tuple(per_input) and a.lower == (-2.0,) * 12 and a.u_max == 12.0


@pytest.mark.parametrize("ov, key, text", [
    ({"allocation.u_max": [1.0] * 5}, "allocation.u_max", "expected 1, 6 (per agent) or 12 (per input) values, got 5"),
    ({"allocation.u_max": [20, 20, 20, 20, 20, 0.5], "allocation.u_min": [-1, -1, -1, -1, -1, 1]}, "allocation.u_min",
     "u_min > u_max at input 11 (agent 6, axis 1): 1 > 0.5"),
    ({"allocation.u_max": 2.0, "allocation.u_min": 3.0}, "allocation.u_min", "3 > 2"),
    ({"allocation.u_max": [20.0, float("nan"), 1, 1, 1, 1]}, "allocation.u_max[2]", "nan"),
    ({"allocation.u_max": [20.0, float("inf"), 1, 1, 1, 1]}, "allocation.u_max[2]", "finite"),
    ({"allocation.u_max": 20.0, "allocation.u_min": float("-inf")}, "allocation.u_min", "finite"),
    ({"allocation.u_min": -1.0}, "allocation.u_max", "required with allocation.u_min"),
    ({"allocation.u_max": "wide"}, "allocation.u_max", "expected a number"),
])
def test_bad_boxes_name_the_key(ov, key, text):
    with pytest.raises(InputError) as e:
        load_scenario("thesis-3.4", {**SAT, **ov})
    assert e.value.key == key and text in str(e.value)


def test_simulate_runs_the_box():
    """The closed loop keeps every input inside its own [u_min_i, u_max_i], and the box binds."""
    from workbench.systems.closed_loop import ClosedLoop

    upper = [8.0, 40.0, 40.0, 40.0, 40.0, 40.0]  # agent 1 tighter, per agent
    sc = load_scenario("thesis-3.4", {**SAT, "simulation.t_final": 0.2, "allocation.u_max": upper,
                                      "allocation.u_min": -5.0})
    loop = ClosedLoop(sc)
    traj = loop.engine.run_window(loop.engine.initial_state(loop.initial_state()), 0, 200, loop.bounds)
    u = traj.u
    lo, hi = np.full(12, -5.0), np.repeat(upper, 2)
    assert np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9)
    assert np.isclose(u.min(), -5.0, atol=1e-9)  # the asymmetric lower side is active
    assert np.isclose(u[:, :2].max(), 8.0, atol=1e-9)  # and agent 1's own upper bound
    assert u[:, 2:].max() > 8.0 + 1.0  # the others are not held to agent 1's


def _cli(*args):
    p = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, timeout=120)
    return p.returncode, p.stdout, p.stderr


@pytest.mark.slow  # three CLI subprocesses
def test_cli_refuses_bad_and_contradicting_boxes(tmp_path):
    rc, out, err = _cli("simulate", "--set", "allocation.method=saturated", "--set", "allocation.u_max=[1,2,3]",
                        "--out", str(tmp_path / "a"))
    assert rc == 2 and err.strip().splitlines()[-1].startswith("workbench simulate: error: allocation.u_max:")
    assert not (tmp_path / "a").exists()
    rc, out, err = _cli("simulate", "--set", "allocation.u_max=[20,25,30,20,25,30]", "--u-max", "10",
                        "--out", str(tmp_path / "b"))
    assert rc == 2 and "workbench simulate: error: --u-max:" in err and "contradicts" in err
    assert not (tmp_path / "b").exists() and "Traceback" not in err
    rc, out, err = _cli("feasibility", "--grid", "--T", "5", "--J", "5", "--set", "allocation.u_max=[20,20,20,20,20,20]",
                        "--set", "allocation.u_min=-10", "--shape-lower", "-1", "--out", str(tmp_path / "c"))
    assert rc == 2 and "workbench feasibility: error: --shape-lower:" in err and "contradict" in err
    assert not (tmp_path / "c").exists()


def test_feasibility_takes_the_scenario_box_as_its_shape():
    from workbench.feasibility import FeasibilitySettings
    from workbench.feasibility.settings import BoundShape

    sc = load_scenario("thesis-3.4", {"allocation.u_max": [20, 20, 20, 20, 20, 40], "allocation.u_min": -10.0})
    s = FeasibilitySettings.from_scenario(sc)
    lo, hi = s.shape.arrays(12, 2)
    np.testing.assert_array_equal(lo, np.full(12, -0.25))
    np.testing.assert_array_equal(hi, np.r_[np.full(10, 0.5), 1.0, 1.0])  # U = 40 is the file's box
    # the same box from the CLI, up to scale, is no contradiction; another one is
    same = BoundShape((-0.5,), tuple([1.0] * 5 + [2.0]))
    assert FeasibilitySettings.from_scenario(sc, shape=same).shape == same
    with pytest.raises(InputError) as e:
        FeasibilitySettings.from_scenario(sc, shape=BoundShape((-1.0,), (1.0,)))
    assert e.value.key == "--shape-lower"
    # a uniform ±u_max written as a box is the thesis's symmetric shape (the witness shortcut stays on)
    sym = load_scenario("thesis-3.4", {"allocation.u_max": 30.0, "allocation.u_min": -30.0})
    assert FeasibilitySettings.from_scenario(sym).shape.symmetric
    # a box that does not contain 0 cannot be scaled by U
    with pytest.raises(InputError) as e:
        FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"allocation.u_max": 30.0,
                                                                       "allocation.u_min": 1.0}))
    assert e.value.key == "allocation.u_min"
