"""identify and generate-data report progress on stderr (one mechanism, workbench.progress), and
--quiet silences it; the result on stdout is unchanged."""

import json

from workbench.cli.main import main

DATA = "data/identification/servo_multi.csv"


def test_identify_progress_per_fit(capsys):
    assert main(["identify", DATA, "--json"]) == 0
    out, err = capsys.readouterr()
    json.loads(out)
    assert "identify:" in err and "(5/5 fits)" in err and "pooled fit" in err
    assert "\r" not in err and "nan" not in err


def test_generate_data_progress_and_quiet(tmp_path, capsys):
    assert main(["generate-data", "servo", "--experiment", "servo-multi", "--out", str(tmp_path / "a.csv")]) == 0
    _, err = capsys.readouterr()
    assert "generate-data:" in err and "(4/4 experiments)" in err
    assert main(["generate-data", "servo", "--experiment", "servo-multi", "--out", str(tmp_path / "b.csv"),
                 "--quiet"]) == 0
    _, err = capsys.readouterr()
    assert "generate-data:" not in err
