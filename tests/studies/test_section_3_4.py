"""The Section 3.4 study in its short mode writes a complete report."""

import importlib.util
from pathlib import Path

import pandas as pd

STUDY = Path(__file__).resolve().parents[2] / "studies" / "section_3_4.py"


def test_short_study_writes_report(tmp_path):
    spec = importlib.util.spec_from_file_location("section_3_4", STUDY)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "report"
    assert mod.main(["--short", "--out", str(out)]) == 0
    table = pd.read_csv(out / "steady_state.csv")
    assert list(table["case"]) == ["base", "T10", "T20", "T40", "J10", "J20", "J40"]
    assert (table["status"] == "completed").all()
    # the potential sets the size: a larger J_des gives a larger swarm (Figs. 9-11)
    rho = dict(zip(table["case"], table["rho_mean"]))
    assert rho["J40"] > rho["J20"] > rho["J10"] > rho["base"]
    text = (out / "report.md").read_text()
    for case in table["case"]:
        assert f"{case}_trajectories.png" in text and (out / f"{case}_trajectories.png").exists()
