"""The Chapter 5 study in its short mode writes a complete report."""

import pandas as pd
import pytest

import workbench.systems.wmr_swarm  # noqa: F401  (the engine's ca.round shim, see that module)
from tests.studies.conftest import assert_same_csvs, load_study

pytestmark = pytest.mark.slow  # a study rerun


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("c5") / "report"
    assert load_study("chapter_5").main(["--short", "--quiet", "--solver", "pinv", "--out", str(out)]) == 0
    return out


def test_short_study_writes_report(report):
    out = report
    t = pd.read_csv(out / "t_swarm.csv")
    assert list(t["T_swarm"]) == [0.5, 1.0] and (t["status"] == "completed").all()
    head = pd.read_csv(out / "headline.csv")
    assert list(head["case"])[:2] == ["thesis-5.2", "thesis-5.4"]
    text = (out / "report.md").read_text()
    assert "python studies/chapter_5.py --short" in text and (out / "t_swarm.png").exists()
    assert (out / "thesis-5.4" / "wmr.csv").exists() and (out / "thesis-5.4" / "wmr_errors.png").exists()


def test_on_a_dask_cluster_the_same_numbers(report, dask_scheduler, tmp_path):
    """The T_swarm runs as jobs on a Dask cluster: every CSV the local pool's (the headline and
    actuated runs, in this process, too)."""
    out = tmp_path / "dask"
    assert load_study("chapter_5").main(["--short", "--quiet", "--solver", "pinv", "--scheduler", dask_scheduler,
                                         "--out", str(out)]) == 0
    assert assert_same_csvs(report, out) >= 4
