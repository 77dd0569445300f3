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
from workbench.feasibility import point as _point
from workbench.feasibility.point import PointResult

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
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def format_row(r: PointResult) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(getattr(r, c)) for c in COLUMNS])
    return buf.getvalue()


#: the statuses a row may carry
STATUSES = frozenset(str(getattr(v, "value", v)) for v in (_point.OK, _point.OUT_OF_REACH,
                                                          _point.TRANSIENT_OUT_OF_REACH, _point.DIVERGED))


def _float(text: str, column: str, *, empty: bool = True, positive: bool = False) -> float | None:
    if text == "" and empty:
        return None
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{column} = {text!r} is not a number") from None
    if not math.isfinite(v) or (positive and v <= 0) or v < 0:
        raise ValueError(f"{column} = {text!r} is out of range")
    return v


def _int(text: str, column: str = "value") -> int | None:
    if text == "":
        return None
    if not text.isdigit():
        raise ValueError(f"{column} = {text!r} is not a whole number >= 0")
    return int(text)


_FLOATS = ("u_sat_min", "u_sat_robust", "t_binding", "u_sat_min_transient", "u_sat_robust_transient",
           "t_binding_transient", "u_lp_steady_max", "u_pinv_steady_max")


def parse_row(row: dict) -> PointResult:
    """One CSV row as a :class:`PointResult`; ValueError naming the column if malformed."""
    if None in row or any(v is None for v in row.values()):
        raise ValueError(f"expected {len(COLUMNS)} cells")
    nb = row["n_runs"]
    if not nb.isdigit():
        raise ValueError(f"n_runs = {nb!r} is not a whole number >= 0")
    if row["status"] not in STATUSES:
        raise ValueError(f"status = {row['status']!r} is not one of {', '.join(sorted(STATUSES))}")
    return PointResult(
        T_des=_float(row["T_des"], "T_des", empty=False, positive=True),
        J_des=_float(row["J_des"], "J_des", empty=False, positive=True),
        **{k: _float(row[k], k) for k in _FLOATS},
        n_intervals=_int(row["n_intervals"], "n_intervals"),
        n_intervals_transient=_int(row["n_intervals_transient"], "n_intervals_transient"),
        n_runs=int(nb), method=row["method"], status=row["status"], wall_s=_float(row["wall_s"], "wall_s", empty=False),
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


def read_point_scan(path: str | os.PathLike) -> dict[str, list[dict]]:
    """Rows of a ``points/T_J.csv`` by window: ``{"steady": [{U, feasible, t_violation, u_used, source}], ...}``."""
    out: dict[str, list[dict]] = {"steady": [], "transient": []}
    with open(path, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            out.setdefault(row["window"], []).append(
                {"U": float(row["U"]), "feasible": row["feasible"] == "1", "t_violation": _float(row["t_violation"], "t_violation"),
                 "u_used": _float(row["u_used"], "u_used"), "source": row["source"]})
    return out


def read_results(path: str | os.PathLike, repair: bool = False) -> list[PointResult]:
    """Rows of a ``feasibility.csv``; with ``repair``, a truncated last line is cut off the file.

    A malformed row, or a point that appears twice, is an InputError naming the file and line.
    """
    path = Path(path)
    if not path.exists():
        return []
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(str(path), f"not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputError(str(path), f"cannot be read ({exc.strerror})") from None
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
    rows, seen = [], {}
    try:
        for row in reader:
            line = reader.line_num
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
    except csv.Error as exc:
        raise InputError(str(path), f"not a CSV file ({exc})") from None
    return rows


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
