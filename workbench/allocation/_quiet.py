"""Silence C-level stdout of qpOASES (its licence banner and infeasibility messages).

CasADi's qpOASES build prints its banner when a solver is created and "ERROR: ... infeasible"
lines when a QP is infeasible, whatever ``printLevel`` says.  Those lines would corrupt the
JSON a CLI verb prints, so solver construction and calls run with both ``sys.stdout`` (CasADi's
Python bindings print through it) and file descriptor 1 (C stdio) pointed at /dev/null.  Output
is flushed first; the context is re-entrant.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import os
import sys

try:
    _libc = ctypes.CDLL(None)
except OSError:  # pragma: no cover - non-POSIX
    _libc = None


def _flush_c_stdout() -> None:
    """Flush C stdio buffers, so that buffered solver text goes to /dev/null, not to the caller."""
    if _libc is not None:
        _libc.fflush(None)

_depth = 0
_saved: int | None = None
_saved_stream = None
_sink = None


@contextlib.contextmanager
def quiet_stdout():
    global _depth, _saved, _saved_stream, _sink
    if _depth == 0:
        _saved_stream = sys.stdout
        if _sink is None:
            _sink = open(os.devnull, "w")
            atexit.register(_sink.close)  # not an unclosed file at exit (a ResourceWarning)
        sys.stdout = _sink
        try:
            _saved_stream.flush()
            _flush_c_stdout()
            fd = 1
            _saved = os.dup(fd)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, fd)
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            _saved = None
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            sys.stdout = _saved_stream
            if _saved is not None:
                _flush_c_stdout()
                os.dup2(_saved, 1)
                os.close(_saved)
                _saved = None
