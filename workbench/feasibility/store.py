"""``feasibility.csv``: the durable record of finished grid points.

Each finished point is appended as one line and flushed (and fsync'ed) at once, so an
interrupted run keeps every point it finished.  Numbers are written with ``repr`` (exact round
trip); an empty cell is a value that does not exist (e.g. ``u_sat_min`` of an out-of-reach
point).  A last line cut short by a crash is dropped when the file is read for ``--resume``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

from workbench.errors import InputError
from workbench.feasibility.point import PointResult

COLUMNS = ("T_des", "J_des", "u_sat_min", "u_sat_min_transient", "u_lp_steady_max", "u_pinv_steady_max",
           "n_bisection", "status", "wall_s")
FILENAME = "feasibility.csv"


def point_key(T: float, J: float) -> tuple[float, float]:
    """Key identifying a grid point (to 1e-9, so a SPEC re-parsed gives the same key)."""
    return (round(float(T), 9), round(float(J), 9))


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def format_row(r: PointResult) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(getattr(r, c)) for c in COLUMNS])
    return buf.getvalue()


def _float(text: str) -> float | None:
    return float(text) if text != "" else None


def parse_row(row: dict) -> PointResult:
    return PointResult(
        T_des=float(row["T_des"]), J_des=float(row["J_des"]),
        u_sat_min=_float(row["u_sat_min"]), u_sat_min_transient=_float(row["u_sat_min_transient"]),
        u_lp_steady_max=_float(row["u_lp_steady_max"]), u_pinv_steady_max=_float(row["u_pinv_steady_max"]),
        n_bisection=int(row["n_bisection"]), status=row["status"], wall_s=float(row["wall_s"]),
    )


def read_results(path: str | os.PathLike, repair: bool = False) -> list[PointResult]:
    """Rows of a ``feasibility.csv``; with ``repair``, a truncated last line is cut off the file."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        cut = text.rfind("\n") + 1
        text = text[:cut]
        if repair:
            with open(path, "r+", encoding="utf-8") as fh:
                fh.truncate(len(text.encode("utf-8")))
    if not text.strip():
        return []
    reader = csv.DictReader(io.StringIO(text))
    if tuple(reader.fieldnames or ()) != COLUMNS:
        raise InputError(str(path), f"not a feasibility.csv (columns {reader.fieldnames})")
    try:
        return [parse_row(r) for r in reader]
    except (KeyError, ValueError, TypeError) as exc:
        raise InputError(str(path), f"unreadable row: {exc}") from None


class ResultLog:
    """Append-only writer of ``feasibility.csv`` (header written when the file is new)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", encoding="utf-8", newline="")
        if new:
            self._fh.write(",".join(COLUMNS) + "\n")
            self._sync()

    def _sync(self):
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def append(self, r: PointResult) -> None:
        self._fh.write(format_row(r))
        self._sync()

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
