"""Issue 11, case 8: SIGTERM on simulate kept nothing, whereas SIGINT kept the results.

And a stop that lands after the run was computed (found on a fast AMD EPYC, where the 200 s run
of the first test ended before its signal): it came out of CasADi's SWIG wrapper as
``NotImplementedError`` with a traceback (exit 1), and the computed run was lost.  Now the run is
written whole first, and an error after a stop request is the interrupt (workbench.interrupts).
"""

import json
import os
import signal
import subprocess
import sys
import time
from unittest import mock

import pytest

from workbench.cli.main import main
from workbench.systems.closed_loop import ClosedLoop

#: a short run: the tests below stop it from inside
TINY = ["--no-plots", "--json", "--set", "t_final=0.2"]


@pytest.mark.slow
def test_sigterm_keeps_the_results(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "simulate", "--out", str(out), "--no-plots", "--json",
                             "--set", "t_final=2000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # the first progress line: the run has started.  A cold JIT cache (a run this long compiles
    # under auto) puts the build's notice lines before it: nothing else may come first
    seen = []
    while not seen or seen[-1].startswith("workbench simulate: compiling "):
        seen.append(proc.stderr.readline())
    first = "".join(seen)
    assert seen[-1].startswith("simulate thesis-3.4:"), first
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


def test_a_stop_while_the_run_is_written_waits_for_it(tmp_path, capsys):
    """SIGTERM once the run is computed (here: as its result is assembled): the note, the run
    written whole (status completed: it did finish), then exit 130 saying so."""
    real = ClosedLoop.result

    def result_then_signal(self, traj):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(self, traj)

    out = tmp_path / "run"
    with mock.patch.object(ClosedLoop, "result", result_then_signal):
        code = main(["simulate", *TINY, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 130, err
    assert "stopping once the finished run is written" in err and "written whole" in err
    assert "Traceback" not in err
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    assert (out / "swarm.csv").exists()
    assert signal.getsignal(signal.SIGTERM) is not None  # put back, not left as the CLI's


def test_an_interrupt_that_casadi_turns_into_another_error_is_the_interrupt(tmp_path, capsys):
    """What CasADi's SWIG wrapper does to a KeyboardInterrupt raised while it converts arguments:
    NotImplementedError.  After a stop request any error is reported as the interrupt: exit 130,
    one line, no traceback."""
    def mangled(self, progress=None):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        except KeyboardInterrupt:
            raise NotImplementedError("Wrong number or type of arguments for function 'Function_call'.") from None
        raise AssertionError("the handler did not raise")

    before = signal.getsignal(signal.SIGTERM)
    with mock.patch.object(ClosedLoop, "trajectory", mangled):
        code = main(["simulate", *TINY, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 130 and err.strip().splitlines() == ["workbench simulate: interrupted; results computed so far "
                                                        "were kept"], err
    assert signal.getsignal(signal.SIGTERM) is before


def test_the_same_error_without_a_stop_request_is_not_hidden(tmp_path):
    with mock.patch.object(ClosedLoop, "trajectory", side_effect=NotImplementedError("a real bug")):
        with pytest.raises(NotImplementedError, match="a real bug"):
            main(["simulate", *TINY, "--out", str(tmp_path / "run")])
