"""Progress on stderr, one mechanism for every verb: a tqdm bar on a terminal, plain lines in a log.

- On a terminal (``stream.isatty()``) a :mod:`tqdm` bar is redrawn in place; its ETA reads ``?``
  until there is a rate to extrapolate (never ``nan``).
- Otherwise (a log file, a pipe, a batch job) no ``\\r`` is written: one plain line per update
  with a note (a finished grid point), and for silent updates (a simulation's time) at most one
  line every ``log_interval`` seconds, plus the last.
- ``enabled=False`` (``--quiet``) writes nothing.

Usage::

    with Progress(total=20.0, label="simulate thesis-3.4", unit="s") as bar:
        bar.update_to(t)               # absolute position, e.g. simulated time
        bar.advance(note="T=5 J=5")    # one more item (a grid point), with a note
        bar.note("T=5 J=5: probes 40/120")  # what is happening inside an item, position unchanged

:func:`write_line` prints a message line (e.g. "compiling ... once") without breaking a bar that
is being redrawn on the terminal.
"""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds in (float("inf"), float("-inf")) or seconds < 0:
        return "?"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class Progress:
    """Progress of ``total`` units (points, seconds of simulated time, samples).

    Parameters
    ----------
    total : float
    label : str
        Shown first (``"feasibility"``, ``"simulate thesis-3.4"``).
    unit : str
        ``"s"`` for simulated time, ``" points"`` ...
    initial : float
        Units already done before this run (e.g. points taken from the file on ``--resume``).
    enabled : bool
    stream : file, optional
        Default ``sys.stderr``.
    log_interval : float
        Seconds between plain lines when not on a terminal.
    """

    def __init__(self, total: float, label: str, *, unit: str = "", initial: float = 0, enabled: bool = True,
                 stream=None, log_interval: float = 30.0):
        self.total = float(total)
        self.label = label
        self.unit = unit
        self.initial = float(initial)
        self.done = float(initial)
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.log_interval = log_interval
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._last_line = -float("inf")
        self._closed = False
        self._bar = None
        if enabled and self.tty:
            from tqdm import tqdm

            integral = self.total.is_integer() and self.initial.is_integer() and unit != "s"
            fmt = "{n:.0f}/{total:.0f}" if integral else "{n:.1f}/{total:.1f}"
            self._bar = tqdm(total=self.total, initial=self.initial, desc=label, file=self.stream, leave=True,
                             dynamic_ncols=True, unit=unit.strip() or "it",
                             bar_format="{l_bar}{bar}| " + fmt + unit + " [{elapsed}<{remaining}]{postfix}")
        elif enabled and self.initial:
            self._line(f"({self.initial:g}{unit} already done)")

    # ------------------------------------------------------------------ updates
    def update_to(self, done: float, note: str = "") -> None:
        """Set the position to ``done`` units."""
        done = min(float(done), self.total)
        step = done - self.done
        self.done = done
        if not self.enabled or self._closed:
            return
        if self._bar is not None:
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(step)
        elif note or done >= self.total or time.perf_counter() - self._last_line >= self.log_interval:
            self._line(note)
        if done >= self.total:
            self.close()

    def note(self, text: str, *, force: bool = False) -> None:
        """Show ``text`` without moving the position: on a terminal as the bar's note; in a log as
        a plain line, at most one every ``log_interval`` seconds unless ``force``."""
        if not self.enabled or self._closed:
            return
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=True)
        elif force or time.perf_counter() - self._last_line >= self.log_interval:
            self._line(text)

    def advance(self, n: float = 1, note: str = "") -> None:
        """``n`` more units done."""
        self.update_to(self.done + n, note)

    def __call__(self, done: float, total: float | None = None) -> None:
        """Callback form ``progress(done, total)`` (e.g. ``ClosedLoop.run(progress)``)."""
        if total is not None and float(total) != self.total:
            self.total = float(total)
            if self._bar is not None:
                self._bar.total = self.total
        self.update_to(done)

    # ------------------------------------------------------------------ plain lines
    def eta(self) -> float:
        """Seconds left, extrapolated from this run's rate (nan before any progress)."""
        elapsed = time.perf_counter() - self.t0
        ran = self.done - self.initial
        return elapsed * (self.total - self.done) / ran if ran > 0 else float("nan")

    def line(self, note: str = "") -> str:
        frac = self.done / self.total if self.total > 0 else 1.0
        elapsed = time.perf_counter() - self.t0
        eta = 0.0 if self.done >= self.total else self.eta()
        amount = f"{self.done:.0f}/{self.total:.0f}" if self.unit != "s" else f"{self.done:.1f}/{self.total:.1f}"
        return (f"{self.label}: {100 * frac:3.0f}% ({amount}{self.unit}), elapsed {_clock(elapsed)}, "
                f"ETA {_clock(eta)}" + (f"  {note}" if note else ""))

    def _line(self, note: str = "") -> None:
        self._last_line = time.perf_counter()
        self.stream.write(self.line(note) + "\n")
        self.stream.flush()

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_line(text: str, stream=None) -> None:
    """``text`` as one line on ``stream`` (default stderr); on a terminal through tqdm, so that a
    bar being redrawn stays below it."""
    stream = stream if stream is not None else sys.stderr
    if bool(getattr(stream, "isatty", lambda: False)()):
        from tqdm import tqdm

        tqdm.write(text, file=stream)
    else:
        stream.write(text + "\n")
        stream.flush()
