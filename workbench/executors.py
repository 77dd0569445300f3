"""Where independent runs go: a local process pool or a Dask distributed cluster (one executor for
every sweep: the feasibility map, the studies, the design validation).

Both are handed to a sweep as a :class:`concurrent.futures.Executor`: the local one is a
``ProcessPoolExecutor`` (spawned workers), the Dask one is ``Client.get_executor()``, whose
futures are ``concurrent.futures`` futures too.  A sweep's code (submit, as_completed, append)
is therefore one path for both.

- :func:`sweep_executor` opens one (``--workers N`` or ``--scheduler ADDRESS``, exclusive);
  :func:`parse_workers` reads ``--workers``.
- :func:`run_jobs` maps :class:`Job` s (picklable top-level functions and their inputs) over it,
  with progress, and returns their results in the jobs' order whatever order they finish in.
- :class:`AppendLog` is a durable record of finished work, one line each, flushed and fsync'ed
  as it is written (``feasibility.csv`` is one); :class:`JobLog` is such a record of a study's
  finished jobs (JSON lines), so that an interrupted study keeps what it computed and a rerun
  continues (``run_jobs(..., log=)``).  The feasibility map keeps its own loop: it also writes
  each point's scan and shows the progress inside a running point.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import re
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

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


#: what a worker prints when it finds itself starting a sweep while it imports the user's script
UNGUARDED = ("a worker process started a sweep while it imported the main script: call it under "
             "`if __name__ == \"__main__\":` (worker processes are spawned, and each imports the main module)")


def refuse_unguarded_start() -> None:
    """Stop a spawned worker that is re-running the user's script.

    A spawned worker imports the main module as ``__mp_main__`` before it takes any task; a script
    that starts a sweep at its top level (no ``if __name__ == "__main__":`` guard) would then start
    another sweep inside each worker -- in the grid's case on the same, locked, output folder.
    Called where a sweep starts: in the parent it does nothing; in such a worker it exits with one
    line (:data:`UNGUARDED`, no traceback), and the parent reports the workers' failure with the same
    hint (:func:`local_executor`)."""
    # the flag multiprocessing's own check (spawn._check_not_importing_main) reads: set while a
    # spawned process unpickles its preparation data and imports the main module
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise SystemExit(f"workbench: {UNGUARDED}")


@contextlib.contextmanager
def local_executor(workers: int | None = None) -> Iterator[Executor]:
    """A process pool of ``workers`` (default: all cores) spawned processes."""
    refuse_unguarded_start()
    n = default_workers() if workers is None else check_workers(workers)
    pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    try:
        yield pool
    except BrokenProcessPool as exc:  # the workers died: say the likeliest reason
        stop_pool(pool)
        raise RuntimeError(f"the worker processes died ({exc}); if they printed 'started a sweep while it "
                           f"imported the main script', {UNGUARDED.partition(': ')[2]}") from exc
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


def check_workers(n: int) -> int:
    """``n`` local worker processes, or an InputError naming ``--workers``: at least 1, at most
    :data:`MAX_WORKERS_PER_CORE` per core."""
    if n < 1:
        raise InputError("--workers", f"must be >= 1, got {n}")
    if n > MAX_WORKERS_PER_CORE * default_workers():
        raise InputError("--workers", f"{n} processes on {default_workers()} core(s); at most "
                                      f"{MAX_WORKERS_PER_CORE * default_workers()} (each loads CasADi)")
    return n


def parse_workers(text: str | None) -> int | None:
    """``--workers`` as given on a command line (None: not given): whole digits in range
    (:func:`check_workers`), checked before anything is computed or written; else an InputError."""
    if text is None:
        return None
    if not re.fullmatch(r"[0-9]{1,18}", str(text).strip()):
        raise InputError("--workers", f"{text!r} is not a whole number")
    return check_workers(int(str(text).strip()))


def add_sweep_arguments(parser) -> None:
    """``--workers N`` and ``--scheduler ADDRESS`` on a study's parser (checked by
    :func:`sweep_executor`, so that a bad value or both is one InputError line, exit 2)."""
    parser.add_argument("--workers", default=None, metavar="N",
                        help="local worker processes (default: all cores); exclusive with --scheduler")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on the Dask scheduler at ADDRESS (e.g. tcp://host:8786; needs workbench[dask])")


# ----------------------------------------------------------------------------- durable records
class AppendLog:
    """An append-only text file of records, one a line, each flushed and fsync'ed as it is written:
    an interrupted run keeps every line it wrote.  ``header`` is written when the file is new."""

    def __init__(self, path: str | os.PathLike, header: str):
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", encoding="utf-8", newline="")
        if new:
            self.write(header + "\n")

    def write(self, lines: str) -> None:
        """Append ``lines`` (each ending in a newline) and make them durable."""
        self._fh.write(lines)
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _plain(value):
    """JSON for numpy scalars and arrays (``.tolist()``: exact floats)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _clip(text: str, width: int = 40) -> str:
    return repr(text) if len(text) <= width else repr(text[:width - 4] + " ...")


