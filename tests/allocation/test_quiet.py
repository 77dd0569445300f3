"""quiet_stdout: solver text hidden from Python and C stdout, and its /dev/null closed at exit (an
unclosed file was a ResourceWarning at the end of every run that had called a solver)."""

from __future__ import annotations

import subprocess
import sys

CODE = """
from workbench.allocation._quiet import quiet_stdout
with quiet_stdout():
    print("hidden")
print("shown")
"""


def test_quiet_hides_and_leaves_no_unclosed_file():
    proc = subprocess.run([sys.executable, "-X", "dev", "-c", CODE], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "shown\n"
    assert "ResourceWarning" not in proc.stderr, proc.stderr
