"""Helpers of the hardening tests: each numbered case of issue 11, rerun as written, must give
exit code 2 and one line (or the correct result), no traceback, no leftover, no damaged result.

Closed-loop runs use a 0.2 s horizon (``--set t_final=0.2``): these tests are about what the
verbs accept, refuse and write, not about the numbers.
"""

import os
import subprocess
import sys

import pytest

from workbench.cli.main import main

SHORT = ["--set", "t_final=0.2", "--quiet", "--no-plots"]


def one_line(code, capsys, expected_code=2):
    """The verb's exit code and stderr are one error line; returns it."""
    captured = capsys.readouterr()
    assert code == expected_code, captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    return lines[0]


def leftovers(folder):
    """Hidden staging folders or probes left in ``folder``."""
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


def run_workbench(*args, timeout=120, cwd=None):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, timeout=timeout,
                       cwd=cwd, env=env)
    return p.returncode, p.stdout, p.stderr


@pytest.fixture
def wb():
    return main
