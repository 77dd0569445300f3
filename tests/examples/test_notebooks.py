"""The notebooks of ``examples/`` run on a real Jupyter kernel (issue 21).

Each notebook is executed by ``nbclient`` on the ``python3`` kernel of ``ipykernel``, from the
repository root, as Jupyter started there would.  The kernel must be the interpreter running the
tests: a kernelspec written by ``ipykernel.kernelspec.write_kernel_spec`` (``sys.executable -m
ipykernel_launcher``) is put first on ``JUPYTER_PATH``, so that no ``python3`` spec of the user's
or of another environment is picked up, and every run checks the kernel's own
``sys.executable``.  ``MPLBACKEND`` is removed from the kernel's environment so that it gets
ipykernel's inline backend, as in a notebook server; ``TMPDIR`` points at the test's folder, so
the notebooks' scratch folders (``tempfile.mkdtemp``) land there.

Around each notebook the test adds two cells that are not stored in it: a first one recording the
interpreter and the backend before anything is imported, and a last one that prints, as JSON, the
facts this test checks on the notebook's own objects (the names the notebook defines: ``result``,
``fig``, ``fit``, ...).  Issue 21's requirements checked here:

- after ``import workbench.plots`` the backend is the kernel's inline one, unchanged, and the
  user's own pyplot figures still show (an ``image/png`` output);
- a plot function called with ``ax=`` draws into that axes and returns its Figure;
- ``repr()`` of a 20 s ``SimulationResult`` and of an identification result is under 1,000
  characters, and both have ``_repr_html_``;
- ``result.to_timeresponse()`` is a ``control.TimeResponseData`` whose time and outputs are the
  result's.

Each notebook starts a kernel and computes for a few seconds: the runs are ``slow``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.ipynb"))
#: the notebooks, each run by its test below (issue 21's four); a new notebook gets a test here
REQUIRED = ("01_simulate_and_plot", "02_allocation_and_feasibility", "03_identify_servo", "04_design_and_fit")
#: the issue's bound on a result's repr
REPR_LIMIT = 1000
#: a cell may take this long (the slowest cell computes a few seconds; a loaded machine is slower)
CELL_TIMEOUT = 300

PROLOGUE = """import sys as _sys
import matplotlib as _matplotlib

_before = {"executable": _sys.executable, "backend": _matplotlib.get_backend()}"""

#: the facts every notebook reports (any notebook of examples/ may use them)
COMMON = """import json as _json
import matplotlib as _matplotlib

_facts = {**_before, "backend_after": _matplotlib.get_backend(),
          "plots_imported": "workbench.plots" in _sys.modules}"""

#: per notebook: code that adds its facts to ``_facts`` (it runs after the notebook's own cells)
CHECKS = {
    "01_simulate_and_plot": """import control as _control
import numpy as _np

_response = result.to_timeresponse()
_facts.update(
    t_final=result.t_final, M=result.M, repr_len=len(repr(result)),
    html="<table" in result._repr_html_(),
    timeresponse=isinstance(_response, _control.TimeResponseData),
    time_equal=bool(_np.array_equal(_response.time, result.time) and _np.array_equal(_response.time, result.t)),
    outputs_equal=bool(_np.array_equal(_response.outputs, result.outputs)),
    outputs_are_T_J_centre=bool(_np.array_equal(_response.outputs[0], result.T)
                                and _np.array_equal(_response.outputs[1], result.J)
                                and _np.array_equal(_response.outputs[2:].T, result.centre)),
    ax_returns_its_figure=returned is fig and ax_T.figure is fig,
    ax_lines=len(ax_T.lines), ax_T_ylabel=ax_T.get_ylabel(),
    saved=sorted(p.name for p in out.iterdir()), out=str(out))""",
    "02_allocation_and_feasibility": """import numpy as _np

