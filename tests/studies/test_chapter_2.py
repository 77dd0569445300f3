"""The Chapter 2 study in its short mode writes a complete report whose bounds all hold."""

import importlib.util
from pathlib import Path

import pandas as pd
import pytest

pytestmark = pytest.mark.slow  # a study rerun

STUDY = Path(__file__).resolve().parents[2] / "studies" / "chapter_2.py"


def test_short_study_writes_report(tmp_path):
    spec = importlib.util.spec_from_file_location("chapter_2", STUDY)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "report"
    assert mod.main(["--short", "--out", str(out)]) == 0
    summary = pd.read_csv(out / "bounds_summary.csv")
    assert summary["holds"].all() and (summary["starts"] == 2).all()
    assert set(summary["scenario"]) == set(mod.SCENARIOS) - {"foraging-gaussian"}  # (41) has no bound
    text = (out / "report.md").read_text()
    assert text.startswith("# Chapter 2 study") and f"Command: `python studies/chapter_2.py --short --out {out}`" in text
    for name in mod.SCENARIOS:
        assert f"{name}_trajectories.png" in text and (out / f"{name}_trajectories.png").stat().st_size > 1000
        assert (out / f"{name}_size.png").exists() and (out / f"{name}_summary.json").exists()
