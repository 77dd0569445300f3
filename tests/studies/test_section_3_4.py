"""The Section 3.4 study in its short mode writes a complete report."""

import numpy as np
import pandas as pd
import pytest

from tests.studies.conftest import assert_same_csvs, load_study

pytestmark = pytest.mark.slow  # a study rerun


def _study():
    return load_study("section_3_4")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("s34") / "report"
    assert _study().main(["--short", "--out", str(out)]) == 0
    return out


def test_short_study_writes_report(report):
    out = report
    table = pd.read_csv(out / "steady_state.csv")
    assert list(table["case"]) == ["base", "T10", "T20", "T40", "J10", "J20", "J40"]
    assert (table["status"] == "completed").all()
    # the potential sets the size: a larger J_des gives a larger swarm (Figs. 9-11)
    rho = dict(zip(table["case"], table["rho_mean"]))
    assert rho["J40"] > rho["J20"] > rho["J10"] > rho["base"]
    text = (out / "report.md").read_text()
    for case in table["case"]:
        assert f"{case}_trajectories.png" in text and (out / f"{case}_trajectories.png").exists()
    # safety diagnostics in the table and the report
    assert {"min_distance", "t_min_distance", "pairs_below"} <= set(table.columns)
    assert "min_distance" in text and (table["min_distance"] > 0).all()
    # measured at every step, the closest approach is never wider than the rows' (issue 20)
    assert (table["min_distance"] <= table["min_distance_rows"]).all() and "every integration step" in text
    # base_inputs.png is the unsaturated run, not Figs. 12-13
    assert "unsaturated" in text


def test_open_loop_contrast(report):
    """Controller off: the homogeneous d of Section 3.4 leaves T and J unchanged (to rounding,
    1e-9 relative), the heterogeneous one changes them by more than 1 % RMS."""
    c = pd.read_csv(report / "open_loop_contrast.csv").set_index("disturbance")
    hom = c[c.index.str.startswith("homogeneous")].iloc[0]
    het = c[c.index.str.startswith("heterogeneous")].iloc[0]
    assert hom["rel_dT_rms"] < 1e-9 and hom["rel_dJ_rms"] < 1e-9
    assert het["rel_dT_rms"] > 0.01 and het["rel_dJ_rms"] > 0.01
    ol = pd.read_csv(report / "open_loop.csv")
    assert np.allclose(ol["T_homogeneous"], ol["T_undisturbed"], rtol=1e-9, atol=1e-12)


def test_sampling_table(report):
    s = pd.read_csv(report / "sampling_error.csv")
    assert set(s["case"]) == {"base", "heterogeneous"} and set(s["quantity"]) == {"T", "J"}
    assert ((s["sampling_share"] >= 0) & (s["sampling_share"] <= 1)).all()


def test_on_a_dask_cluster_the_same_numbers(report, dask_scheduler, tmp_path):
    """The eleven runs as jobs on a Dask cluster: every CSV the local pool's."""
    out = tmp_path / "dask"
    assert _study().main(["--short", "--quiet", "--scheduler", dask_scheduler, "--out", str(out)]) == 0
    assert assert_same_csvs(report, out) >= 10
