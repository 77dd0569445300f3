"""The Chapter 2 study in its short mode writes a complete report whose bounds all hold."""

import pandas as pd
import pytest

from tests.studies.conftest import assert_same_csvs, load_study

pytestmark = pytest.mark.slow  # a study rerun


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("c2") / "report"
    assert load_study("chapter_2").main(["--short", "--quiet", "--out", str(out)]) == 0
    return out


def test_short_study_writes_report(report):
    mod, out = load_study("chapter_2"), report
    summary = pd.read_csv(out / "bounds_summary.csv")
    assert summary["holds"].all() and (summary["starts"] == 2).all()
    assert set(summary["scenario"]) == set(mod.SCENARIOS) - {"foraging-gaussian"}  # (41) has no bound
    text = (out / "report.md").read_text()
    assert text.startswith("# Chapter 2 study") and f"Command: `python studies/chapter_2.py --short --out {out}`" in text
    for name in mod.SCENARIOS:
        assert f"{name}_trajectories.png" in text and (out / f"{name}_trajectories.png").stat().st_size > 1000
        assert (out / f"{name}_size.png").exists() and (out / f"{name}_summary.json").exists()


def test_on_a_dask_cluster_the_same_numbers(report, dask_scheduler, tmp_path):
    """The starts as jobs on a Dask cluster: the local pool's bounds.csv and bounds_summary.csv."""
    out = tmp_path / "dask"
    assert load_study("chapter_2").main(["--short", "--quiet", "--scheduler", dask_scheduler, "--out", str(out)]) == 0
    assert assert_same_csvs(report, out) == 2
