"""Issue 11, case 8: SIGTERM on simulate kept nothing, whereas SIGINT kept the results."""

import json
import signal
import subprocess
import sys
import time

import pytest


@pytest.mark.slow
def test_sigterm_keeps_the_results(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "simulate", "--out", str(out), "--no-plots", "--json",
                             "--set", "t_final=200"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()  # the first progress line: the run has started
    assert first.startswith("simulate thesis-3.4:"), first
    time.sleep(1)
    proc.send_signal(signal.SIGTERM)
    stdout, err = proc.communicate(timeout=60)
    err = first + err
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and (out / "swarm.csv").exists()
    assert json.loads(stdout)["status"] == "interrupted"
    assert "\r" not in err and "nan" not in err  # progress into a pipe: plain lines, no nan ETA
