"""Helpers shared by the CLI verbs (progress on stderr)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress indicator on stderr: fraction done, elapsed time and ETA."""

    def __init__(self, label: str, enabled: bool = True, min_interval: float = 0.5):
        self.label = label
        self.enabled = enabled
        self.start = time.perf_counter()
        self.last = 0.0
        self.min_interval = min_interval

    def __call__(self, done: float, total: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.last < self.min_interval and done < total:
            return
        self.last = now
        frac = 0.0 if total <= 0 else min(1.0, done / total)
        elapsed = now - self.start
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  {elapsed:6.1f}s  ETA {eta:6.1f}s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
