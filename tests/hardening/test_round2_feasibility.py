"""Issue 25 (hardening, round 2) for ``workbench feasibility``: flags checked and work estimated
before anything runs, resume files read whole (never truncated), only a map's own folder
continued, SIGTERM handled like SIGINT, and the map's 'went wrong' points as warnings (issue 20).

Refusals run in-process through :func:`workbench.cli.main.main` (they end before any closed loop
is built); the one map that runs (``--u-upper 5``, every point out of reach) is ``slow``.
"""

import json
import os
import signal
import subprocess
import sys
from unittest import mock

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ, LONG
from tests.hardening.conftest import one_line
from workbench.cli.main import main
from workbench.errors import InputError
from workbench.feasibility.grid import SETTINGS_FILE, grid_warnings
from workbench.feasibility.point import PointResult, PointStatus
from workbench.feasibility.settings import MAX_SCAN_VALUES, Method
from workbench.feasibility.store import (COLUMNS, POINT_COLUMNS, format_row, parse_row, read_point_scan,
                                         read_results)
from workbench.run_warnings import WarningCode

BASE = ["feasibility", "--grid", "--T", "5", "--J", "5", "--workers", "1", "--no-plots", "--quiet",
        "--set", "t_final=0.5"]
HEADER = ",".join(COLUMNS) + "\n"
ROW = "5.0,5.0,13.0,19.0,2,4.5,18.0,18.0,1,0.0,12.5,19.4,3,scan,ok,1.0\n"


# --------------------------------------------------------------------------- flags
@pytest.mark.parametrize("args, key, words", [
    (["--tolerance", "1e9"], "--tolerance", "not below --u-upper"),
    (["--tolerance", "200"], "--tolerance", "not below --u-upper"),
    (["--tolerance", "nan"], "--tolerance", "finite"),
    (["--resolution", "1e6"], "--resolution", "over --u-upper"),
    (["--resolution", "1e-12"], "--resolution", "2e+14 closed-loop runs a window"),
    (["--u-upper", "1e6"], "--resolution", f"at most {MAX_SCAN_VALUES}"),
    (["--resolution", "5e-324"], "--resolution", "inf closed-loop runs"),
    (["--method", "bisection", "--resolution", "0.1"], "--resolution", "scan only"),
    (["--u-transient", "1000"], "--u-transient", "over --u-upper"),
    (["--u-transient", "0"], "--u-transient", "> 0"),
    (["--u-upper", "1e400"], "--u-upper", "finite"),
    (["--u-upper", "inf"], "--u-upper", "finite"),
    (["--u-upper", "1_0"], "--u-upper", "not a number"),
    (["--J", "1_0"], "--J", "not a number"),
    (["--T", "5:20:1_0"], "--T", "whole number"),
    (["--T", "\u0665"], "--T", "not a number"),  # an Arabic-Indic 5: float() takes it
    (["--workers", "1_0"], "--workers", "whole number"),
    (["--workers", "99999999999999999999"], "--workers", "whole number"),
    (["--t-settle", "0x10"], "--t-settle", "not a number"),
    (["--shape-lower=-1,1_0"], "--shape-lower", "not a number"),
    (["--set", "allocation=pinv"], "allocation.method", "saturated"),
    (["--set", "allocation.method=linf"], "allocation.method", "saturated"),
    (["--set", "T_des=3"], "targets.T_des", "--T"),
    (["--set", "J_des=3"], "targets.J_des", "--J"),
    (["--set", "u_max=3"], "allocation.u_max", "scans the bound"),
    (["--set", "allocation.u_max_transient=3"], "allocation.u_max_transient", "--u-transient"),
])
def test_flags_are_refused_before_anything_runs(tmp_path, capsys, monkeypatch, args, key, words):
    """Each ran (or ran for ever: ``--resolution 1e-12`` grew a worker to 24 GB, exit 1, an empty
    map folder left behind)."""
    monkeypatch.chdir(tmp_path)
    with mock.patch("workbench.feasibility.grid._run", side_effect=AssertionError("a map started")):
        line = one_line(main([*BASE, "--out", "map", *args]), capsys)
    assert f"error: {key}:" in line and words in line, line
    assert list(tmp_path.iterdir()) == []  # nothing written, not even the folder


