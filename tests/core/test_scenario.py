"""Scenario loading and validation: TOML files, overrides, weights, families."""

import numpy as np
import pytest

from workbench.config.scenario import builtin_names, load_scenario, parse_set_options
from workbench.errors import InputError
from workbench.systems.closed_loop import ClosedLoop

THESIS = load_scenario("thesis-3.4")


def test_builtin_matches_section_3_4_and_tables_11_12():
    s = THESIS
    assert "thesis-3.4" in builtin_names()
    assert s.M == 6 and s.dimension == 2
    assert s.interaction.parameters == {"A": 0.2, "B": 0.2}
    assert s.agents.x0[5] == (4.0, 2.0) and s.agents.v0[5] == (8.0, 8.0)  # Table 11
    assert s.agents.beta == (3.0,) * 6 and max(s.agents.beta) >= 2 * np.sqrt(2)  # ERRATA 7
    assert s.sliding.eta_T == 3.0 and s.sliding.eps_T == 0.5 and s.sliding.eps_J == 0.5  # Table 12
    assert s.simulation.t_final == 20.0 and s.simulation.dt == 1e-3
    assert s.targets.centre[0](np.pi) == pytest.approx(-5.0)
    assert "Table 11" in s.source and "Table 12" in s.source


def test_set_parsing_reads_toml_or_expression():
    ov = parse_set_options(["T_des=40", "dt=5e-4", "agents.m=[1,1,1,1,1,2]", "J_des=5+sin(t)", "t_final=nan"])
    assert ov["targets.T_des"] == 40 and ov["simulation.dt"] == 5e-4
    assert ov["agents.m"] == [1, 1, 1, 1, 1, 2] and ov["targets.J_des"] == "5+sin(t)"
    assert np.isnan(ov["simulation.t_final"])
    with pytest.raises(InputError):
        parse_set_options(["T_des"])


def test_toml_file_with_unknown_key(tmp_path):
    text = (THESIS_PATH := __import__("workbench.config.scenario", fromlist=["BUILTIN_DIR"]).BUILTIN_DIR
            / "thesis-3.4.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[sliding]", "[sliding]\nlambda_x = 1"))
    with pytest.raises(InputError) as exc:
        load_scenario(bad)
    assert exc.value.key == "sliding.lambda_x"
    broken = tmp_path / "broken.toml"
    broken.write_text("name = ")
    with pytest.raises(InputError):
        load_scenario(broken)
    assert THESIS_PATH.exists()


def test_weights_must_be_spd_and_build_block_W():
    s = THESIS.with_overrides({"allocation.weights": [1, 2, 3, 4, 5, 6]})
    W = s.weight_matrix()
    assert W.shape == (12, 12) and W[2, 2] == 2 and W[3, 3] == 2 and W[0, 1] == 0  # blocks w_ij I_2 (144)
    with pytest.raises(InputError) as exc:
        THESIS.with_overrides({"allocation.weights": [[1, 2, 0, 0, 0, 0]] + [[0] * 6] * 5})
    assert exc.value.key == "allocation.weights"


def test_weighted_allocation_shifts_effort():
    """A heavier weight on agent 1 lowers its share of the effort (143)-(145)."""
    s = THESIS.with_overrides({"simulation.t_final": 0.01})
    loop_eq = ClosedLoop(s)
    loop_w = ClosedLoop(s.with_overrides({"allocation.weights": [100, 1, 1, 1, 1, 1]}))
    z = loop_eq.initial_state()
    u_eq = loop_eq.allocate(z, 0.0).u
    u_w = loop_w.allocate(z, 0.0).u
    assert np.linalg.norm(u_w[:2]) < 0.2 * np.linalg.norm(u_eq[:2])


def test_gaussian_family_runs():
    s = THESIS.with_overrides({"interaction": {"family": "gaussian", "a": 0.2, "b": 1.0, "c": 1.0},
                               "simulation.t_final": 4.0})
    r = ClosedLoop(s).run()
    assert r.completed and r.steady_state()["T_rms_rel_error"] < 0.02


def test_time_varying_targets():
    """T_des(t) and J_des(t) as expressions: the laws use their exact derivatives."""
    s = THESIS.with_overrides({"targets.T_des": "5 + sin(t)", "targets.J_des": "6 + 2*cos(0.5*t)",
                               "simulation.t_final": 8.0})
    r = ClosedLoop(s).run()
    ss = r.steady_state()
    assert ss["T_rms_rel_error"] < 0.01 and ss["J_rms_rel_error"] < 0.02


@pytest.mark.parametrize("over,key", [
    ({"agents.x0": [[0, 0], [0, 0], [1, 1], [3, -3], [-2, -2], [4, 2]]}, "agents.x0"),
    ({"allocation.u_max": -1}, "allocation.u_max"),
    ({"simulation.output_every": 0}, "simulation.output_every"),
    ({"sliding.switching": "tanh"}, "sliding.switching"),
    ({"allocation.solver": "snopt"}, "allocation.solver"),
    ({"interaction.family": "lennard-jones"}, "interaction.family"),
    ({"agents.omega_bar": 0}, "agents.omega_bar"),
    ({"simulation.dt": 30.0}, "simulation.dt"),
])
def test_more_bad_values(over, key):
    with pytest.raises(InputError) as exc:
        THESIS.with_overrides(over)
    assert exc.value.key.startswith(key)
