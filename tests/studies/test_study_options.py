"""The studies' command lines (issue 21): ``--help`` gives the docstring's whole first paragraph,
every study has ``--out`` (default a new ``runs/study-<name>-<timestamp>/``, never ``reports/``),
``--quiet``, and refuses an existing non-empty ``--out`` without ``--force`` before computing
anything (``section_3_5`` continues an existing folder: its map is resumed)."""

import importlib.util
import re
import sys
from pathlib import Path

import pytest

from workbench.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
STUDIES = ["section_3_4", "section_3_5", "chapter_2", "chapter_4", "chapter_5"]


@pytest.fixture
def study(monkeypatch):
    """Load ``studies/<name>.py`` as a module (registered while the test runs: its dataclasses
    resolve their annotations through ``sys.modules``)."""
    def load(name: str):
        spec = importlib.util.spec_from_file_location(f"study_{name}", ROOT / "studies" / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        monkeypatch.setitem(sys.modules, spec.name, mod)
        spec.loader.exec_module(mod)
        return mod
    return load


def _words(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


@pytest.mark.parametrize("name", STUDIES)
def test_help_has_the_whole_first_paragraph_and_the_flags(name, study, capsys):
    mod = study(name)
    with pytest.raises(SystemExit) as exc:
        mod.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    first = _words(mod.__doc__.split("\n\n")[0])
    assert first in _words(text)  # not cut mid-sentence (argparse rewraps, never shortens)
    assert first.endswith((".", ")"))
    for flag in ("--out", "--quiet", "--workers", "--scheduler"):
        assert flag in text
    assert "runs/study-" in _words(text).replace("- ", "-") and f"--out reports/{name}" in _words(text)


@pytest.mark.parametrize("name", ["section_3_4", "chapter_2", "chapter_4", "chapter_5"])
def test_an_existing_out_needs_force_and_nothing_runs(name, study, tmp_path):
    """Refused before any run: the folder is left as it was (a run would have taken seconds to
    minutes; here a run is made to fail loudly)."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep\n")
    mod = study(name)
    with pytest.raises(InputError) as exc:
        mod.main(["--short", "--out", str(out)])
    assert exc.value.key == "--out" and "--force" in exc.value.message
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
