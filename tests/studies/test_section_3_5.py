"""The Section 3.5 study in its short mode: a resumed run writes the report a fresh run writes."""

import importlib.util
from pathlib import Path

import pytest

from tests.studies.conftest import assert_same_csvs, load_study

pytestmark = pytest.mark.slow  # a study rerun (a JIT map, three times)


def _study():
    return load_study("section_3_5")


def _five_point_rows(report: Path) -> list[str]:
    return [line for line in report.read_text().splitlines() if line.startswith("| (") and "| (T, J) |" not in line]


def test_resumed_study_writes_the_same_five_point_table(tmp_path, request):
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

    # the map, the five points and the confirmation runs on a Dask cluster: the local pool's numbers
    if importlib.util.find_spec("distributed") is None:
        return  # dask[distributed] is an extra
    dask = tmp_path / "dask"
    assert study.main(["--short", "--jit", "--quiet", "--scheduler", request.getfixturevalue("dask_scheduler"),
                       "--out", str(dask)]) == 0
    assert assert_same_csvs(out, dask, sort={"map/feasibility.csv": ["T_des", "J_des"]}) >= 3
    assert _five_point_rows(dask / "report.md") == fresh
