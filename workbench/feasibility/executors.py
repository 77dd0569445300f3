"""Where grid points run: a local process pool or a Dask distributed cluster.

Both are handed to the grid as a :class:`concurrent.futures.Executor`: the local one is a
``ProcessPoolExecutor`` (spawned workers), the Dask one is ``Client.get_executor()``, whose
futures are ``concurrent.futures`` futures too.  The grid code (submit, as_completed, append)
is therefore one path for both.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Iterator

from workbench.errors import InputError

#: how long a scheduler may take to answer before the run fails
CONNECT_TIMEOUT_S = 5.0


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _silence_worker_stdout() -> None:
    """Worker initializer: a worker's stdout goes to /dev/null for good.

    The parent's stdout carries the verb's result (a table or JSON); solver text from workers
    (qpOASES writes some outside any call, e.g. at exit) must never reach it.  stderr is kept.
    """
    import sys

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    sys.stdout = open(os.devnull, "w")


@contextlib.contextmanager
def local_executor(workers: int | None = None) -> Iterator[Executor]:
    """A process pool of ``workers`` (default: all cores) spawned processes."""
    n = default_workers() if workers is None else workers
    if n < 1:
        raise InputError("--workers", f"must be >= 1, got {n}")
    pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_silence_worker_stdout)
    try:
        yield pool
    except BaseException:
        # interrupted (Ctrl-C) or failed: drop queued points and stop the workers now rather
        # than letting them finish points nobody will record
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        raise
    pool.shutdown(wait=True)


@contextlib.contextmanager
def dask_executor(address: str, timeout: float = CONNECT_TIMEOUT_S) -> Iterator[Executor]:
    """An executor on the Dask scheduler at ``address`` (``tcp://host:8786``)."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask is an optional extra
        raise InputError("--scheduler", "needs dask[distributed] (pip install 'workbench[dask]')") from None
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise InputError("--scheduler", f"no Dask scheduler answered at {address} within {timeout:g} s "
                                         f"({type(exc).__name__})") from None
    except ValueError as exc:
        raise InputError("--scheduler", f"bad address {address!r}: {exc}") from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()


def grid_executor(workers: int | None = None, scheduler: str | None = None):
    """The executor for a grid: Dask if ``scheduler`` is given, else a local pool."""
    if scheduler is not None:
        if workers is not None:
            raise InputError("--workers", "give either --workers or --scheduler, not both")
        return dask_executor(scheduler)
    return local_executor(workers)
