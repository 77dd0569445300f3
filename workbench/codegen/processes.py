"""The compiler's processes and the build lock of :mod:`workbench.codegen.compile`: compilers run
side by side, each in a process group of its own, killed and reaped as a whole when the command is
interrupted (:func:`run_compilers`), and one build of a library at a time across processes
(:func:`build_lock`)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def build_lock(path: Path) -> Iterator[None]:
    """One build of a library at a time, across processes: an exclusive ``flock`` on ``path`` (a
    small file left beside the library).  Processes that need the same library at the same moment
    -- the workers of a map, two test workers, two terminals -- then compile it once: the others
    wait, and load what the first wrote.  Where ``fcntl`` is missing (not POSIX), no lock: each
    process builds its own copy, and :func:`os.replace` still keeps the library whole."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def run_compilers(argvs: list[list[str]], tmp: Path) -> list[tuple[int, str, float]]:
    """Run the compilers side by side, each in a process group of its own: (exit code, stderr,
    seconds) of each, in order.

    The driver starts ``cc1``, ``as`` and ``ld`` as its own children; killing the driver alone
    would leave them running.  On any exception while they run (``KeyboardInterrupt`` from Ctrl-C
    or the CLI's SIGTERM handler, a failure) every group gets SIGKILL and its driver is reaped
    before the exception goes on.  The groups are not the terminal's foreground group, so Ctrl-C
    reaches the compilers only through this, after Python has seen it.  stderr goes to a file in
    ``tmp`` (a pipe could fill while another compiler is waited for)."""
    started = time.perf_counter()
    procs, errs, seconds = [], [], {}
    try:
        for i, argv in enumerate(argvs):
            errs.append(open(tmp / f"stderr{i}.txt", "w+"))
            procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errs[i],
                                          text=True, start_new_session=True))
        while len(seconds) < len(procs):
            for i, proc in enumerate(procs):
                if i not in seconds and proc.poll() is not None:
                    seconds[i] = time.perf_counter() - started
            time.sleep(0.005)
    except BaseException:
        for proc in procs:
            kill_group(proc)
        raise
    finally:
        for fh in errs:
            fh.close()
    return [(proc.returncode, (tmp / f"stderr{i}.txt").read_text(), seconds[i]) for i, proc in enumerate(procs)]


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process group led by ``proc`` (its pid is the group's id) and reap ``proc``."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):  # the group is gone already
        pass
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL is not refused
        pass
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


__all__ = ["build_lock", "kill_group", "run_compilers"]
