"""Issue 11, cases 2, 3 and 8 (--scheduler): feasibility runs stop cleanly, keep every finished
point, leave no process behind, lock their folder and resume only what they can check.

The signal tests run a tiny map (``simulation.t_final`` = 1 s, tolerance 1.0, one worker) in a
subprocess: the point is the bookkeeping, not the numbers.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.hardening.conftest import run_workbench
from workbench.config.scenario import load_scenario
from workbench.errors import InputError
from workbench.feasibility import FeasibilitySettings, run_grid
from workbench.feasibility.grid import SETTINGS_FILE
from workbench.feasibility.store import COLUMNS, read_results
from workbench.io import OutputFolder, atomic_write_json

ARGS = ["feasibility", "--grid", "--T", "5,10,15,20", "--J", "5", "--workers", "1", "--tolerance", "1.0",
        "--no-plots", "--set", "simulation.t_final=1"]
ROW = "5.0,5.0,13.0,19.0,2,4.5,18.0,18.0,1,0.0,12.5,19.4,3,scan,ok,1.0\n"


def settings():
    return FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"simulation.t_final": 3.0}), tolerance=1.0)


def folder_with(tmp_path, body, with_settings=True):
    out = tmp_path / "m"
    out.mkdir()
    atomic_write_json(out / "run.json", {"files": ["feasibility.csv", "settings.json"]})  # a map's folder
    if with_settings:
        atomic_write_json(out / SETTINGS_FILE, settings().identity())
    (out / "feasibility.csv").write_text(",".join(COLUMNS) + "\n" + body)
    return out


def test_resume_refuses_a_folder_without_settings(tmp_path):
    """If settings.json was deleted, --resume silently mixed runs made with different settings."""
    out = folder_with(tmp_path, ROW, with_settings=False)
    with pytest.raises(InputError, match="no settings.json"):
        run_grid(settings(), [5.0], [5.0], out, resume=True, progress=False)


@pytest.mark.parametrize("body, words", [
    (ROW + ROW, "duplicate row"),
    (ROW + "10.0,5.0,x,19.0,2,4.5,18.0,18.0,1,0.0,12.5,19.4,3,scan,ok,1.0\n", "u_sat_min = 'x'"),
    (ROW + "10.0,5.0,13.0,19.0,2,4.5,18.0,18.0,1,0.0,12.5,19.4,3.5,scan,ok,1.0\n", "n_runs"),
    (ROW + "10.0,5.0,13.0,19.0,2,4.5,18.0,18.0,1,0.0,12.5,19.4,3,scan,fine,1.0\n", "status"),
    (ROW + "-10.0,5.0,13.0,19.0,2,4.5,18.0,18.0,1,0.0,12.5,19.4,3,scan,ok,1.0\n", "T_des"),
    (ROW + "10.0,5.0,13.0\n", "cells"),
])
def test_resume_refuses_bad_rows_naming_the_row(tmp_path, body, words):
    """Two --resume on one folder left 10 rows for 6 points, and a third --resume accepted them."""
    out = folder_with(tmp_path, body)
    with pytest.raises(InputError) as exc:
        run_grid(settings(), [5.0, 10.0], [5.0], out, resume=True, progress=False)
    assert exc.value.key.endswith("feasibility.csv:3") and words in exc.value.message
    assert read_results.__doc__  # the file itself is untouched:
    assert (out / "feasibility.csv").read_text().endswith(body)


def test_a_locked_folder_is_refused(tmp_path):
    """Two feasibility --resume on one folder at once both computed the same points."""
    out = folder_with(tmp_path, ROW)
    with OutputFolder(out, keep=True):
        with pytest.raises(InputError, match="locked"):
            run_grid(settings(), [5.0], [5.0], out, resume=True, progress=False)


@pytest.mark.slow  # a CLI subprocess waiting on a scheduler
def test_bad_scheduler_is_one_line_without_hang_or_traceback(tmp_path):
    """A bad --scheduler gave a good message, then a 10 s hang and a Client.__del__ traceback."""
    rc, out, err = run_workbench("feasibility", "--grid", "--T", "5", "--J", "5", "--out", str(tmp_path / "o"),
                                 "--scheduler", "foo://bar", timeout=60)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "--scheduler" in err and "__del__" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("address", ["foo://bar", "garbage", "tcp://host", "tcp://host:99999", "tcp://:8786"])
def test_malformed_address_never_reaches_the_client(monkeypatch, address):
    """The hang and the traceback came from a Client that failed inside its constructor: a
    malformed address is refused before any Client exists (checked on the mechanism)."""
    import distributed

    from workbench import executors

    def no_client(*a, **k):
        raise AssertionError("Client constructed for a malformed address")

    monkeypatch.setattr(distributed, "Client", no_client)
    with pytest.raises(InputError) as exc:
        with executors.dask_executor(address):
            pass
    assert exc.value.key == "--scheduler" and "bad address" in exc.value.message


def _rows(path):
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return "\nState:\tZ" not in fh.read()
    except FileNotFoundError:
        return False


def _start_and_wait_for_a_point(out):
    proc = subprocess.Popen([sys.executable, "-m", "workbench", *ARGS, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and not _rows(out / "feasibility.csv"):
        time.sleep(0.1)
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    return proc, [int(c) for c in children]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGTERM_GROUP"])  # SIGINT (Ctrl-C) takes the same path
def test_stop_keeps_finished_points_and_leaves_no_worker(tmp_path, how):
    """Ctrl-C and SIGTERM waited for the point in flight and then threw it away (pool.shutdown()
    cleared pool._processes before the terminate loop).  Both are KeyboardInterrupt in the parent
    (cli/main.py turns SIGTERM into it); tests/feasibility/test_resume.py sends SIGINT."""
    out = tmp_path / "map"
    proc, children = _start_and_wait_for_a_point(out)
    assert proc.poll() is None and children, "the map finished before it could be stopped"
    done = _rows(out / "feasibility.csv")
    if how == "SIGINT":
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
    elif how == "SIGTERM_GROUP":  # `timeout`, a batch system: the workers get it too, and ignore it
        os.killpg(proc.pid, signal.SIGTERM)
    else:
        proc.send_signal(signal.SIGTERM)
    # the stop is checked on the mechanism (workers terminated, point in flight not awaited), not by a
    # wall-clock assert; the time it takes (1.2 s measured) is in the session notes
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    kept = _rows(out / "feasibility.csv")
    assert kept[: len(done)] == done and 1 <= len(kept) < 4
    deadline = time.monotonic() + 5
    while any(_alive(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(c) for c in children), "a worker outlived the run"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert json.loads((out / "run.json").read_text())["command"].startswith("workbench feasibility")


@pytest.mark.slow
def test_sigkill_leaves_no_orphan(tmp_path):
    """After a SIGKILL, the spawn worker and the resource tracker stayed alive for ever."""
    proc, children = _start_and_wait_for_a_point(tmp_path / "map")
    assert children
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 10
    while any(_alive(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(c) for c in children), "orphans left after SIGKILL"
