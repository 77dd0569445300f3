"""Issue 11, cases 4, 6, 7 and 8: bad input is one line, exit 2, and nothing written."""

import pytest

from tests.hardening.conftest import SHORT, leftovers, one_line
from workbench.cli.main import main


@pytest.mark.parametrize("setting, words", [
    # case 4: the "safe" expression parser raised instead of erring
    ("T_des=1/0", "division by zero"),
    ("T_des=9**9**9", "overflows"),
    ("T_des=(-1)**0.5", "not real"),
    ("T_des=" + "-" * 1998 + "5", "nested deeper"),
    ("T_des=log(0)", "undefined"),
    ("T_des=1/(t-0.1)", "not finite at t = 0.1"),
    ("J_des=exp(1000*t)", "not finite"),
    ('agents.disturbance=["1/t", "0"]', "not finite at t = 0"),
    ("T_des=sigma(t)", "unknown function 'sigma'"),
    ("T_des=5*y", "unknown name 'y'"),
    # case 6: sizes refused up front, naming the key with the estimate
    ("output_every=1e9", "simulation.output_every"),
    ("t_final=1e7", "1e+10 steps"),
    ("t_final=1e5", "GiB"),
    # case 7: contradictions
    ("dt=3", "not a multiple of dt"),
    ("dimension=2.7", "whole number"),
    ("output_every=2.5", "whole number"),
    ("dimension=4", "must be 2 or 3"),
    ("allocation.t_transient=5", "no effect without"),
    ("u_max=5", "pseudo-inverse (145) applies no bound"),
])
def test_bad_values(tmp_path, capsys, setting, words):
    out = tmp_path / "never"
    line = one_line(main(["simulate", "--set", setting, "--out", str(out), "--quiet", "--no-plots"]), capsys)
    assert words in line and line.startswith("workbench simulate: error: ")
    assert not out.exists() and not leftovers(tmp_path)


def test_allocation_pinv_with_u_max_is_a_contradiction(tmp_path, capsys):
    """Case 7: --allocation pinv --u-max 5 ran unbounded and drew bounds never applied."""
    out = tmp_path / "never"
    line = one_line(main(["simulate", "--allocation", "pinv", "--u-max", "5", "--out", str(out), *SHORT]), capsys)
    assert "--u-max" in line and "pinv" in line
    assert not out.exists()


def test_dt_that_divides_t_final_is_accepted(tmp_path, capsys):
    assert main(["simulate", "--set", "dt=0.05", "--set", "t_final=0.2", "--set", "output_every=2", "--out", str(tmp_path / "o"), "--quiet",
                 "--no-plots"]) == 0
    import json

    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["t_final"] == 0.2 and s["dt"] == 0.05


@pytest.mark.parametrize("content, words", [
    (b"\xff\xfe\x00name", "not UTF-8"),
    (b"name = ", "not valid TOML"),
    (b"a = [" * 5000, "TOML"),
    (b"[agents]\nx0 = 5\n", "missing section"),
])
def test_bad_scenario_files(tmp_path, capsys, content, words):
    """Case 8: non-UTF-8 (and other broken) scenario files raised UnicodeDecodeError."""
    path = tmp_path / "my.toml"
    path.write_bytes(content)
    line = one_line(main(["simulate", str(path), "--out", str(tmp_path / "o"), "--quiet"]), capsys)
    assert words in line
    assert not (tmp_path / "o").exists()


def test_folder_as_scenario(tmp_path, capsys):
    """Case 8: a directory given as a data path raised IsADirectoryError."""
    line = one_line(main(["simulate", str(tmp_path), "--quiet"]), capsys)
    assert "is a folder" in line


@pytest.mark.parametrize("item, words", [
    ("T_des", "KEY=VALUE"), ("=5", "empty key"), ("a b=1", "dotted scenario key"), ("agents..m=1", "dotted"),
    ("T_des=5\nJ_des=3", "spans lines"), ("agents.m=true", "agents.m"), ("agents=5", "agents"),
    ("agents.m.x=1", "unknown key"), ("interaction.family=[1]", "interaction.family"),
    ("allocation.weights=true", "allocation.weights"), ("name=5", "name"), ("simulation=1", "simulation"),
    ("t_final=1979-05-27", "t_final"),
])
def test_set_type_confusions(tmp_path, capsys, item, words):
    line = one_line(main(["simulate", "--set", item, "--out", str(tmp_path / "o"), "--quiet"]), capsys)
    assert words in line


def test_grid_too_large_is_refused_with_an_estimate(tmp_path, capsys):
    """Case 6: feasibility --grid --T 5:20:1000000 was accepted with an ETA of 400 h."""
    out = tmp_path / "map"
    line = one_line(main(["feasibility", "--grid", "--T", "5:20:1000000", "--out", str(out)]), capsys)
    assert "--T" in line and "CPU hours" in line and "at most" in line
    assert not out.exists()


def test_usage_and_version(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: workbench") and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    from workbench import __version__

    assert capsys.readouterr().out.strip() == f"workbench {__version__}"


@pytest.mark.parametrize("args, words", [
    (["--workers", "1000"], "at most"),
    (["--tolerance", "1e-300"], "bisection steps"),
    (["--u-upper", "nan"], "--u-upper"),
    (["--set", "simulation.dt=3"], "not a multiple"),
    (["--scenario", "/nonexistent.toml"], "neither a built-in"),
])
def test_feasibility_held_back_kinds(tmp_path, capsys, args, words):
    out = tmp_path / "map"
    line = one_line(main(["feasibility", "--grid", "--T", "5", "--J", "5", "--out", str(out), *args]), capsys)
    assert words in line and not out.exists()
