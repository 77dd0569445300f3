"""Where independent runs go: a local process pool or a Dask distributed cluster (one executor for
every sweep: the feasibility map, the studies, the design validation).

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

#: local worker processes allowed per core
MAX_WORKERS_PER_CORE = 4
#: how long a scheduler may take to answer before the run fails
CONNECT_TIMEOUT_S = 5.0


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG), so a
    killed run (even SIGKILL) leaves no worker behind; elsewhere a no-op."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _worker_init(parent_pid: int) -> None:
    """Worker initializer.

    - A worker's stdout goes to /dev/null for good: the parent's stdout carries the verb's result
      (a table or JSON); solver text from workers (qpOASES writes some outside any call, e.g. at
      exit) must never reach it.  stderr is kept.
    - Ctrl-C and SIGTERM are the parent's to handle (it stops the workers, keeps every finished
      point and exits 130): a worker ignores both, so a signal sent to the whole process group
      (a terminal's Ctrl-C, ``timeout``, a batch system) neither prints a worker's traceback nor
      breaks the pool under the parent.
    - The worker dies with its parent (:func:`_die_with_parent`).
    """
    import signal
    import sys

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    sys.stdout = open(os.devnull, "w")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent(parent_pid)


def stop_pool(pool: ProcessPoolExecutor, grace: float = 2.0) -> None:
    """Stop a process pool now: queued work dropped, workers killed (SIGKILL: they ignore SIGTERM,
    :func:`_worker_init`, and hold nothing durable: the parent writes every result), then waited
    for up to ``grace`` seconds each.  The worker list is taken *before* ``shutdown``, which clears it."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(grace)
            if proc.is_alive():
                proc.kill()
                proc.join(grace)


@contextlib.contextmanager
def local_executor(workers: int | None = None) -> Iterator[Executor]:
    """A process pool of ``workers`` (default: all cores) spawned processes."""
    n = default_workers() if workers is None else workers
    if n < 1:
        raise InputError("--workers", f"must be >= 1, got {n}")
    if n > MAX_WORKERS_PER_CORE * default_workers():
        raise InputError("--workers", f"{n} processes on {default_workers()} core(s); at most "
                                      f"{MAX_WORKERS_PER_CORE * default_workers()} (each loads CasADi)")
    pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        # interrupted (Ctrl-C, SIGTERM) or failed: drop queued points and stop the workers now
        # rather than letting them finish points nobody will record
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _check_address(address: str) -> None:
    """Refuse a malformed scheduler address before ``Client`` sees it: a Client that fails inside
    its constructor hangs 10 s in ``__del__`` and prints a traceback at exit."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, location = parse_address(address)
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r} (known: {', '.join(sorted(backends))})")
        if scheme in ("tcp", "tls", "ws", "wss"):
            host, port = parse_host_port(location)
            if not host or not 0 < int(port) < 65536:
                raise ValueError("expected HOST:PORT with a port in 1..65535")
    except (ValueError, TypeError) as exc:
        raise InputError("--scheduler", f"bad address {address!r}: {exc}") from None


@contextlib.contextmanager
def dask_executor(address: str, timeout: float = CONNECT_TIMEOUT_S) -> Iterator[Executor]:
    """An executor on the Dask scheduler at ``address`` (``tcp://host:8786``)."""
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask is an optional extra
        raise InputError("--scheduler", "needs dask[distributed] (pip install 'workbench[dask]')") from None
    _check_address(address)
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


def _channel_init(parent_pid: int) -> None:
    """Initializer of the progress channel's server process: like a worker, it leaves Ctrl-C and
    SIGTERM to the parent (which shuts it down) and dies with the parent."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent(parent_pid)


@contextlib.contextmanager
def progress_channel() -> Iterator:
    """A queue the tasks of :func:`local_executor` can put progress messages on while they run (a
    manager's queue proxy: picklable into a task, e.g. a
    :class:`~workbench.feasibility.point.PointProgress`); its server process is shut down when the
    block ends, and dies with this process."""
    from multiprocessing.managers import SyncManager

    manager = SyncManager(ctx=multiprocessing.get_context("spawn"))
    manager.start(initializer=_channel_init, initargs=(os.getpid(),))
    try:
        yield manager.Queue()
    finally:
        with contextlib.suppress(Exception):
            manager.shutdown()


def sweep_executor(workers: int | None = None, scheduler: str | None = None):
    """The executor for a sweep of independent runs (a grid, a study): Dask if ``scheduler`` is given,
    else a local pool of ``workers`` processes."""
    if scheduler is not None:
        if workers is not None:
            raise InputError("--workers", "give either --workers or --scheduler, not both")
        return dask_executor(scheduler)
    return local_executor(workers)
