"""Progress of a grid on stderr: points done / total, elapsed time and ETA.

On a terminal the line is redrawn in place; otherwise (a log file, a test) one line is written
per finished point.
"""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class GridProgress:
    """Call :meth:`start` once, then :meth:`advance` per finished point."""

    def __init__(self, total: int, already: int = 0, stream=None, enabled: bool = True, label: str = "feasibility"):
        self.total = total
        self.already = already
        self.done = 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.label = label
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()

    def line(self, note: str = "") -> str:
        n = self.already + self.done
        frac = n / self.total if self.total else 1.0
        elapsed = time.perf_counter() - self.t0
        todo = self.total - n
        eta = elapsed / self.done * todo if self.done else float("nan")
        bar = "#" * int(24 * frac)
        return (f"{self.label} [{bar:<24}] {n}/{self.total} points  elapsed {_clock(elapsed)}  "
                f"ETA {_clock(eta) if todo else '0:00'}" + (f"  {note}" if note else ""))

    def _write(self, text: str, final: bool = False):
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r\033[K" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def start(self):
        note = f"({self.already} already in the file)" if self.already else ""
        self._write(self.line(note), final=self.total == self.already)

    def advance(self, note: str = ""):
        self.done += 1
        self._write(self.line(note), final=self.already + self.done >= self.total)
