"""A user's request to stop (Ctrl-C, SIGTERM), seen however it surfaces: one mechanism for the
CLI and the library.

A :class:`StopRequest`, :meth:`~StopRequest.installed` for a block, handles SIGTERM (a batch
system's stop, ``kill``) and SIGINT like Python's Ctrl-C handler does -- it raises
``KeyboardInterrupt`` -- and also records the signal, for what ``KeyboardInterrupt`` alone cannot
carry:

- **An interrupt that another library swallows or changes.**  CasADi runs Python's signal
  handlers between evaluations: IPOPT then ends *normally* (``User_Requested_Stop``) with the
  exception swallowed (:func:`workbench.identification.design.design_experiment` asks
  :attr:`~StopRequest.requested`), and an interrupt raised while CasADi's SWIG wrapper converts
  arguments comes out as ``NotImplementedError`` ("Wrong number or type of arguments") or
  ``SystemError``.  ``workbench.cli.main`` reports any error after a stop request as the
  interrupt it is (exit 130, one line), never as a traceback.
- **Results computed but not written yet.**  Within :meth:`StopRequest.deferred` the first
  signal is only recorded (and a note printed): ``simulate`` assembles and writes a finished run
  whole, then exits 130.  A second Ctrl-C stops at once.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from dataclasses import dataclass, field
from typing import Iterator


@dataclass
class StopRequest:
    """The stop request of one ``main`` call: the signal that asked (None: none yet)."""

    signum: int | None = None
    _deferring: bool = field(default=False, repr=False)
    _note: str = field(default="", repr=False)

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        """``SIGTERM``, ``SIGINT``, ... ('' before a request)."""
        return signal.Signals(self.signum).name if self.signum is not None else ""

    def handler(self, signum, frame) -> None:
        """The signal handler: record, and raise ``KeyboardInterrupt`` -- unless deferred, where
        the first request only prints the block's note and the second one raises all the same."""
        again = self.signum is not None
        self.signum = signum
        if not self._deferring or again:
            raise KeyboardInterrupt
        if self._note:
            print(self._note, file=sys.stderr, flush=True)

    @contextlib.contextmanager
    def deferred(self, note: str = "") -> Iterator["StopRequest"]:
        """Within the block a first stop request is recorded, not raised (ask :attr:`requested`
        after it), and ``note`` is printed on stderr; a second one raises.  For work that must
        finish whole once begun: writing a run that has been computed."""
        before = self._deferring, self._note
        self._deferring, self._note = True, note
        try:
            yield self
        finally:
            self._deferring, self._note = before

    @contextlib.contextmanager
    def installed(self) -> Iterator["StopRequest"]:
        """:meth:`handler` for SIGINT and SIGTERM for the block, the previous handlers afterwards.
        An ignored signal stays ignored; outside the main thread nothing is installed (signals go
        to the main thread, and :attr:`requested` stays False)."""
        previous = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) in (signal.SIG_IGN, None):
                continue
            try:
                previous[sig] = signal.signal(sig, self.handler)
            except (ValueError, OSError):  # not the main thread
                pass
        try:
            yield self
        finally:
            for sig, old in previous.items():
                try:
                    signal.signal(sig, old)
                except (ValueError, OSError, TypeError):
                    pass