def test_probe_estimate_is_an_upper_bound_of_the_scan():
    """The estimate in the messages: at the defaults the sweep of [0, 200] in steps of 0.05 (4000)
    and its refinement, both windows; the scan of a window never runs more than the sweep plus
    its refinements (scan.scan_values spans [floor, top] within [0, u_upper])."""
    from workbench.config.scenario import load_scenario
    from workbench.feasibility import FeasibilitySettings
    from workbench.feasibility.scan import scan_values

    s = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {}))
    assert s.sweep_values == 4000 and s.probes_per_point == 2 * (1 + 4000 + 2 * 1)
    assert len(scan_values(0.0, s.u_upper, s.resolution)) == s.sweep_values
    b = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {}), method=Method.BISECTION)
    assert b.probes_per_point == 2 * (2 + 11)  # 200 / 0.1 = 2000 < 2^11


# --------------------------------------------------------------------------- resume files
def write(tmp_path, text, name="feasibility.csv"):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


@pytest.mark.parametrize("body, line, words", [
    ((ROW * 40).rstrip("\n"), 1, "not the header"),  # headerless, 2 KB, no final newline
    (HEADER + ROW + ROW.rstrip("\n"), 3, "no final newline"),
    (HEADER + ROW + "10.0,5.0,2", 3, "no final newline"),
    (HEADER + ROW.replace("scan", "magic"), 2, "method = 'magic'"),
    (HEADER + ROW.replace(",ok,", ",fine,"), 2, "status = 'fine'"),
    (HEADER + ROW.replace("13.0", "1_3"), 2, "u_sat_min = '1_3'"),
    (HEADER + ROW.replace("13.0", "inf"), 2, "u_sat_min"),
    (HEADER + ROW.replace(",2,", ",\u0662,", 1), 2, "n_intervals"),  # '٢'.isdigit() is True
    (HEADER + ROW.replace(",3,", ",1" + "0" * 30 + ",", 1), 2, "n_runs"),
    (HEADER + ROW + "10.0,5.0\n", 3, "expected 16 cells"),
    (HEADER + ROW + ROW.rstrip("\n") + ",x\n", 3, "expected 16 cells"),
    (HEADER + ROW + '"10.0\n', 3, "not a CSV row"),
    (HEADER + "5.0,5.0\x00" + ROW[7:], 2, "J_des = '5.0\\x00' is not a number"),
])
def test_resume_file_is_read_whole_and_never_changed(tmp_path, body, line, words):
    """``--resume`` on a headerless 2 KB feasibility.csv without a final newline emptied it; a row
    whose method was ``magic`` was kept."""
    path = write(tmp_path, body)
    before = path.read_bytes()
    with pytest.raises(InputError) as exc:
        read_results(path)
    assert exc.value.key == f"{path}:{line}" and words in exc.value.message, exc.value
    assert path.read_bytes() == before


def test_resume_file_round_trip_and_enums(tmp_path):
    r = parse_row(dict(zip(COLUMNS, ROW.rstrip("\n").split(","))))
    assert r.status is PointStatus.OK and r.method is Method.SCAN
    assert format_row(r) == ROW
    path = write(tmp_path, HEADER + ROW + "\n" + ROW.replace("5.0,5.0", "10.0,5.0", 1))  # a blank line is harmless
    assert [x.T_des for x in read_results(path)] == [5.0, 10.0]
    assert read_results(write(tmp_path, "")) == [] and read_results(tmp_path / "absent.csv") == []
    with pytest.raises(InputError, match="not a regular file|FIFO"):
        os.mkfifo(tmp_path / "fifo.csv")
        read_results(tmp_path / "fifo.csv")
    with pytest.raises(ValueError):
        PointResult(5.0, 5.0, None, None, None, None, 0, "magic", 1.0)


@pytest.mark.parametrize("body, line, words", [
    ("U,feasible\n", 1, "not the header"),
    (",".join(POINT_COLUMNS) + "\nsteady,1.0,1,,1.0,scan", 2, "no final newline"),
    (",".join(POINT_COLUMNS) + "\nsideways,1.0,1,,1.0,scan\n", 2, "window"),
    (",".join(POINT_COLUMNS) + "\nsteady,x,1,,1.0,scan\n", 2, "U = 'x'"),
    (",".join(POINT_COLUMNS) + "\nsteady,1.0,yes,,1.0,scan\n", 2, "feasible"),
    (",".join(POINT_COLUMNS) + "\nsteady,1.0,1,,1.0,guess\n", 2, "source"),
    (",".join(POINT_COLUMNS) + "\nsteady,1.0,1\n", 2, "expected 6 cells"),
])
def test_points_file_errors_name_the_line(tmp_path, body, line, words):
    path = write(tmp_path, body, "5_5.csv")
    with pytest.raises(InputError) as exc:
        read_point_scan(path)
    assert exc.value.key == f"{path}:{line}" and words in exc.value.message