class JobLog(AppendLog):
    """``NAME.jsonl``: a study's finished jobs, one JSON line ``{"key": ..., "result": ...}`` each,
    after a first line naming the sweep (``identity``, a JSON object).

    Opening reads the file whole first (:attr:`done`, key to result) and never changes what is in
    it: another identity on line 1, a last line without its newline (a run stopped while writing
    it), a line that is not such a record or a key twice is an InputError naming ``file:line``.
    Results are kept as JSON gives them back (numbers exact, tuples as lists): a job's result is
    the same whether it was just computed or read from the file."""

    def __init__(self, path: str | os.PathLike, identity: dict):
        path = Path(path)
        header = json.dumps(identity, sort_keys=True)
        self.done: dict[str, object] = _read_job_log(path, header) if path.exists() else {}
        super().__init__(path, header)

    def append(self, key: str, result):
        """Record ``result`` of job ``key``; returns it as JSON gives it back."""
        text = json.dumps({"key": key, "result": result}, default=_plain)
        self.write(text + "\n")
        self.done[key] = json.loads(text)["result"]
        return self.done[key]


def _read_job_log(path: Path, header: str) -> dict:
    from workbench.readers import read_text

    text = read_text(path, str(path), what="job log")
    if text == "":
        return {}
    lines = text.split("\n")
    if lines[0] != header:
        raise InputError(f"{path}:1", f"another sweep's record (expected {_clip(header, 200)}, got "
                                      f"{_clip(lines[0], 200)}): use another --out or --force")
    if lines[-1] != "":
        raise InputError(f"{path}:{len(lines)}", f"the last line has no final newline ({_clip(lines[-1])}): a run "
                                                 "stopped while writing it? Nothing was changed: delete that line "
                                                 "(its job is computed again) and rerun")
    done: dict[str, tuple[int, object]] = {}
    for n, line in enumerate(lines[1:-1], 2):
        try:
            rec = json.loads(line)
            key, result = rec["key"], rec["result"]
            if not isinstance(key, str) or set(rec) != {"key", "result"}:
                raise ValueError("expected {\"key\": text, \"result\": ...}")
        except (ValueError, TypeError, KeyError) as exc:
            raise InputError(f"{path}:{n}", f"not a job record ({exc})") from None
        if key in done:
            raise InputError(f"{path}:{n}", f"duplicate job {_clip(key)}: already on line {done[key][0]}")
        done[key] = (n, result)
    return {k: r for k, (_, r) in done.items()}


# ----------------------------------------------------------------------------- mapping jobs
@dataclass(frozen=True)
class Job:
    """One independent run of a sweep: ``fn(*args)`` in a worker.  ``fn`` is a top-level function
    (picklable by reference) and ``args`` travel in memory; ``key`` names the job (unique in its
    sweep; its key in a :class:`JobLog`), ``note`` is shown when it finishes (default ``key``)."""

    fn: Callable
    args: tuple
    key: str
    note: str = ""


def run_jobs(pool: Executor, jobs: Sequence[Job], bar=None, log: JobLog | None = None) -> list:
    """The results of ``jobs``, in their order, computed on ``pool`` (:func:`sweep_executor`).

    ``bar`` (a :class:`~workbench.progress.Progress`) advances by one per job, with its note; a
    plain callable is called ``bar(done, total)`` instead.
    With ``log``, a job already in it is not run again (its recorded result is used) and each
    job is recorded as it finishes.  A job that raises stops the sweep: the jobs not started are
    cancelled and the exception is raised (what finished stays in ``log``)."""
    keys = [j.key for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("the jobs' keys are not unique")
    results = {} if log is None else {k: log.done[k] for k in keys if k in log.done}
    def advance(n: int, note: str) -> None:
        if hasattr(bar, "advance"):
            bar.advance(n, note=note)
        elif bar is not None:
            bar(len(results), len(keys))

    if results:
        advance(len(results), f"{len(results)} from {log.path.name}")
    futures = {pool.submit(j.fn, *j.args): j for j in jobs if j.key not in results}
    try:
        for fut in as_completed(futures):
            job = futures[fut]
            result = fut.result()
            results[job.key] = result if log is None else log.append(job.key, result)
            advance(1, job.note or job.key)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return [results[k] for k in keys]
