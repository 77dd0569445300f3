"""Settings of the whole test run (every directory's own ``conftest.py`` adds its fixtures).

Two tiers (issue 20):

- ``python3 -m pytest`` -- the full suite (the README's command and ``.ci/run``'s);
- ``python3 -m pytest -m "not slow"`` -- the fast tier, under 2 minutes on 2 cores, which still
  imports and exercises every module of ``workbench``.

A test is marked ``@pytest.mark.slow`` (or a whole file, ``pytestmark = pytest.mark.slow``) when it
builds JIT code (``--jit``, ``Compile.JIT``: a cold build is tens of seconds on 2 cores), reruns a
study, needs a feasibility map fixture, or runs a closed loop of several seconds.  A slow test
keeps a fast sibling in the fast tier where its module would otherwise go unexercised (a short
``t_final``, interpreted).

**One JIT cache per test run.**  Unless ``$WORKBENCH_CACHE`` is already set (then that folder is
used and kept: set it to reuse compiled libraries between runs), it points at one new temporary
folder for the whole run, set here before any test is collected, so every JIT build of the run --
in this process, in the subprocesses the CLI tests start (they inherit the environment) and in
their worker processes -- compiles a Function once and loads it from there afterwards, and no run
reads or fills the user's own cache (``~/.cache/workbench/jit``).  The folder is removed at the
end of the run.  Tests about the cache itself (a cold build, a missing compiler) set their own
folder with ``monkeypatch.setenv("WORKBENCH_CACHE", ...)``.

**Fixtures computed once per run, across workers.**  A session fixture runs once per xdist
worker, so an expensive one (the acceptance map) would be computed by each worker whose files
ask for it.  :func:`computed_once` keeps its result in one folder of the run
(``$WORKBENCH_TEST_SHARED``, made by the controller and removed at the end): the first worker to
ask computes it under a lock, the others wait and read it.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import tempfile

import fcntl
from pathlib import Path
from typing import Callable

import pytest

_OWN_CACHE: str | None = None
_OWN_SHARED: str | None = None
#: the run's folder of :func:`computed_once` (inherited by the xdist workers)
SHARED_VARIABLE = "WORKBENCH_TEST_SHARED"


def computed_once(key: str, compute: Callable[[Path], None]) -> Path:
    """The folder ``$WORKBENCH_TEST_SHARED/key``, filled by ``compute(folder)`` once per test run,
    whichever worker asks first (the others wait on the lock, then read).  A compute that raised
    leaves nothing marked done, so the next asker retries and fails the same way on its own."""
    root = Path(os.environ[SHARED_VARIABLE])
    folder = root / key
    done = root / f"{key}.done"
    with open(root / f"{key}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            compute(folder)
            done.touch()
    return folder

# Bytecode is cached even where the environment sets PYTHONDONTWRITEBYTECODE (this machine's image
# does): without it every test process -- each xdist worker and each CLI subprocess a test starts
# -- compiles the library and re-rewrites every test module's asserts from source (15 s of a
# worker's collection, 9 s with the cache).  The ``__pycache__`` folders are git-ignored.
sys.dont_write_bytecode = False
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

#: fixtures whose set-up alone is slow: (where it is defined, its name) -> why.  Every test that
#: uses one is marked ``slow`` at collection (tests/feasibility/test_acceptance.py and the two
#: JIT tests of tests/core/test_lanes.py also carry the mark themselves; this catches a new test
#: that asks for the fixture)
SLOW_FIXTURES = {
    ("tests/feasibility/", "grid"): "the 2x2 acceptance map: a JIT map in a subprocess",
    ("tests/core/test_lanes.py", "engines"): "two JIT engines of thesis-3.4 (saturated, pinv)",
    ("tests/studies/test_section_3_4.py", "report"): "the Section 3.4 study rerun (short mode)",
    ("tests/core/test_cli_simulate.py", "base_run"): "the README's default simulate (20 s simulated, figures)",
    ("tests/identification/test_design_round2.py", "small_run"): "a design-experiment through the CLI, a subprocess",
}


def pytest_configure(config):
    global _OWN_CACHE, _OWN_SHARED
    # pytest-xdist's workers ignore SIGINT (Ctrl-C goes to the controller), and an ignored signal
    # stays ignored across exec: the CLI subprocesses that the interrupt tests start would then
    # never see their SIGINT.  A handled signal is reset to its default across exec instead.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    # every JIT library at -O1 (workbench.codegen.compile.OPTIMISATION_VARIABLE): less than half
    # the cold builds (the lane kernels 40 s -> 17 s), the same bits (tests/test_portability.py)
    os.environ.setdefault("WORKBENCH_JIT_OPTIMISATION", "fast-build")
    if not os.environ.get("WORKBENCH_CACHE"):
        _OWN_CACHE = tempfile.mkdtemp(prefix="workbench-test-jit-")
        os.environ["WORKBENCH_CACHE"] = _OWN_CACHE
    if not os.environ.get(SHARED_VARIABLE):  # the controller (or a run without xdist); workers inherit it
        _OWN_SHARED = tempfile.mkdtemp(prefix="workbench-test-shared-")
        os.environ[SHARED_VARIABLE] = _OWN_SHARED


@pytest.hookimpl(tryfirst=True)  # before -m "not slow" deselects
def pytest_collection_modifyitems(config, items):
    for item in items:
        for (where, name), why in SLOW_FIXTURES.items():
            if name in getattr(item, "fixturenames", ()) and item.nodeid.startswith(where):
                item.add_marker(pytest.mark.slow(reason=why))


def pytest_report_header(config):
    kept = "a temporary folder of this run" if _OWN_CACHE else "set by the user, kept"
    return f"workbench JIT cache: {os.environ.get('WORKBENCH_CACHE')} ({kept})"


def pytest_unconfigure(config):
    global _OWN_CACHE, _OWN_SHARED
    if _OWN_SHARED is not None:
        os.environ.pop(SHARED_VARIABLE, None)
        shutil.rmtree(_OWN_SHARED, ignore_errors=True)
        _OWN_SHARED = None
    if _OWN_CACHE is not None:
        if os.environ.get("WORKBENCH_CACHE") == _OWN_CACHE:
            del os.environ["WORKBENCH_CACHE"]
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
        _OWN_CACHE = None
