"""The Chapter 4 study in its short mode: a complete report; a run cut short resumes to the same
numbers (``jobs.jsonl``); on a Dask cluster, the local pool's numbers."""

import json

import pandas as pd
import pytest

from tests.studies.conftest import assert_same_csvs, load_study

pytestmark = pytest.mark.slow  # a study rerun (about 6 s a run)


def _main(*argv) -> int:
    return load_study("chapter_4").main(["--short", "--quiet", *map(str, argv)])


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("c4") / "report"
    assert _main("--workers", 2, "--out", out) == 0
    return out


def test_short_study_writes_report(report):
    est = pd.read_csv(report / "estimates.csv")
    assert set(est["method"]) == {"thesis", "equation-error", "output-error"}
    assert sorted(set(est["seed"])) == [0, 1, 2, 1000, 1001, 1002]  # seed 1000 x level + i, in job order
    assert list(est["seed"]) == sorted(est["seed"], key=lambda s: (s // 1000, s % 1000))
    text = (report / "report.md").read_text()
    assert text.startswith("# Chapter 4 study") and "## Experiment design" in text
    for name in ("summary.csv", "coverage.csv", "design_fits.csv", "huber.csv", "design.json", "errors.png"):
        assert (report / name).exists(), name
    lines = (report / "jobs.jsonl").read_text().splitlines()
    assert json.loads(lines[0]) == {"jobs": 1, "study": "chapter_4"} and len(lines) == 1 + 7 + 7


def test_a_run_cut_short_resumes_to_the_same_numbers(report, tmp_path):
    """The journal of a run stopped after some jobs (its first lines, as an interrupted run leaves
    them): --resume computes only the rest, and the report's CSVs are those of a whole run."""
    out = tmp_path / "cut"
    out.mkdir()
    lines = (report / "jobs.jsonl").read_text().splitlines(keepends=True)
    (out / "jobs.jsonl").write_text("".join(lines[:6]))
    (out / "run.json").write_text((report / "run.json").read_text())
    assert _main("--out", out, "--resume") == 0
    assert assert_same_csvs(report, out) == 6
    again = (out / "jobs.jsonl").read_text().splitlines()
    assert again[:6] == [x.rstrip("\n") for x in lines[:6]] and len(again) == len(lines)


def test_on_a_dask_cluster_the_same_numbers(report, dask_scheduler, tmp_path):
    out = tmp_path / "dask"
    assert _main("--scheduler", dask_scheduler, "--out", out) == 0
    assert assert_same_csvs(report, out) == 6