_facts.update(
    unbounded_vs_pinv=float(_np.abs(unbounded.u - pinv.u).max()),
    dual_vs_qpoases=float(_np.abs(dual.u - reference.u).max()),
    dual_status=str(dual.status), dual_u_inf=float(_np.abs(dual.u).max()), pinv_u_inf=float(_np.abs(pinv.u).max()),
    statuses=[r["status"] for r in rows], bounds=[r["bound U"] for r in rows],
    max_u=[float(r["max |u|"]) for r in rows],
    point_status=str(point.status.value), point_repr_len=len(repr(point)), point_html="<table" in point._repr_html_(),
    chain=[point.u_lp_steady_max, point.u_sat_min, point.u_sat_robust, point.u_pinv_steady_max],
    saturated_max_u=float(_np.abs(saturated.u).max()))""",
    "03_identify_servo": """import control as _control
import numpy as _np

_facts.update(
    method=fit.method, repr_len=len(repr(fit)), html="<table" in fit._repr_html_(),
    columns=list(fit.parameters.columns), units=dict(fit.parameters["unit"]),
    a1_output_error=fit.estimates["a1"].value, a1_equation_error=equation_error.estimates["a1"].value,
    a1_truth=truth["a1"], a1_std_error=fit.estimates["a1"].std_error,
    tf=isinstance(G, _control.TransferFunction),
    dc_gain=float(_control.dcgain(G)), a1_over_a2=fit.estimates["a1"].value / fit.estimates["a2"].value,
    held_out_fit=held_out.fit_percent, held_out_estimated=held_out.initial_estimated,
    resid_inside=[e.fraction_inside for e in checks], resid_bounds=[e.bound for e in checks],
    resid_n=[e.n for e in checks], predict_shape=list(omega.shape),
    compare_repr_len=len(repr(held_out)), resid_repr_len=len(repr(checks)))""",
    "04_design_and_fit": """import numpy as _np

_levels = _np.abs(_np.asarray(design.schedule.levels, float))
_facts.update(
    design_status=design.status.value, design_repr_len=len(repr(design)), design_html="<table" in design._repr_html_(),
    levels=len(design.schedule.levels), level_min=float(_levels.min()), level_max=float(_levels.max()),
    u_max=options.u_max, duration=design.schedule.duration,
    samples=int(len(frame)), expected_samples=options.samples,
    repr_len=len(repr(fit)), html="<table" in fit._repr_html_(),
    estimates={n: [e.value, e.std_error] for n, e in fit.estimates.items()},
    truth=table["truth"].to_dict(), predicted=dict(design.predicted.std_error))""",
}

EPILOGUE = "print(_json.dumps(_facts, default=str))"


def _load(path: Path):
    return nbformat.read(path, as_version=4)


def test_the_examples_are_stored_without_outputs():
    """At least the issue's four notebooks, valid nbformat v4, stored as text without outputs or
    execution counts (so a diff shows code, and nothing stale is committed), for the python3 kernel."""
    stems = [p.stem for p in NOTEBOOKS]
    assert set(REQUIRED) <= set(stems), f"examples/ lacks {sorted(set(REQUIRED) - set(stems))}"
    assert set(stems) <= set(REQUIRED), f"{sorted(set(stems) - set(REQUIRED))}: add a test that runs it"
    for path in NOTEBOOKS:
        nb = _load(path)
        nbformat.validate(nb)
        assert nb.nbformat == 4 and nb.metadata["kernelspec"]["name"] == "python3", path.name
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert code, path.name
        for cell in code:
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: cell {cell.id} has outputs"
        assert nb.cells[0].cell_type == "markdown" and nb.cells[0].source.startswith("# "), f"{path.name}: a title first"


@pytest.fixture
def kernel(tmp_path, monkeypatch) -> Path:
    """The environment a notebook's kernel starts in (see the module docstring); returns the
    folder the notebooks' scratch folders go to."""
    from ipykernel.kernelspec import write_kernel_spec

    jupyter = tmp_path / "jupyter"
    write_kernel_spec(path=jupyter / "kernels" / "python3")  # this interpreter, -m ipykernel_launcher
    monkeypatch.setenv("JUPYTER_PATH", str(jupyter))
    monkeypatch.delenv("MPLBACKEND", raising=False)  # ipykernel's inline backend, as under Jupyter
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    return scratch


