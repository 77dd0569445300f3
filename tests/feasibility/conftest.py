"""Shared settings of the feasibility tests.

Closed-loop tests use a shortened horizon: ``simulation.t_final`` = 8 s (the steady-state window
is its second half, [4, 8] s) instead of the thesis's 20 s, so that the directory runs in a few
minutes on a 2-core machine.  The full-length numbers are in the report and the benchmark.
"""

import os
import subprocess
import sys

import pytest

def run_cli(*args, timeout=600, cwd=None):
    """``workbench feasibility ...`` in a subprocess: (returncode, stdout, stderr)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.run([sys.executable, "-m", "workbench", "feasibility", *args], capture_output=True, text=True,
                       timeout=timeout, cwd=cwd, env=env)
    return p.returncode, p.stdout, p.stderr


@pytest.fixture
def cli():
    return run_cli
