"""Result objects in a notebook: short repr, an HTML table, and the hand-overs to python-control
(TimeResponseData), pandas and MATLAB (.mat) -- on a 20 s run of Section 3.4's swarm (about half
a second) and on hand-made feasibility results."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from workbench.errors import InputError
from workbench.results import REPR_LIMIT, html_table, text_summary


@pytest.fixture(scope="module")
def run():
    from workbench.config.scenario import load_scenario
    from workbench.systems.closed_loop import simulate

    scenario = load_scenario("thesis-3.4")
    assert scenario.simulation.t_final == 20.0
    return simulate(scenario)


def test_repr_is_short_and_html_a_table(run):
    text = repr(run)
    assert len(text) < 1000 and len(text.splitlines()) <= 6
    assert "thesis-3.4" in text and "completed" in text and "M=6" in text and "2001 rows" in text
    assert "T rms rel. error" in text  # a headline number, never an array
    html = run._repr_html_()
    assert isinstance(html, str) and "<table" in html and "thesis-3.4" in html


def test_to_timeresponse_is_python_controls(run):
    import control

    resp = run.to_timeresponse()
    assert isinstance(resp, control.TimeResponseData)
    np.testing.assert_array_equal(resp.time, run.t)
    np.testing.assert_array_equal(resp.outputs, np.vstack([run.T, run.J, run.centre[:, 0], run.centre[:, 1]]))
    assert resp.output_labels == ["T", "J", "xbar", "ybar"]
    K = len(run.t)
    # inputs: u_i^ext member by member; states: positions then velocities
    np.testing.assert_array_equal(resp.inputs[2 * 3 + 1], run.u[:, 3, 1])       # u_4.y
    assert resp.input_labels[2 * 3 + 1] == "u_4.y"
    np.testing.assert_array_equal(resp.states[0], run.x[:, 0, 0])
    np.testing.assert_array_equal(resp.states[run.M * run.n + 5], run.v[:, 2, 1])  # v_3.y
    assert resp.state_labels[run.M * run.n + 5] == "v_3.y"
    assert resp.inputs.shape == (run.M * run.n, K) and resp.states.shape == (2 * run.M * run.n, K)
    t, y = resp  # python-control's unpacking
    np.testing.assert_array_equal(t, run.t)
    np.testing.assert_array_equal(y[1], run.J)
    # the python-control-style names on the result itself
    np.testing.assert_array_equal(run.time, run.t)
    np.testing.assert_array_equal(run.outputs, resp.outputs)


def test_to_dataframe_one_row_per_saved_time(run):
    df = run.to_dataframe()
    assert len(df) == len(run.t)
    np.testing.assert_array_equal(df["T"].to_numpy(), run.T)
    np.testing.assert_array_equal(df["xbar"].to_numpy(), run.centre[:, 0])
    wide = run.to_dataframe(agents=True)
    assert len(wide) == len(run.t)
    np.testing.assert_array_equal(wide["x_6.y"].to_numpy(), run.x[:, 5, 1])
    np.testing.assert_array_equal(wide["u_1.x"].to_numpy(), run.u[:, 0, 0])
    assert len(wide.columns) == len(df.columns) + 3 * run.M * run.n


def test_to_mat_round_trip_and_bad_paths(run, tmp_path):
    from scipy.io import loadmat

    out = run.to_mat(tmp_path / "sub" / "run.mat")
    m = loadmat(out)
    np.testing.assert_array_equal(m["x"], run.x)
    np.testing.assert_array_equal(m["T"].ravel(), run.T)
    np.testing.assert_array_equal(m["step_u_inf"].ravel(), run.step_u_inf)
    assert str(m["status"][0]) == "completed" and str(m["scenario"][0]) == "thesis-3.4"
    run.to_mat(out)  # a regular file of its own is replaced
    for bad in (tmp_path, tmp_path / "sub" / "run.mat" / "x.mat", ""):
        with pytest.raises(InputError) as exc:
            run.to_mat(bad)
        assert exc.value.key == "path"


def test_text_summary_and_html_table_helpers():
    long = text_summary("title", ["x" * 600, "y" * 600])
    assert len(long) <= REPR_LIMIT and long.endswith("...")
    assert text_summary("t", ["a", "", "b"]) == "t\n  a\n  b"
    html = html_table([("<b>", 1)], header=["k", "v"], caption="c&d")
    assert "<table>" in html and "&lt;b&gt;" in html and "c&amp;d" in html


def test_feasibility_results_are_short():
    from workbench.feasibility import GridRun, PointResult

    p = PointResult(5.0, 20.0, 12.5, 21.0, 10.0, 11.0, 40, "ok", 3.2, 12.75, 1, 4.5, 21.5, 2, 0.8)
    text = repr(p)
    assert len(text) < 1000 and "T_des, J_des = 5, 20: ok" in text and "12.5" in text
    assert "<table" in p._repr_html_()
    grid = GridRun(Path("runs/map"), (p,) * 400, {"tight": {}, "least_squares": {}}, ((5.0, 20.0),) * 400, (), ())
    assert len(repr(grid)) < 1000 and "400 ok" in repr(grid)
    assert "<table" in grid._repr_html_()


@pytest.mark.slow
def test_wmr_swarm_and_design_results_are_short():
    from workbench.config.scenario import read_scenario
    from workbench.identification.design import DesignOptions, design_experiment
    from workbench.systems import wmr_swarm

    raw, name = read_scenario("thesis-5.2", {"simulation.t_final": 2.0})
    res = wmr_swarm.simulate(wmr_swarm.load(raw, name))
    for obj in (res, res.wmr, res.swarm):
        assert len(repr(obj)) < 1000
    assert "thesis-5.2" in repr(res) and "<table" in res._repr_html_()
    design = design_experiment(DesignOptions(duration=1.2, segments=6, max_correlation=0.9999, max_iter=30))
    assert len(repr(design)) < 1000 and "levels" in repr(design) and "<table" in design._repr_html_()
    assert len(repr(design.predicted)) < 1000


def test_a_chapter_2_result_is_short_in_a_notebook():
    """ClassicResult (aggregation, formation, foraging): a repr of a few lines under 1,000
    characters with the status and the bounds, and an HTML table."""
    from workbench.config.scenario import read_scenario
    from workbench.systems import kind_module

    for name in ("aggregation", "formation"):
        raw, scenario = read_scenario(name, {"t_final": 0.2})
        module = kind_module(raw["kind"])
        result = module.simulate(module.load(raw, scenario))
        text = repr(result)
        assert len(text) < 1000 and text.startswith(f"ClassicResult {name}") and "status: completed" in text, text
        assert "array(" not in text and "<table>" in result._repr_html_()
