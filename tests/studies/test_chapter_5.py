"""The Chapter 5 study in its short mode writes a complete report."""

import importlib.util
from pathlib import Path

import pandas as pd
import pytest

import workbench.systems.wmr_swarm  # noqa: F401  (the engine's ca.round shim, see that module)

pytestmark = pytest.mark.slow  # a study rerun

STUDY = Path(__file__).resolve().parents[2] / "studies" / "chapter_5.py"


def test_short_study_writes_report(tmp_path):
    spec = importlib.util.spec_from_file_location("chapter_5", STUDY)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "report"
    assert mod.main(["--short", "--solver", "pinv", "--out", str(out)]) == 0
    t = pd.read_csv(out / "t_swarm.csv")
    assert list(t["T_swarm"]) == [0.5, 1.0] and (t["status"] == "completed").all()
    head = pd.read_csv(out / "headline.csv")
    assert list(head["case"])[:2] == ["thesis-5.2", "thesis-5.4"]
    text = (out / "report.md").read_text()
    assert "python studies/chapter_5.py --short" in text and (out / "t_swarm.png").exists()
    assert (out / "thesis-5.4" / "wmr.csv").exists() and (out / "thesis-5.4" / "wmr_errors.png").exists()
