"""Durable results: a run interrupted after some points, then rerun with --resume.

Tiny closed loop (``simulation.t_final`` = 3 s, bisection tolerance 1.0): this test is about
bookkeeping, not numbers.
"""

import csv
import signal
import subprocess
import sys
import time

import pytest

T_VALUES = (5.0, 7.5, 10.0, 12.5, 15.0, 17.5)  # enough points that the interrupt lands mid-map
ARGS = ["--grid", "--T", ",".join(f"{t:g}" for t in T_VALUES), "--J", "5", "--workers", "1", "--tolerance", "1.0",
        "--resolution", "0.5", "--jit", "--no-plots", "--set", "simulation.t_final=3"]


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow  # a JIT map in a subprocess, interrupted, then resumed
def test_interrupt_then_resume(cli, tmp_path):
    out = tmp_path / "map"
    csv_path = out / "feasibility.csv"
    parent = signal.getsignal(signal.SIGINT)
    # the child starts with Ctrl-C's default disposition whatever this process has (an ignored
    # SIGINT is inherited, and Python then never raises KeyboardInterrupt)
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "feasibility", *ARGS, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 240
    while time.time() < deadline:
        if csv_path.exists() and len(rows(csv_path)) >= 1:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (f"parent's SIGINT handler {parent!r}", err)
    assert "interrupted" in err
    before = rows(csv_path)
    assert len(before) >= 1 and len(before) < len(T_VALUES), "interrupt came too late to test resume"
    assert not (out / "fit.json").exists()

    # without --resume or --force the results are kept and the run refused
    rc, _, err = cli(*ARGS, "--out", str(out))
    assert rc == 2 and "--resume" in err
    assert rows(csv_path) == before

    rc, stdout, err = cli(*ARGS, "--out", str(out), "--resume")
    assert rc == 0, err
    after = rows(csv_path)
    n_before = len(before)
    assert f"computed {len(T_VALUES) - n_before}, taken from the file {n_before}" in stdout
    keys = [(float(r["T_des"]), float(r["J_des"])) for r in after]
    assert sorted(keys) == [(t, 5.0) for t in T_VALUES]  # every point exactly once
    assert after[:n_before] == before  # finished rows untouched (same wall_s: not recomputed)
    assert (out / "fit.json").exists()

    # resuming a complete map computes nothing
    rc, stdout, _ = cli(*ARGS, "--out", str(out), "--resume")
    assert rc == 0 and f"computed 0, taken from the file {len(T_VALUES)}" in stdout
    assert rows(csv_path) == after


def test_resume_refuses_other_settings_and_a_cut_line(tmp_path):
    import pytest

    from workbench.config.scenario import load_scenario
    from workbench.errors import InputError
    from workbench.feasibility import FeasibilitySettings, run_grid
    from workbench.feasibility.grid import SETTINGS_FILE
    from workbench.feasibility.store import COLUMNS, read_results
    from workbench.io import atomic_write_json

    s = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"simulation.t_final": 3.0}), tolerance=1.0)
    out = tmp_path / "m"
    out.mkdir()
    atomic_write_json(out / "run.json", {"files": ["feasibility.csv", "settings.json"]})  # a map's folder
    atomic_write_json(out / SETTINGS_FILE, s.identity())
    good = "5.0,5.0,13.0,14.0,2,4.5,18.0,18.5,1,0.01,12.5,19.4,300,scan,ok,1.0\n"
    cut = ",".join(COLUMNS) + "\n" + good + "10.0,5.0,2"  # cut by a crash
    (out / "feasibility.csv").write_text(cut)
    other = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"simulation.t_final": 3.0}), tolerance=0.5)
    with pytest.raises(InputError, match="tolerance"):
        run_grid(other, [5.0], [5.0], out, resume=True, progress=False)
    # a file it cannot parse whole is an error naming file:line, and is never truncated
    with pytest.raises(InputError, match="no final newline") as exc:
        run_grid(s, [5.0], [5.0], out, resume=True, progress=False)
    assert exc.value.key.endswith("feasibility.csv:3")
    assert (out / "feasibility.csv").read_text() == cut
    (out / "feasibility.csv").write_text(cut[: cut.rindex("\n") + 1])  # the user deletes the cut line
    run = run_grid(s, [5.0], [5.0], out, resume=True, progress=False)  # nothing to compute
    assert run.computed == () and run.skipped == ((5.0, 5.0),)
    assert (out / "feasibility.csv").read_text().endswith(good)
    assert len(read_results(out / "feasibility.csv")) == 1


def test_a_map_computed_interpreted_resumes_under_any_compile(tmp_path):
    """How the step runs is not part of a map's identity: neither the settings' ``compile`` nor
    the scenario's ``simulation.compile`` (the committed maps say "none": they were written before
    ``auto`` became the default, issue 24)."""
    from workbench.config.scenario import load_scenario
    from workbench.config.settings import Compile
    from workbench.feasibility import FeasibilitySettings, run_grid
    from workbench.feasibility.grid import SETTINGS_FILE
    from workbench.feasibility.store import COLUMNS
    from workbench.io import atomic_write_json

    old = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"simulation.t_final": 3.0,
                                                                         "simulation.compile": "none"}),
                                            tolerance=1.0, compile=Compile.NONE)
    out = tmp_path / "m"
    out.mkdir()
    atomic_write_json(out / "run.json", {"files": ["feasibility.csv", "settings.json"]})
    doc = old.identity()
    doc["compile"] = "none"  # as a settings.json of an older version had it
    doc["scenario"]["simulation"]["compile"] = "none"
    atomic_write_json(out / SETTINGS_FILE, doc)
    (out / "feasibility.csv").write_text(",".join(COLUMNS) + "\n"
                                         "5.0,5.0,13.0,14.0,2,4.5,18.0,18.5,1,0.01,12.5,19.4,300,scan,ok,1.0\n")
    new = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"simulation.t_final": 3.0}), tolerance=1.0)
    assert new.compile is Compile.AUTO
    run = run_grid(new, [5.0], [5.0], out, resume=True, progress=False)
    assert run.computed == () and run.skipped == ((5.0, 5.0),)