def test_the_kernel_is_this_interpreter(kernel):
    """The python3 kernelspec that nbclient starts is this interpreter's ipykernel, never another
    environment's."""
    from jupyter_client.kernelspec import KernelSpecManager

    spec = KernelSpecManager().get_kernel_spec("python3")
    assert os.path.realpath(spec.argv[0]) == os.path.realpath(sys.executable), spec.argv
    assert spec.argv[1:3] == ["-m", "ipykernel_launcher"], spec.argv


def _run(path: Path) -> tuple[object, dict]:
    """Execute ``path`` (in the ``kernel`` fixture's environment) with the prologue and the checks;
    return the executed notebook and the facts."""
    from nbclient import NotebookClient
    from nbformat.v4 import new_code_cell

    nb = _load(path)
    stored = len(nb.cells)
    nb.cells.insert(0, new_code_cell(PROLOGUE))
    nb.cells.append(new_code_cell("\n\n".join(filter(None, (COMMON, CHECKS.get(path.stem), EPILOGUE)))))
    NotebookClient(nb, kernel_name="python3", timeout=CELL_TIMEOUT,
                   resources={"metadata": {"path": str(ROOT)}}).execute()
    texts = [o.get("text", "") for o in nb.cells[-1].outputs if o.output_type == "stream" and o.name == "stdout"]
    facts = json.loads("".join(texts))
    assert len(nb.cells) == stored + 2
    return nb, facts


def _images(nb) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def _check_kernel(facts: dict, plots: bool = True) -> None:
    """The kernel ran this interpreter with the inline backend, still in force at the end; ``plots``:
    the notebook imported ``workbench.plots``."""
    assert os.path.realpath(facts["executable"]) == os.path.realpath(sys.executable), facts["executable"]
    assert "inline" in facts["backend"], f"the kernel's backend is {facts['backend']!r}, not ipykernel's inline one"
    assert facts["plots_imported"] is plots
    assert _backend(facts["backend_after"]) == _backend(facts["backend"]), \
        f"the backend changed: {facts['backend']!r} -> {facts['backend_after']!r}"


def _backend(name: str) -> str:
    """The backend a name denotes: matplotlib >= 3.9 reports ipykernel's backend as
    ``module://matplotlib_inline.backend_inline`` before ``%matplotlib inline`` and as ``inline``
    after it -- one backend under two names (the registry's short name is what both resolve to)."""
    name = name.lower()
    prefix = "module://matplotlib_inline.backend_"
    return name[len(prefix):] if name.startswith(prefix) else name


@pytest.mark.slow
def test_simulate_and_plot(kernel):
    nb, f = _run(EXAMPLES / "01_simulate_and_plot.ipynb")
    _check_kernel(f)
    assert f["t_final"] == 20.0 and f["M"] == 6  # the 20 s thesis-3.4 run
    assert f["repr_len"] < REPR_LIMIT and f["html"]
    assert f["timeresponse"] and f["time_equal"] and f["outputs_equal"] and f["outputs_are_T_J_centre"]
    assert f["ax_returns_its_figure"] and f["ax_lines"] >= 2 and "[m²/s²]" in f["ax_T_ylabel"]
    assert f["saved"] == ["run.mat", "trajectories.pdf", "trajectories.png"]
    assert Path(f["out"]).parent == kernel  # scratch files stay in the test's folder
    # the user's pyplot figures (two cells), the Figures ending two cells: all shown inline
    assert _images(nb) >= 4


