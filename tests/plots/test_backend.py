"""Importing the figures never touches matplotlib's backend (issue 21: a notebook's inline backend
stayed replaced by Agg); the CLI picks Agg itself, only while it runs and only when nothing chose
a backend before.

Each check runs in a fresh interpreter with ``MPLBACKEND`` unset and a ``matplotlibrc`` whose
default backend is ``svg`` (non-interactive, always present, and not Agg), so a switch to Agg
would show.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_python(code: str, cwd: Path) -> dict:
    """Run ``code`` in a new interpreter in ``cwd`` (its matplotlibrc, which matplotlib reads
    before any other: ``backend: svg``); the last stdout line is a JSON document."""
    (cwd / "matplotlibrc").write_text("backend: svg\n")
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_importing_the_figures_leaves_the_backend_alone(tmp_path):
    """Before and after importing every figure module (and drawing one figure), the backend is the
    one matplotlibrc chose; pyplot is never imported."""
    out = run_python("""
        import json, sys
        import matplotlib
        before = matplotlib.get_backend()
        import workbench.plots
        from workbench.plots import classic, feasibility, identification, swarm, wmr_swarm
        from workbench.plots import new_figure, save_figure
        fig = new_figure((3, 2))
        fig.add_subplot().plot([0, 1], [1, 0])
        save_figure(fig, "x", formats=("png",))
        print(json.dumps({"before": before, "after": matplotlib.get_backend(),
                          "pyplot": "matplotlib.pyplot" in sys.modules}))
    """, tmp_path)
    assert out["before"] == "svg"
    assert out == {"before": "svg", "after": "svg", "pyplot": False}
    assert (tmp_path / "x.png").exists()


def test_importing_workbench_plots_imports_no_matplotlib(tmp_path):
    """``import workbench.plots`` is light: matplotlib is loaded by the first figure only (the CLI
    imports the package to declare --format)."""
    out = run_python("""
        import json, sys
        import workbench.plots, workbench.cli._common
        print(json.dumps({"matplotlib": "matplotlib" in sys.modules}))
    """, tmp_path)
    assert out == {"matplotlib": False}


def test_the_cli_uses_agg_while_it_runs_and_leaves_a_chosen_backend_alone(tmp_path):
    """``main`` sets MPLBACKEND=Agg for a verb when matplotlib was not imported and MPLBACKEND is
    unset (a verb sees Agg although matplotlibrc says svg), and unsets it when it returns; called
    after matplotlib was imported (a notebook), the backend stays the notebook's."""
    out = run_python("""
        import json, os, sys
        import workbench.cli.generate_data as verb
        from workbench.cli.main import main
        seen = []
        def run(args):
            import matplotlib
            seen.append([os.environ.get("MPLBACKEND"), matplotlib.get_backend()])
            return 0
        verb.run = run
        main(["generate-data", "servo", "--out", "unused.csv"])
        after_first = os.environ.get("MPLBACKEND")
        import matplotlib
        matplotlib.use("svg")  # a notebook's own choice
        main(["generate-data", "servo", "--out", "unused.csv"])
        print(json.dumps({"seen": seen, "after_first": after_first, "backend": matplotlib.get_backend()}))
    """, tmp_path)
    assert [out["seen"][0][0], out["seen"][0][1].lower()] == ["Agg", "agg"]
    assert out["after_first"] is None
    assert out["seen"][1] == [None, "svg"]
    assert out["backend"] == "svg"
