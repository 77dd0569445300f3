"""``feasibility.csv``: the durable record of finished grid points.

Each finished point is appended as one line and flushed (and fsync'ed) at once, so an
interrupted run keeps every point it finished.  Numbers are written with ``repr`` (exact round
trip); an empty cell is a value that does not exist (e.g. ``u_sat_min`` of an out-of-reach
point).  ``--resume`` reads the file whole and never changes what is in it: a row it cannot
parse (a last line cut short included) is an error naming ``file:line``.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from enum import Enum
from pathlib import Path

from workbench.errors import InputError
from workbench.executors import AppendLog
from workbench.feasibility.point import PointResult, PointStatus
from workbench.feasibility.settings import Method
from workbench.feasibility.spec import DECIMAL

COLUMNS = ("T_des", "J_des", "u_sat_min", "u_sat_robust", "n_intervals", "t_binding", "u_sat_min_transient",
           "u_sat_robust_transient", "n_intervals_transient", "t_binding_transient", "u_lp_steady_max",
           "u_pinv_steady_max", "n_runs", "method", "status", "wall_s")
FILENAME = "feasibility.csv"
#: the per-point scan records: ``DIR/points/T_J.csv``
POINTS_DIR = "points"
POINT_COLUMNS = ("window", "U", "feasible", "t_violation", "u_used", "source")


def point_key(T: float, J: float) -> tuple[float, float]:
    """Key identifying a grid point (to 1e-9, so a SPEC re-parsed gives the same key)."""
    return (round(float(T), 9), round(float(J), 9))


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, Enum):
        return str(v.value)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def format_row(r: PointResult) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(getattr(r, c)) for c in COLUMNS])
    return buf.getvalue()


#: the statuses a row may carry (:class:`~workbench.feasibility.point.PointStatus`)
STATUSES = frozenset(s.value for s in PointStatus)
#: the methods a row may carry (:class:`~workbench.feasibility.settings.Method`)
METHODS = frozenset(m.value for m in Method)


def _float(text: str, column: str, *, empty: bool = True, positive: bool = False) -> float | None:
    if text == "" and empty:
        return None
    if not _NUMBER.fullmatch(text):
        raise ValueError(f"{column} = {_show(text)} is not a number")
    v = float(text)
    if not math.isfinite(v) or (positive and v <= 0) or v < 0:
        raise ValueError(f"{column} = {_show(text)} is out of range")
    return v


def _int(text: str, column: str = "value") -> int | None:
    if text == "":
        return None
    if not _WHOLE.fullmatch(text):
        raise ValueError(f"{column} = {_show(text)} is not a whole number >= 0")
    return int(text)


def _show(text: str, width: int = 40) -> str:
    return repr(text) if len(text) <= width else repr(text[:width - 4] + " ...")


def _choice(text: str, column: str, allowed: frozenset) -> str:
    if text not in allowed:
        raise ValueError(f"{column} = {_show(text)} is not one of {', '.join(sorted(allowed))}")
    return text


#: numbers as ``repr`` writes them (:data:`~workbench.feasibility.spec.DECIMAL`; ``float()`` alone
#: would also take ``1_0`` or ``infinity``); whole numbers as ASCII digits
_NUMBER = DECIMAL
_WHOLE = re.compile(r"[0-9]{1,18}")

_FLOATS = ("u_sat_min", "u_sat_robust", "t_binding", "u_sat_min_transient", "u_sat_robust_transient",
           "t_binding_transient", "u_lp_steady_max", "u_pinv_steady_max")


def parse_row(row: dict) -> PointResult:
    """One CSV row as a :class:`PointResult`; ValueError naming the column if malformed (a number
    that is not one, an unknown ``method`` or ``status``: the enums are the only values)."""
    if None in row or any(v is None for v in row.values()):
        raise ValueError(f"expected {len(COLUMNS)} cells")
    nb = row["n_runs"]
    if not _WHOLE.fullmatch(nb):
        raise ValueError(f"n_runs = {_show(nb)} is not a whole number >= 0")
    return PointResult(
        T_des=_float(row["T_des"], "T_des", empty=False, positive=True),
        J_des=_float(row["J_des"], "J_des", empty=False, positive=True),
        **{k: _float(row[k], k) for k in _FLOATS},
        n_intervals=_int(row["n_intervals"], "n_intervals"),
        n_intervals_transient=_int(row["n_intervals_transient"], "n_intervals_transient"),
        n_runs=int(nb), method=Method(_choice(row["method"], "method", METHODS)),
        status=PointStatus(_choice(row["status"], "status", STATUSES)),
        wall_s=_float(row["wall_s"], "wall_s", empty=False),
    )


def point_filename(T: float, J: float) -> str:
    """``T_J.csv`` with the shortest exact spelling of each number (``10_10.csv``, ``12.5_7.5.csv``)."""
    return f"{float(T):g}_{float(J):g}.csv" if float(f"{T:g}") == T and float(f"{J:g}") == J else f"{T!r}_{J!r}.csv"


def write_point_scan(folder: str | os.PathLike, r: PointResult) -> Path | None:
    """``points/T_J.csv``: every U the scan ran (or implied), per window, sorted by U."""
    if r.scan is None and r.scan_transient is None:
        return None
    path = Path(folder) / POINTS_DIR / point_filename(r.T_des, r.J_des)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(POINT_COLUMNS)
    for name, sc in (("steady", r.scan), ("transient", r.scan_transient)):
        for v in (sc.verdicts if sc is not None else ()):
            w.writerow([name, _cell(v.U), int(v.feasible), _cell(v.t_violation), _cell(v.u_used), v.source])
    from workbench.io import atomic_write_text

    atomic_write_text(path, buf.getvalue())
    return path


#: the windows and sources a ``points/T_J.csv`` row may name
WINDOWS = frozenset({"steady", "transient"})
SOURCES = frozenset({"scan", "refine", "witness"})


def _rows(path: Path, columns: tuple[str, ...], what: str):
    """``(line, row dict)`` of a CSV file written by this module, read whole before anything is
    returned: the exact header on line 1, a final newline, exactly ``len(columns)`` cells a row
    (blank lines are skipped).  Anything else is an InputError naming ``file:line``."""
    from workbench.readers import read_text

    text = read_text(path, str(path), what=what)
    if text == "":
        return []
    lines = text.split("\n")
    if lines[0].rstrip("\r") != ",".join(columns):
        raise InputError(f"{path}:1", f"not the header of a {what} (expected {','.join(columns)}, got "
                                      f"{_show(lines[0])})")
    if not text.endswith("\n"):
        raise InputError(f"{path}:{len(lines)}", f"the last line has no final newline ({_show(lines[-1])}): a run "
                                                 "stopped while writing it? Nothing was changed: delete that line "
                                                 "(its point is computed again) and rerun")
    reader = csv.reader(io.StringIO(text), strict=True)
    out = []
    try:
        next(reader)
        for cells in reader:
            if not cells:
                continue
            if len(cells) != len(columns):
                raise InputError(f"{path}:{reader.line_num}", f"malformed row: expected {len(columns)} cells, "
                                                              f"got {len(cells)}")
            out.append((reader.line_num, dict(zip(columns, cells))))
    except csv.Error as exc:
        raise InputError(f"{path}:{reader.line_num}", f"not a CSV row ({exc})") from None
    return out


def read_point_scan(path: str | os.PathLike) -> dict[str, list[dict]]:
    """Rows of a ``points/T_J.csv`` by window: ``{"steady": [{U, feasible, t_violation, u_used, source}], ...}``.

    Read whole and checked (the header, every cell): a malformed file is an InputError naming
    ``file:line``."""
    path = Path(path)
    out: dict[str, list[dict]] = {"steady": [], "transient": []}
    for line, row in _rows(path, POINT_COLUMNS, "points file"):
        try:
            window = _choice(row["window"], "window", WINDOWS)
            U = _float(row["U"], "U", empty=False)
            feasible = _choice(row["feasible"], "feasible", frozenset({"0", "1"})) == "1"
            item = {"U": U, "feasible": feasible, "t_violation": _float(row["t_violation"], "t_violation"),
                    "u_used": _float(row["u_used"], "u_used"), "source": _choice(row["source"], "source", SOURCES)}
        except ValueError as exc:
            raise InputError(f"{path}:{line}", f"malformed row: {exc}") from None
        out[window].append(item)
    return out


def read_results(path: str | os.PathLike) -> list[PointResult]:
    """Rows of a ``feasibility.csv`` (none if the file does not exist).

    The file is read whole and checked before anything is used, and never changed: a missing or
    wrong header, a last line without its newline (a run stopped while writing it), a malformed
    row (a number that is not one, an unknown method or status) or a point that appears twice is
    an InputError naming ``file:line``.
    """
    path = Path(path)
    if not os.path.lexists(path):
        return []
    rows, seen = [], {}
    for line, row in _rows(path, COLUMNS, FILENAME):
        try:
            r = parse_row(row)
        except ValueError as exc:
            raise InputError(f"{path}:{line}", f"malformed row: {exc}") from None
        key = point_key(r.T_des, r.J_des)
        if key in seen:
            raise InputError(f"{path}:{line}", f"duplicate row: T_des={r.T_des:g}, J_des={r.J_des:g} is "
                                               f"already on line {seen[key]}")
        seen[key] = line
        rows.append(r)
    return rows


class ResultLog(AppendLog):
    """Append-only writer of ``feasibility.csv`` (header written when the file is new; each row
    flushed and fsync'ed: :class:`~workbench.executors.AppendLog`)."""

    def __init__(self, path: str | os.PathLike):
        super().__init__(path, ",".join(COLUMNS))

    def append(self, r: PointResult) -> None:
        self.write(format_row(r))
