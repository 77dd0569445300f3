"""A script that starts a sweep without ``if __name__ == "__main__":`` (workbench/executors.py).

Spawned workers import the main module; without the guard each worker ran the script again and
tried to start its own map on the same, locked, folder: a worker traceback, and the parent got
a "failed" point.  Now the worker exits with one line naming the guard, and the parent raises
with the same hint instead of returning failed points.
"""

import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    from workbench.config.scenario import load_scenario
    from workbench.feasibility import FeasibilitySettings, run_grid

    settings = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4"))
    run_grid(settings, [5.0], [50.0], {out!r}, progress=False, workers=1)
    print("finished")
""")


def test_a_map_started_by_an_unguarded_script_names_the_guard(tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(SCRIPT.format(out=str(tmp_path / "map")))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode != 0 and "finished" not in proc.stdout
    worker_lines = [line for line in proc.stderr.splitlines() if line.startswith("workbench: a worker process")]
    assert len(worker_lines) == 1 and 'if __name__ == "__main__":' in worker_lines[0]
    assert "is locked" not in proc.stderr  # the worker never reached the output folder
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: the worker processes died") and "__main__" in last


@pytest.mark.slow
def test_a_guarded_script_is_not_refused(tmp_path):
    """The check is only for a worker importing the script: the same map under the guard runs."""
    body = SCRIPT.format(out=str(tmp_path / "map")).replace("settings = ", "if __name__ == '__main__':\n    settings = ")
    body = body.replace("\nrun_grid(", "\n    run_grid(").replace('\nprint("finished")', '\n    print("finished")')
    script = tmp_path / "guarded.py"
    script.write_text(body.replace("[50.0]", "[50.0]").replace("load_scenario(\"thesis-3.4\")",
                                   "load_scenario(\"thesis-3.4\", {\"simulation.t_final\": 2.0})"))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "finished" in proc.stdout and "worker process started a sweep" not in proc.stderr
