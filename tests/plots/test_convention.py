"""Figures as objects (issue 21): every public plot function draws into the ``ax=`` (or ``fig=``)
it is given and returns that axes' Figure, or makes its own Figure without pyplot; every figure
the CLI writes has every axis labelled, with its unit in brackets.

The figures the CLI writes are caught where they are saved (``save_figure`` replaced by a
recorder): the test sees exactly the Figure objects each writer the verbs call
(``swarm.all_figures``, ``classic.figures``, ``wmr_swarm.figures``, ``write_map_figures``,
``reports.identification``) would save, and nothing is drawn, so it stays fast.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest
from matplotlib.figure import Figure

from tests.plots.conftest import MAP_FIT, map_rows, scans, unlabelled

#: the functions of the figure modules that save figures (the rest draw and return a Figure)
WRITERS = {"all_figures", "figures", "write_map_figures", "animate"}
#: plot functions drawn by another test, which has their input: module.function -> where
DRAWN_ELSEWHERE = {"identification.plot_compare": "tests/identification (it needs a fit's compare result)"}


def _modules():
    from workbench.plots import classic, feasibility, identification, swarm, wmr_swarm

    return {"swarm": swarm, "classic": classic, "feasibility": feasibility, "wmr_swarm": wmr_swarm,
            "identification": identification}


def _public_plot_functions():
    for name, module in _modules().items():
        names = getattr(module, "__all__", None) or [n for n, f in vars(module).items() if inspect.isfunction(f)
                                                     and f.__module__ == module.__name__ and not n.startswith("_")]
        for fn in names:
            if fn not in WRITERS and fn != "autocorrelation":  # identification.autocorrelation returns numbers
                yield name, fn, getattr(module, fn)


def test_every_public_plot_function_takes_ax_or_fig_and_no_path():
    """The convention, read from the signatures: a keyword-only ``ax`` or ``fig``, and no ``path``
    (saving is :func:`save_figure`'s alone).  A new plot function that writes a file fails here."""
    seen = 0
    for module, name, fn in _public_plot_functions():
        params = inspect.signature(fn).parameters
        target = params.get("ax") or params.get("fig")
        assert target is not None, f"{module}.{name} takes neither ax= nor fig="
        assert target.kind is inspect.Parameter.KEYWORD_ONLY and target.default is None, f"{module}.{name}"
        assert "path" not in params and "folder" not in params, f"{module}.{name} still writes a file"
        seen += 1
    assert seen >= 20  # swarm 6, classic 2, feasibility 5, wmr 4, identification 4


def _calls(swarm_result, classic_results, wmr_result, servo_data, wmr_data):
    """(module.function, call(target keyword -> Figure)) for every public plot function."""
    from workbench.plots import classic, feasibility, identification as ident, swarm, wmr_swarm

    r, sc = swarm_result
    rows, out = map_rows()
    data, yh = servo_data
    wdata, wyh = wmr_data
    e, we = data.experiments[0], wdata.experiments[0]
    return {
        "swarm.trajectories": lambda **k: swarm.trajectories(r, **k),
        "swarm.size": lambda **k: swarm.size(r, **k),
        "swarm.centre_tracking": lambda **k: swarm.centre_tracking(r, **k),
        "swarm.temperature": lambda **k: swarm.temperature(r, **k),
        "swarm.potential": lambda **k: swarm.potential(r, **k),
        "swarm.inputs": lambda **k: swarm.inputs(r, bound=sc.allocation.bound_at, **k),
        "classic.trajectories": lambda **k: classic.trajectories(classic_results["aggregation"], **k),
        "classic.size": lambda **k: classic.size(classic_results["formation"], **k),
        "feasibility.surface": lambda **k: feasibility.surface(rows, MAP_FIT, **k),
        "feasibility.contour": lambda **k: feasibility.contour(rows + [out], **k),
        "feasibility.feasible_sets": lambda **k: feasibility.feasible_sets(scans(), **k),
        "feasibility.saturated_inputs": lambda **k: feasibility.saturated_inputs(r, bounds=[(0.0, 0.3, 15.0)], **k),
        "feasibility.residual": lambda **k: feasibility.residual(r, **k),
        "wmr_swarm.wmr_trajectory": lambda **k: wmr_swarm.wmr_trajectory(wmr_result, 1, **k),
        "wmr_swarm.wmr_inputs": lambda **k: wmr_swarm.wmr_inputs(wmr_result, 0, **k),
        "wmr_swarm.wmr_errors": lambda **k: wmr_swarm.wmr_errors(wmr_result, **k),
        "wmr_swarm.all_wmr_trajectories": lambda **k: wmr_swarm.all_wmr_trajectories(wmr_result, **k),
        "identification.fit_figure": lambda **k: ident.fit_figure(we, wyh[we.name], wdata.output_names, **k),
        "identification.residual_figure": lambda **k: ident.residual_figure(data.experiments, yh, data.output_names,
                                                                             **k),
        "identification.autocorrelation_figure":
            lambda **k: ident.autocorrelation_figure(data.experiments, yh, data.output_names, **k),
        "identification.transfer_function_figure":
            lambda **k: ident.transfer_function_figure({"servo": (329.3, 36.0)}, **k),
    }


def test_the_calls_cover_every_public_plot_function(swarm_result, classic_results, wmr_result, servo_data, wmr_data):
    calls = _calls(swarm_result, classic_results, wmr_result, servo_data, wmr_data)
    assert {f"{m}.{n}" for m, n, _ in _public_plot_functions()} - set(DRAWN_ELSEWHERE) <= set(calls)


def _drawn(ax) -> int:
    return len(ax.lines) + len(ax.collections) + len(ax.patches) + len(ax.images)


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_each_plot_function_draws_into_the_given_axes_or_figure(swarm_result, classic_results, wmr_result,
                                                               servo_data, wmr_data):
    """Given a user's own Figure (made here, without pyplot) and its axes, the function draws into
    that axes (lines or collections appear in it) or, for ``fig=``, into that figure, and returns
    the very Figure; without either it returns a new Figure, not a pyplot one."""
    calls = _calls(swarm_result, classic_results, wmr_result, servo_data, wmr_data)
    for module, name, fn in _public_plot_functions():
        if f"{module}.{name}" in DRAWN_ELSEWHERE:
            continue
        call = calls[f"{module}.{name}"]
        mine = Figure()
        if "ax" in inspect.signature(fn).parameters:
            ax = mine.add_subplot(projection="3d" if name == "surface" else None)
            assert _drawn(ax) == 0
            assert call(ax=ax) is mine, f"{module}.{name} did not return the axes' figure"
            assert _drawn(ax) > 0, f"{module}.{name} drew nothing into the given axes"
            assert mine.axes[0] is ax
        else:
            assert call(fig=mine) is mine, f"{module}.{name} did not return the given figure"
            assert mine.axes and sum(_drawn(a) for a in mine.axes) > 0, f"{module}.{name} drew nothing into fig"
        own = call()
        assert isinstance(own, Figure) and own is not mine
        assert own.canvas.manager is None, f"{module}.{name} made a pyplot figure"  # no global state


def test_surface_refuses_an_axes_that_is_not_3d():
    from workbench.plots.feasibility import surface

    rows, _ = map_rows()
    with pytest.raises(TypeError, match="3D"):
        surface(rows, MAP_FIT, ax=Figure().add_subplot())


class Recorder:
    """Stands in for ``save_figure``: records (file name, Figure) and the options; writes nothing."""

    def __init__(self):
        self.saved: list[tuple[str, Figure]] = []
        self.options: list[tuple] = []

    def __call__(self, fig, path, *, formats=("png",), dpi=None):
        self.saved.append((Path(path).name, fig))
        self.options.append((tuple(formats), dpi))
        return [Path(path)]


@pytest.fixture
def recorder(monkeypatch):
    import workbench.plots
    from workbench.plots import _common

    rec = Recorder()
    monkeypatch.setattr(_common, "save_figure", rec)  # the writers' save_all calls it
    monkeypatch.setattr(workbench.plots, "save_figure", rec)  # reports/identification.py imports it from here
    return rec


def assert_all_labelled(saved):
    problems = [f"{name}: {p}" for name, fig in saved for p in unlabelled(fig)]
    assert not problems, "\n".join(problems)


def test_every_figure_of_simulate_is_labelled_with_units(recorder, swarm_result, classic_results, wmr_result,
                                                         tmp_path):
    """The writers ``workbench simulate`` calls, for each kind: the energetic swarm (with the bound
    of (146)), Chapter 2's aggregation and formation, the WMR swarm; every axes of every figure
    labelled with its unit (centre.png's two panels included)."""
    from workbench.plots import classic, swarm, wmr_swarm

    r, sc = swarm_result
    swarm.all_figures(r, tmp_path, bound=sc.allocation.bound_at)
    names = [n for n, _ in recorder.saved]
    assert names == ["trajectories", "size", "centre", "temperature", "potential", "inputs"]
    for result in classic_results.values():
        classic.figures(result, tmp_path)
    wmr_swarm.figures(wmr_result, tmp_path)
    assert {"wmr_trajectories", "wmr_errors", "wmr1_inputs", "wmr1_trajectory"} <= {n for n, _ in recorder.saved}
    assert len(recorder.saved) == 6 + 2 * 2 + 6 + 5
    assert_all_labelled(recorder.saved)
    assert not list(tmp_path.iterdir())  # the recorder wrote nothing


def test_the_simulate_verb_saves_through_save_figure(recorder, tmp_path, capsys):
    """``workbench simulate`` itself (Chapter 2's aggregation, 0.5 s): its figures go through the
    one saver, labelled, with the formats and dpi of the command line."""
    from workbench.cli.main import main

    code = main(["simulate", "aggregation", "--set", "t_final=0.5", "--out", str(tmp_path / "run"), "--quiet",
                 "--format", "svg,pdf", "--dpi", "150"])
    capsys.readouterr()
    assert code == 0
    assert [n for n, _ in recorder.saved] == ["trajectories", "size"]
    assert recorder.options == [(("svg", "pdf"), 150.0)] * 2
    assert_all_labelled(recorder.saved)


def test_every_map_figure_is_labelled_with_units(recorder, tmp_path):
    """``workbench feasibility``'s surface, contour and surface_robust (a grid, and scattered
    points with one out of reach), and the study's figures of Section 3.5."""
    from workbench.plots.feasibility import contour, feasible_sets, write_map_figures

    rows, out = map_rows()
    write_map_figures(rows, MAP_FIT, tmp_path)
    assert [n for n, _ in recorder.saved] == ["surface", "contour", "surface_robust"]
    saved = recorder.saved + [("contour (scattered)", contour(rows[:3] + [out])),
                              ("feasible_sets", feasible_sets(scans()))]
    assert_all_labelled(saved)


def test_every_identification_figure_is_labelled_with_units(servo_data, wmr_data):
    """What ``identify --report`` draws (reports/identification.py): the fit of each experiment
    (servo; WMR with its path panel), residuals, their autocorrelation, the step response."""
    from workbench.plots import identification as ident

    saved = []
    for data, yh in (servo_data, wmr_data):
        e = data.experiments[0]
        saved += [(f"fit_{e.name}", ident.fit_figure(e, yh[e.name], data.output_names)),
                  ("residuals", ident.residual_figure(data.experiments, yh, data.output_names)),
                  ("autocorrelation", ident.autocorrelation_figure(data.experiments, yh, data.output_names))]
    saved.append(("transfer_function", ident.transfer_function_figure({"right": (300.0, 30.0), "left": (280.0, 28.0)})))
    assert_all_labelled(saved)


@pytest.mark.slow  # a servo fit through the CLI (several seconds); the figures themselves are checked above
def test_identify_report_figures_are_labelled(recorder, tmp_path, capsys):
    from tests.plots.conftest import ROOT
    from workbench.cli.main import main

    code = main(["identify", str(ROOT / "data" / "identification" / "servo_ic3.csv"), "--report", str(tmp_path / "r"),
                 "--quiet", "--no-per-experiment"])
    capsys.readouterr()
    assert code == 0
    names = {n for n, _ in recorder.saved}
    assert {"residuals.png", "autocorrelation.png", "transfer_function.png"} <= names
    assert_all_labelled(recorder.saved)


def test_the_label_check_can_fail():
    """``unlabelled`` names a missing label, a label without a unit and a 3D axes' missing z
    label, and accepts a stacked panel whose x axis is shared with a labelled one."""
    fig = Figure()
    a, b = fig.subplots(2, 1, sharex=True)
    a.plot([0, 1], [0, 1])
    b.plot([0, 1], [0, 1])
    a.set_ylabel("T")
    b.set_xlabel("t [s]")
    problems = unlabelled(fig)
    assert any("y label 'T' has no unit" in p for p in problems)
    assert any("no y label" in p for p in problems)
    assert not any("no x label" in p for p in problems)  # a's x is b's
    fig3 = Figure()
    ax = fig3.add_subplot(projection="3d")
    ax.set_xlabel("T_des [m²/s²]")
    ax.set_ylabel("J_des [m²]")
    assert unlabelled(fig3) == ["axes 0: no z label"]
    assert not unlabelled(Figure())  # no axes, nothing to label
    lone = Figure().add_subplot()
    lone.set_ylabel("u [N]")
    assert unlabelled(lone.figure) == ["axes 0: no x label"]
