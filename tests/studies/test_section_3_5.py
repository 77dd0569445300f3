"""The Section 3.5 study in its short mode: a resumed run writes the report a fresh run writes."""

import importlib.util
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # a study rerun (a JIT map, twice)

STUDY = Path(__file__).resolve().parents[2] / "studies" / "section_3_5.py"


def _study():
    spec = importlib.util.spec_from_file_location("section_3_5", STUDY)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _five_point_rows(report: Path) -> list[str]:
    return [line for line in report.read_text().splitlines() if line.startswith("| (") and "| (T, J) |" not in line]


def test_resumed_study_writes_the_same_five_point_table(tmp_path):
    """The five points' feasible intervals come from the stored scans (map/points/T_J.csv), so a
    study that reads its map back from disk (no scan objects in feasibility.csv) lists them as a
    fresh one does, instead of "—"."""
    out = tmp_path / "report"
    study = _study()
    assert study.main(["--short", "--jit", "--force", "--out", str(out)]) == 0
    fresh = _five_point_rows(out / "report.md")
    assert study.main(["--short", "--jit", "--out", str(out)]) == 0  # resumes: the map is read back
    resumed = _five_point_rows(out / "report.md")
    assert fresh and resumed == fresh
    for row in fresh:
        steady_intervals = row.split("|")[2].strip()
        assert steady_intervals.startswith("[") and "u_upper" in steady_intervals, row
