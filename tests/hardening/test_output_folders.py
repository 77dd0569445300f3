"""Issue 11, case 5 (output folders) and case 9 (what a run folder records)."""

import json
import os
from pathlib import Path

import pytest

from tests.hardening.conftest import SHORT, leftovers, one_line
from workbench.cli.main import main
from workbench.errors import InputError
from workbench.io import RUN_RECORD, OutputFolder, check_output_file, safe_name


def simulate(*args):
    return main(["simulate", *args, *SHORT])


@pytest.mark.slow  # two full CLI runs with figures (~5 s)
def test_existing_out_is_refused_without_force_and_replaced_whole_with_it(tmp_path, capsys):
    """An existing --out kept the previous run's PNGs beside the new CSVs.  (A file the run did not
    write is never deleted: tests/hardening/test_round2_outputs.py.)"""
    out = tmp_path / "run"
    assert main(["simulate", "--out", str(out), "--set", "t_final=0.2", "--quiet"]) == 0  # with its figures
    pngs = [p.name for p in out.iterdir() if p.suffix == ".png"]
    assert pngs
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    line = one_line(simulate("--out", str(out)), capsys)
    assert "--force" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    assert simulate("--out", str(out), "--force") == 0  # --no-plots
    assert not any((out / n).exists() for n in pngs)  # replaced as a whole, nothing of the old run kept
    assert (out / "summary.json").exists() and not leftovers(tmp_path)


def test_force_never_deletes_a_folder_it_did_not_write(tmp_path, capsys):
    """A directory named swarm.csv inside --out was deleted."""
    out = tmp_path / "run"
    assert simulate("--out", str(out)) == 0
    (out / "swarm.csv").unlink()
    (out / "swarm.csv").mkdir()
    (out / "swarm.csv" / "mine.txt").write_text("keep")
    capsys.readouterr()
    line = one_line(simulate("--out", str(out), "--force"), capsys)
    assert "swarm.csv" in line
    assert (out / "swarm.csv" / "mine.txt").read_text() == "keep"
    # a non-empty folder that no run wrote is never replaced
    other = tmp_path / "documents"
    other.mkdir()
    (other / "thesis.tex").write_text("keep")
    line = one_line(simulate("--out", str(other), "--force"), capsys)
    assert RUN_RECORD in line and (other / "thesis.tex").read_text() == "keep"


def test_default_names_are_unique_and_sanitised(tmp_path, capsys, monkeypatch):
    """Two runs with the default --out in the same second shared one folder; --set name=../../x
    wrote outside runs/."""
    monkeypatch.chdir(tmp_path)
    assert simulate() == 0 and simulate() == 0
    runs = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert len(runs) == 2 and all(r.startswith("thesis-3.4-") for r in runs)
    assert simulate("--set", "name=../../x") == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    assert any(p.name.startswith("x-") for p in (tmp_path / "runs").iterdir())
    assert safe_name("../../x") == "x" and safe_name("a/b c") == "a_b_c" and safe_name("..") == "run"


@pytest.mark.parametrize("make_out", ["proc", "dangling", "under_file", "is_file"])
def test_unwritable_out_is_found_before_computing(tmp_path, capsys, make_out, monkeypatch):
    """An unwritable --out was found only after the whole computation; a .partial was left."""
    import workbench.systems.closed_loop

    if make_out == "proc":
        out = "/proc/x"
    elif make_out == "dangling":
        out = tmp_path / "link"
        os.symlink(tmp_path / "nowhere" / "deeper", out)
    elif make_out == "under_file":
        (tmp_path / "f").write_text("x")
        out = tmp_path / "f" / "sub" / "out"
    else:
        out = tmp_path / "f2"
        out.write_text("x")

    def never(*a, **k):
        raise AssertionError("computed before checking --out")

    monkeypatch.setattr(workbench.systems.closed_loop, "ClosedLoop", never)
    line = one_line(main(["simulate", "--out", str(out), "--quiet"]), capsys)
    assert "--out" in line
    assert not leftovers(tmp_path)


def test_failed_run_leaves_nothing(tmp_path, monkeypatch):
    """Whatever stops a run after the folder is reserved, the reservation and the staging go."""
    import workbench.systems.closed_loop

    class Boom:
        def __init__(self, *a, **k):
            raise KeyboardInterrupt

    monkeypatch.setattr(workbench.systems.closed_loop, "ClosedLoop", Boom)
    out = tmp_path / "a" / "b" / "run"
    assert main(["simulate", "--out", str(out), "--quiet"]) == 130
    assert list(tmp_path.iterdir()) == []


def test_lock_gives_a_second_writer_an_error(tmp_path):
    with OutputFolder(tmp_path / "o"):
        with pytest.raises(InputError, match="locked"):
            OutputFolder(tmp_path / "o")
    with OutputFolder(tmp_path / "o"):  # released on close
        pass


