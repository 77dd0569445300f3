"""Silence C-level stdout of qpOASES (its licence banner and infeasibility messages).

CasADi's qpOASES build prints its banner when a solver is created and "ERROR: ... infeasible"
lines when a QP is infeasible, whatever ``printLevel`` says.  Those lines would corrupt the
JSON a CLI verb prints, so solver construction and calls run with file descriptor 1 pointed at
/dev/null.  Python-level output is flushed first; the context is re-entrant.
"""

from __future__ import annotations

import contextlib
import os
import sys

_depth = 0
_saved: int | None = None


@contextlib.contextmanager
def quiet_stdout():
    global _depth, _saved
    if _depth == 0:
        try:
            sys.stdout.flush()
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
        if _depth == 0 and _saved is not None:
            os.dup2(_saved, 1)
            os.close(_saved)
            _saved = None