def test_points_file_reads(tmp_path):
    path = write(tmp_path, ",".join(POINT_COLUMNS) + "\nsteady,1.0,1,,1.5,scan\ntransient,2.0,0,0.25,,refine\n",
                 "5_5.csv")
    assert read_point_scan(path) == {
        "steady": [{"U": 1.0, "feasible": True, "t_violation": None, "u_used": 1.5, "source": "scan"}],
        "transient": [{"U": 2.0, "feasible": False, "t_violation": 0.25, "u_used": None, "source": "refine"}]}


# --------------------------------------------------------------------------- which folders resume
def test_resume_continues_only_a_map_a_feasibility_run_wrote(tmp_path, capsys, monkeypatch):
    """A simulate run folder (run.json, no settings.json) and a user's folder are refused;
    nothing in them changes."""
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text('{"files": ["swarm.csv"]}')
    (run / "swarm.csv").write_text("t\n")
    with mock.patch("workbench.feasibility.grid.sweep_executor", side_effect=AssertionError("a map started")):
        line = one_line(main([*BASE, "--out", "run", "--resume"]), capsys)
    assert "no settings.json" in line or SETTINGS_FILE in line
    assert sorted(p.name for p in run.iterdir()) == ["run.json", "swarm.csv"]
    assert (run / "run.json").read_text() == '{"files": ["swarm.csv"]}'