def test_output_file_rules(tmp_path):
    """generate-data overwrote an existing --out without --force."""
    f = tmp_path / "data.csv"
    f.write_text("keep")
    with pytest.raises(InputError, match="--force"):
        check_output_file(f)
    assert check_output_file(f, force=True) == f
    with pytest.raises(InputError, match="folder"):
        check_output_file(tmp_path)
    assert f.read_text() == "keep"


def test_generate_data_refuses_existing_out(tmp_path, capsys):
    f = tmp_path / "servo.csv"
    f.write_text("keep")
    line = one_line(main(["generate-data", "servo", "--experiment", "IC1", "--out", str(f)]), capsys)
    assert "--force" in line and f.read_text() == "keep"


def test_provenance(tmp_path, capsys):
    """summary.json had no T_des, J_des, allocation, u_max or overrides, and "scenario": "thesis-3.4"
    was written even for my-scenario.toml; a run folder did not record what made it."""
    from workbench.config.scenario import BUILTIN_DIR, load_scenario

    mine = tmp_path / "my-scenario.toml"
    mine.write_text((BUILTIN_DIR / "thesis-3.4.toml").read_text())
    out = tmp_path / "run"
    assert main(["simulate", str(mine), "--out", str(out), "--u-max", "40", "--set", "T_des=7", *SHORT]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["scenario_source"] == str(mine)
    assert s["T_des"] == 7.0 and s["J_des"] == 5.0
    assert s["allocation"]["method"] == "saturated" and s["allocation"]["u_max"] == 40.0
    assert s["overrides"]["targets.T_des"] == 7 and s["overrides"]["allocation.u_max"] == 40.0
    from workbench import __version__

    assert s["workbench_version"] == __version__
    assert set(s["safety"]) >= {"min_distance", "t_min_distance", "pairs_below"}
    record = json.loads((out / RUN_RECORD).read_text())
    assert record["command"].startswith("workbench simulate ") and "--u-max 40" in record["command"]
    again = load_scenario(out / "scenario.toml")  # the resolved scenario reloads to the same settings
    assert again == load_scenario(mine, {"targets.T_des": 7, "allocation.u_max": 40.0,
                                         "allocation.method": "saturated", "simulation.t_final": 0.2})


def test_best_effort_run_says_so(tmp_path, capsys):
    """--u-max 5 reported "completed", exit 0, nothing on stderr, with every step best effort."""
    out = tmp_path / "run"
    code = main(["simulate", "--u-max", "5", "--out", str(out), *SHORT])
    err = capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert code == 0 and s["best_effort_steps"] > 0
    lines = err.strip().splitlines()  # one line per cause (issue 20): best effort, and what it led to
    assert any(line.startswith("workbench simulate: warning [best_effort]:") for line in lines), err
    assert all(": warning [" in line for line in lines), err
    assert s["status"] in ("completed_best_effort", "completed")  # the engine's distinct status (issue 7)


@pytest.mark.slow
def test_identify_report_follows_the_rules(tmp_path, capsys):
    """identify --report: checked before fitting, never into a non-empty folder without --force."""
    data = Path(__file__).resolve().parents[2] / "data" / "identification" / "servo_ic3.csv"
    rep = tmp_path / "report"
    rep.mkdir()
    (rep / "notes.txt").write_text("mine")
    line = one_line(main(["identify", str(data), "--method", "equation-error", "--report", str(rep)]), capsys)
    assert "--report" in line and (rep / "notes.txt").read_text() == "mine"
    new = tmp_path / "new"
    assert main(["identify", str(data), "--method", "equation-error", "--report", str(new)]) == 0
    assert (new / "report.md").exists() and (new / RUN_RECORD).exists()
    assert not leftovers(tmp_path)


def test_force_replaces_a_map_with_its_points_folder(tmp_path):
    """A scan map's folder holds points/ (per-point certificates): --force must replace it whole,
    while a points/ holding anything but regular files is still refused."""
    out = tmp_path / "map"
    out.mkdir()
    (out / RUN_RECORD).write_text('{"files": ["points/*.csv"]}')  # what a map's run.json lists
    (out / "points").mkdir()
    (out / "points" / "5_5.csv").write_text("U,feasible\n")
    with OutputFolder(out, force=True) as folder:
        folder.open_in_place()
    assert not (out / "points").exists() and (out / RUN_RECORD).is_file()
    (out / RUN_RECORD).write_text('{"files": ["points/*.csv"]}')
    (out / "points").mkdir()
    (out / "points" / "inner").mkdir()
    with pytest.raises(InputError, match="inner"):
        OutputFolder(out, force=True)
    assert (out / "points" / "inner").is_dir()
