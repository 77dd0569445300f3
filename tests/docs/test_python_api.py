"""Every snippet of docs/python-api.md runs, in order, in one namespace (a notebook session)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "python-api.md"


def snippets():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


def test_the_page_has_snippets_for_every_step():
    text = DOC.read_text(encoding="utf-8")
    for heading in ("Load a scenario", "Change it", "Simulate", "Plot", "Add a custom output", "Identify"):
        assert f"## {heading}" in text
    assert len(snippets()) >= 6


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