# --------------------------------------------------------------------------- signals
@pytest.mark.slow  # a process pool started and signalled (~2 s)
def test_workers_leave_sigterm_and_sigint_to_the_parent():
    """A SIGTERM sent to the whole group (``timeout``, a batch system) killed the workers under
    the parent (a broken pool) instead of stopping the run like Ctrl-C."""
    code = ("import os, signal, sys; from workbench.executors import _worker_init; "
            "_worker_init(os.getppid()); "
            "sys.stderr.write(repr([signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stderr.strip() == repr([signal.SIG_IGN, signal.SIG_IGN]), p.stderr


# --------------------------------------------------------------------------- warnings
def _point(T, status):
    return PointResult(T, 5.0, None, None, None, None, 0, status, 0.1)


def test_grid_warnings_one_per_cause():
    S = PointStatus
    results = [_point(5.0, S.OK), _point(6.0, S.OUT_OF_REACH), _point(7.0, S.OUT_OF_REACH),
               _point(8.0, S.TRANSIENT_OUT_OF_REACH), _point(9.0, S.DIVERGED)]
    w = grid_warnings(results, [(10.0, 5.0, "RuntimeError: boom")], 200.0)
    assert [x.code for x in w] == [WarningCode.SOLVER_NOT_CONVERGED, WarningCode.SOLVER_NOT_CONVERGED,
                                   WarningCode.INCOMPLETE, WarningCode.INCOMPLETE]
    assert "2 of 6 points out of reach" in w[0].message and "T=6 J=5, T=7 J=5" in w[0].message
    assert "boom" in w[3].message
    assert grid_warnings([_point(5.0, "ok")], [], 200.0) == ()


@pytest.mark.slow  # one 2-point map at 0.5 s (about 30 s without the JIT)
def test_out_of_reach_points_are_warnings(tmp_path):
    """Points out of reach were reported in the table only: exit 0, nothing on stderr."""
    from tests.hardening.conftest import run_workbench

    args = ["feasibility", "--grid", "--T", "5", "--J", "5,20", "--u-upper", "5", "--set", "t_final=0.5",
            "--workers", "1", "--no-plots", "--quiet", "--json"]
    rc, out, err = run_workbench(*args, "--out", str(tmp_path / "a"), timeout=600)
    doc = json.loads(out)
    assert rc == 0 and [p["status"] for p in doc["points"]] == ["out_of_reach"] * 2
    assert [w["code"] for w in doc["warnings"]] == ["solver_not_converged"]
    assert err.strip().splitlines() == [f"workbench feasibility: warning [solver_not_converged]: "
                                        f"{doc['warnings'][0]['message']}"]
    rc, _, err = run_workbench(*args, "--out", str(tmp_path / "a"), "--resume", "--strict", timeout=600)
    assert rc == 3 and "solver_not_converged" in err  # taken from the file: the same warning


# --------------------------------------------------------------------------- fuzz
_CELLS = st.sampled_from(["", "5.0", "5", "-1", "1e3", "1_0", "inf", "nan", "scan", "bisection", "ok", "magic",
                          "out_of_reach", "diverged", "\u0662", "0x1", " 1", '"', '""', "1" * 30, "\x00", "é"])
_ROWS = st.lists(st.lists(_CELLS, min_size=0, max_size=18).map(lambda cells: ",".join(cells)), max_size=6)


@settings(FUZZ, max_examples=10_000 if LONG else 100)
@given(header=st.sampled_from([",".join(COLUMNS), ",".join(POINT_COLUMNS), "", "T_des,J_des"]), rows=_ROWS,
       newline=st.booleans(), noise=st.binary(max_size=8))
def test_fuzz_resume_readers(tmp_path_factory, header, rows, newline, noise):
    """The resume file readers accept a file or raise InputError; the file never changes."""
    folder = tmp_path_factory.mktemp("fz")
    data = ("\n".join([header, *rows]) + ("\n" if newline else "")).encode("utf-8") + noise
    for name, reader in (("feasibility.csv", read_results), ("5_5.csv", read_point_scan)):
        path = folder / name
        path.write_bytes(data)
        try:
            reader(path)
        except InputError:
            pass
        assert path.read_bytes() == data


_FLAGS = {
    "--T": ["5", "5:20:3", "1_0", "0", "-5", "nan", "5,5", "5:20:0", "\u0665", ""],
    "--J": ["5", "5,10", "1e400", "5:20:1_0", "x"],
    "--u-upper": ["200", "1e300", "-1", "0", "inf", "5", "1_0"],
    "--u-transient": ["10", "1000", "0", "nan"],
    "--resolution": ["0.05", "1e-12", "1e6", "0", "-1", "5e-324"],
    "--tolerance": ["0.025", "1e9", "0", "1e-300", "nan"],
    "--t-settle": ["0", "5", "10", "-1", "inf"],
    "--workers": ["1", "0", "1_0", "-2", "999", "x"],
    "--method": ["scan", "bisection", "magic"],
    "--shape-lower": ["-1", "0", "1", "-1,1_0", "x"],
    "--shape-upper": ["1", "0", "-1"],
    "--set": ["allocation=pinv", "allocation=saturated", "T_des=3", "u_max=3", "t_final=0.5", "t_final=-1",
              "dt=0", "bogus.key=1", "t_final=1e400"],
}


class _Started(Exception):
    """Raised in place of the map: the argv passed every check."""


#: each example loads the scenario (about 0.3 s): a short in-suite run, 10 000 with WORKBENCH_FUZZ_LONG=1
ARGV_FUZZ = settings(FUZZ, max_examples=10_000 if LONG else 12)


@ARGV_FUZZ
@given(flags=st.lists(st.sampled_from(sorted(_FLAGS)).flatmap(lambda f: st.tuples(st.just(f), st.sampled_from(
    _FLAGS[f]))), max_size=5),
       switches=st.lists(st.sampled_from(["--resume", "--force", "--jit", "--no-jit", "--grid"]), max_size=2))
@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_fuzz_feasibility_argv(tmp_path_factory, flags, switches):
    """Generated flag combinations: exit 2 with one line, or the map starts (replaced here by
    _Started: only the validation layer runs); never a traceback."""
    import contextlib
    import io

    folder = tmp_path_factory.mktemp("argv")
    argv = ["feasibility", "--grid", "--no-plots", "--quiet", "--out", str(folder / "map"), *switches]
    for flag, value in flags:
        argv += [f"{flag}={value}"]
    err = io.StringIO()
    with mock.patch("workbench.feasibility.grid._run", side_effect=_Started), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except _Started:
            return
        except SystemExit as exc:  # argparse: a usage error
            code = exc.code
    assert code == 2 and len(err.getvalue().strip().splitlines()) == 1, (argv, err.getvalue())
    assert not (folder / "map").exists()


def test_fuzz_is_short_in_the_suite():
    assert LONG or ARGV_FUZZ.max_examples <= 200
