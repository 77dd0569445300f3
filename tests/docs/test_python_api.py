"""Every snippet of docs/python-api.md runs, in order, in one namespace (a notebook session)."""

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "python-api.md"


def snippets():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


#: the page's tasks (issue 21: every public entry point, by task)
HEADINGS = ("Entry points by task", "Simulate the swarm (Chapter 3)", "Load a scenario", "Change it", "Run it",
            "Results in a notebook", "Add a custom output", "Figures", "The WMR swarm (Chapter 5)",
            "Chapter 2's models", "Allocation", "Feasibility (Section 3.5)", "Identify a servo or a WMR (Chapter 4)",
            "Identification tools", "Generate data", "Design an experiment")
#: the entry points the page must name (each is run by a snippet or described beside one)
ENTRY_POINTS = ("load_scenario", "read_scenario", "ClosedLoop", "simulate", "to_timeresponse", "to_dataframe", "to_mat",
                "save_figure", "wmr_swarm.load", "wmr_swarm.simulate", "kind_module", "allocate(", "compute_point",
                "run_grid", "FeasibilitySettings", "load_data", "identify(", "IdentifyOptions", "validate(", "compare(",
                "resid(", "predict(", "to_tf(", ".parameters", "generate(", "design_experiment", "DesignOptions",
                "write_report", "examples/")


def test_the_page_has_a_section_for_every_task():
    text = DOC.read_text(encoding="utf-8")
    headings = set(re.findall(r"^#{2,3} (.+)$", text, flags=re.M))
    assert set(HEADINGS) <= headings, sorted(set(HEADINGS) - headings)
    assert [n for n in ENTRY_POINTS if n not in text] == []
    assert len(snippets()) >= 15
    # output error is the method to use, and the page says why with the sample file's numbers
    assert "Use output error, the default" in text and "303.3" in text and "329.1" in text


@pytest.mark.slow
def test_snippets_run(tmp_path, monkeypatch, capsys):
    (tmp_path / "data").symlink_to(ROOT / "data")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for k, code in enumerate(snippets()):
        try:
            exec(compile(code, f"python-api.md snippet {k + 1}", "exec"), namespace)
        except Exception as exc:  # pragma: no cover - the message names the snippet
            raise AssertionError(f"snippet {k + 1} of docs/python-api.md failed: {exc!r}\n{code}") from exc
    out = capsys.readouterr().out
    assert "thesis-3.4-heterogeneous" in out
    assert "simulation.t_final" in out  # the InputError of the dt = 3 override names t_final
    assert (tmp_path / "runs" / "notebook-T10" / "summary.json").exists()
    assert (tmp_path / "temperature_mine.png").exists() and (tmp_path / "trajectories.png").exists()
    # the custom output does what it says: member 1 ends about one unit right of the centre
    custom = namespace["custom"]
    late = custom.t >= 3.0
    offset = (custom.x[late, 0, 0] - custom.centre[late, 0]).mean()
    assert abs(offset - 1.0) < 0.1
    assert "a1" in namespace["doc"]["parameters"]
    # the equation-error bias the page quotes, against output error on the same file (truth 329.28)
    assert round(namespace["biased"].estimates["a1"].value, 1) == 303.3
    assert round(namespace["fit"].estimates["a1"].value, 1) == 329.1
    assert namespace["fit"].method == "output-error"
    # every task's snippet ran to its result
    assert namespace["robots"].completed and namespace["robots"].wmr.pose.shape[1:] == (6, 3)
    assert namespace["foraging"].completed
    p = namespace["point"]
    assert p.u_lp_steady_max <= p.u_sat_min <= p.u_sat_robust <= p.u_pinv_steady_max + 1e-9
    assert len(namespace["grid"].results) == 2 and not namespace["grid"].failed
    assert (tmp_path / "runs" / "notebook-map" / "feasibility.csv").exists()
    assert namespace["tight"].status == "best_effort" and namespace["out"].status == "optimal"
    # the schedule file round-trips (write_schedule keeps 10 significant digits)
    written, read = namespace["design"].schedule, namespace["schedule"]
    assert np.allclose(written.levels, read.levels, rtol=1e-9, atol=0) and np.allclose(written.times, read.times)
    assert (tmp_path / "regulation.pdf").exists() and (tmp_path / "run.mat").exists()