@pytest.mark.slow
def test_allocation_and_feasibility(kernel):
    nb, f = _run(EXAMPLES / "02_allocation_and_feasibility.ipynb")
    _check_kernel(f)
    # (146) without bounds is (145); within the box the dual solver agrees with qpOASES (both meet
    # Bu = ν at least energy: the same unique minimiser, to the solvers' tolerances)
    assert f["unbounded_vs_pinv"] < 1e-6 * max(1.0, f["pinv_u_inf"])
    assert f["dual_status"] == "optimal" and f["dual_vs_qpoases"] < 1e-6 * f["dual_u_inf"]
    # every answer stays in its box; the unbounded one is the pseudo-inverse's max |u|
    for U, u in zip(f["bounds"], f["max_u"]):
        assert u <= U * (1 + 1e-9)
    assert f["statuses"][0] == "optimal" and f["statuses"][-1] == "best_effort"
    assert f["saturated_max_u"] <= 15.0 * (1 + 1e-9)
    lp, u_min, robust, pinv = f["chain"]
    assert f["point_status"] == "ok" and 0 < lp <= u_min <= robust <= pinv + 1e-9
    assert f["point_repr_len"] < REPR_LIMIT and f["point_html"]
    assert _images(nb) >= 2


@pytest.mark.slow
def test_identify_servo(kernel):
    nb, f = _run(EXAMPLES / "03_identify_servo.ipynb")
    _check_kernel(f)
    assert f["method"] == "output-error"
    assert f["repr_len"] < REPR_LIMIT and f["html"]
    assert f["compare_repr_len"] < REPR_LIMIT and f["resid_repr_len"] < REPR_LIMIT
    assert {"value", "std_error", "ci95_low", "ci95_high", "unit"} <= set(f["columns"])
    assert f["units"]["a2"] == "1/s"
    # output error recovers a1 within a few standard errors; equation error is biased low by more
    # than 20 of them on these data (the page's 303.3 against 329.3)
    assert abs(f["a1_output_error"] - f["a1_truth"]) < 5 * f["a1_std_error"]
    assert f["a1_truth"] - f["a1_equation_error"] > 20 * f["a1_std_error"]
    assert f["tf"] and f["dc_gain"] == pytest.approx(f["a1_over_a2"], rel=1e-9)  # a1/(s + a2) at s = 0
    # the held-out file: one experiment, its initial angle estimated, fit % in (90, 100]
    (name, fits), = f["held_out_fit"].items()
    assert f["held_out_estimated"] and 90.0 < fits["angle"] <= 100.0
    for inside, bound, n in zip(f["resid_inside"], f["resid_bounds"], f["resid_n"]):
        assert 0.0 <= inside <= 1.0 and bound == pytest.approx(2.5758 / n ** 0.5, rel=1e-3)
    assert f["predict_shape"] == [1, 200]
    assert _images(nb) >= 4


@pytest.mark.slow
def test_design_and_fit(kernel):
    nb, f = _run(EXAMPLES / "04_design_and_fit.ipynb")
    _check_kernel(f, plots=False)
    assert f["design_repr_len"] < REPR_LIMIT and f["design_html"]
    assert f["repr_len"] < REPR_LIMIT and f["html"]
    # the schedule: the levels asked for, within |U| ≤ u_max and at least 0.1 u_max (design.MIN_LEVEL),
    # up to IPOPT's relaxation of its bounds (bound_relax_factor 1e-8, constraint tolerance: 1e-6 here)
    assert f["levels"] == 6 and f["duration"] == pytest.approx(1.2)
    slack = 1e-6 * f["u_max"]
    assert 0.1 * f["u_max"] - slack <= f["level_min"] <= f["level_max"] <= f["u_max"] + slack
    assert f["samples"] == f["expected_samples"]  # generate replayed the whole schedule at the camera rate
    # the fit of the designed data: each estimate within 5 of its standard errors of the truth,
    # and those standard errors within a factor 2 of the design's prediction (same model, noise)
    for name, (value, se) in f["estimates"].items():
        assert abs(value - f["truth"][name]) < 5 * se, (name, value, se)
        assert 0.5 < se / f["predicted"][name] < 2.0, (name, se, f["predicted"][name])
    assert _images(nb) >= 1
