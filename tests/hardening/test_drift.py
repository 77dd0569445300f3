"""Issue 11, case 11: the documentation and the code say the same thing; one progress mechanism."""

import ast
import io
import re
from pathlib import Path

import numpy as np
import pytest

from workbench.progress import Progress

ROOT = Path(__file__).resolve().parents[2]


def _swarm_columns():
    from workbench.config.scenario import load_scenario
    from workbench.systems.closed_loop import ClosedLoop

    r = ClosedLoop(load_scenario("thesis-3.4", {"simulation.t_final": 0.02, "simulation.output_every": 1})).run()
    return list(r.swarm_frame().columns)


def test_swarm_csv_columns_as_documented():
    cols = ", ".join(_swarm_columns())
    for doc in ("README.md", "docs/cli.md"):
        text = re.sub(r"\s+", " ", (ROOT / doc).read_text())
        assert cols in text, f"{doc} does not list the swarm.csv columns as written: {cols}"


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_tomllib_only_through_the_fallback():
    """requires-python >= 3.10, but tomllib is 3.11+: every reader goes through workbench._toml."""
    offenders = []
    for path in (ROOT / "workbench").rglob("*.py"):
        if path.name == "_toml.py":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import) and any(a.name in ("tomllib", "tomli") for a in node.names):
                offenders.append(str(path))
            if isinstance(node, ast.ImportFrom) and node.module in ("tomllib", "tomli"):
                offenders.append(str(path))
    assert not offenders


def test_one_progress_mechanism():
    assert not (ROOT / "workbench" / "feasibility" / "progress.py").exists()
    hand_written = [p for p in (ROOT / "workbench").rglob("*.py")
                    if p.name != "progress.py" and "\\r" in p.read_text() and "stderr" in p.read_text()]
    assert not hand_written


def test_progress_into_a_log_has_no_carriage_return_or_nan():
    """The simulate progress line printed `ETA nans` and redrew with \\r into log files."""
    log = io.StringIO()
    bar = Progress(20.0, "simulate x", unit="s", stream=log, log_interval=0.0)
    for t in np.linspace(0, 20, 11):
        bar(t, 20.0)
    bar.close()
    text = log.getvalue()
    assert "\r" not in text and "nan" not in text.lower()
    assert text.splitlines()[0].startswith("simulate x:   0%") and "ETA ?" in text.splitlines()[0]
    assert text.splitlines()[-1].startswith("simulate x: 100%")


def test_progress_quiet_writes_nothing():
    log = io.StringIO()
    with Progress(3, "feasibility", unit=" points", stream=log, enabled=False) as bar:
        bar.advance(note="T=5 J=5")
    assert log.getvalue() == ""


def test_progress_on_a_terminal_uses_tqdm():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    with Progress(4, "feasibility", unit=" points", stream=out) as bar:
        bar.advance(note="T=5 J=5 u_sat_min=13.00")
    text = out.getvalue()
    assert "1/4 points" in text and "T=5 J=5" in text and "nan" not in text


def test_python_3_10_reads_toml_through_tomli(monkeypatch):
    """On Python 3.10 there is no tomllib: workbench._toml falls back to tomli (declared in
    pyproject.toml for python_version < 3.11).  Simulated by hiding tomllib."""
    import importlib
    import sys

    import pytest

    pytest.importorskip("tomli")
    import workbench._toml as compat

    monkeypatch.setitem(sys.modules, "tomllib", None)  # "import tomllib" now fails as on 3.10
    try:
        importlib.reload(compat)
        assert compat.tomllib.__name__ == "tomli"
        assert compat.tomllib.loads("a = 1") == {"a": 1}
    finally:
        monkeypatch.undo()
        importlib.reload(compat)
    assert compat.tomllib.__name__ == "tomllib"
