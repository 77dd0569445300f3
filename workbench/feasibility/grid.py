"""A feasibility map over a (T_des, J_des) grid: durable, resumable, local or on Dask.

Folder layout (``DIR``)::

    settings.json      what every point was computed with (checked on --resume)
    feasibility.csv    one row per finished point, appended and flushed as each one finishes
    points/T_J.csv     the scan behind a point: every U run (window, U, feasible, t_violation, ...)
    fit.json           planes (150) fitted to the grid's points, written at the end

An existing DIR with results is never overwritten: pass ``resume=True`` to continue it (points
already in the file are not recomputed) or ``force=True`` to start again.
"""

from __future__ import annotations

import contextlib
import json
import math
from concurrent.futures import CancelledError, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from workbench.errors import InputError
from workbench.feasibility.executors import grid_executor
from workbench.feasibility.fit import fit_planes
from workbench.feasibility.point import PointResult, compute_point
from workbench.feasibility.progress import GridProgress
from workbench.feasibility.settings import FeasibilitySettings
from workbench.feasibility.store import FILENAME, POINTS_DIR, ResultLog, point_key, read_results, write_point_scan
from workbench.io import atomic_write_json

SETTINGS_FILE = "settings.json"
FIT_FILE = "fit.json"
#: files a run owns in DIR (removed by force=True)
OWNED = (FILENAME, FIT_FILE, SETTINGS_FILE, "surface.png", "contour.png")


@dataclass(frozen=True)
class GridRun:
    """Outcome of :func:`run_grid`.

    Attributes
    ----------
    results : tuple of PointResult
        One per grid point, in grid order (T outer, J inner).
    fit : dict
        The content of ``fit.json``.
    computed, skipped : tuple of (T, J)
        Points computed by this call, and points taken from the file (``resume``).
    failed : tuple of (T, J, message)
        Points whose computation raised (not written; a rerun with resume retries them).
    """

    out: Path
    results: tuple[PointResult, ...]
    fit: dict
    computed: tuple[tuple[float, float], ...]
    skipped: tuple[tuple[float, float], ...]
    failed: tuple[tuple[float, float, str], ...]


def _check_folder(out: Path, settings: FeasibilitySettings, resume: bool, force: bool) -> None:
    if resume and force:
        raise InputError("--resume", "give either --resume or --force, not both")
    if out.exists() and not out.is_dir():
        raise InputError("--out", f"{out} exists and is not a folder")
    has_results = out.is_dir() and any((out / f).exists() for f in (FILENAME, FIT_FILE))
    if has_results and not (resume or force):
        raise InputError("--out", f"{out} already holds results; pass --resume to continue them or --force to replace them")
    if resume and (out / SETTINGS_FILE).exists():
        try:
            old = json.loads((out / SETTINGS_FILE).read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            raise InputError(str(out / SETTINGS_FILE), "unreadable; cannot check that --resume continues the same map") from None
        new = json.loads(json.dumps(settings.identity()))
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if diff:
            raise InputError("--resume", f"{out} was computed with other settings ({', '.join(diff)} differ); "
                                         "use another --out or --force")
    if force:
        for name in OWNED:
            (out / name).unlink(missing_ok=True)
        if (out / POINTS_DIR).is_dir():
            for f in (out / POINTS_DIR).glob("*.csv"):
                f.unlink()


def grid_points(T_values, J_values) -> list[tuple[float, float]]:
    """Grid order: T outer, J inner."""
    return [(float(T), float(J)) for T in T_values for J in J_values]


#: the readings the planes (150) are fitted to, besides u_sat_min (the top level of fit.json)
READINGS = ("u_sat_robust", "u_sat_min_transient", "u_sat_robust_transient")


def _fit_reading(results, key: str) -> dict:
    have = [r for r in results if getattr(r, key) is not None]
    return fit_planes([r.T_des for r in have], [r.J_des for r in have], [getattr(r, key) for r in have],
                      excluded=len(results) - len(have))


def fit_results(results) -> dict:
    """``fit.json``: the planes (150) of u_sat_min at the top level (as before), and of each other
    reading the points have under ``readings``."""
    out = _fit_reading(results, "u_sat_min")
    out["readings"] = {k: _fit_reading(results, k) for k in READINGS if any(getattr(r, k) is not None for r in results)}
    return out


def run_grid(settings: FeasibilitySettings, T_values, J_values, out, *, workers: int | None = None,
             scheduler: str | None = None, resume: bool = False, force: bool = False, progress: bool = True,
             on_point: Callable[[PointResult], None] | None = None) -> GridRun:
    """Compute the readings at every (T, J) of the grid and write ``DIR`` (and ``DIR/points/`` for a scan).

    Parameters
    ----------
    settings : FeasibilitySettings
    T_values, J_values : sequence of float (> 0)
    out : path
        The folder DIR.
    workers : int, optional
        Local processes (default: all cores).  Exclusive with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler; points then run on its workers.
    resume, force : bool
        Continue an existing DIR / replace its results.
    progress : bool
        Progress bar on stderr.
    on_point : callable, optional
        Called with each finished point after it is written (e.g. to stop a run in a test).
    """
    for name, values in (("--T", T_values), ("--J", J_values)):
        if not len(values):
            raise InputError(name, "no values")
        bad = [v for v in values if not (math.isfinite(v) and v > 0)]
        if bad:
            raise InputError(name, f"{name[2:]} must be > 0, got {bad[0]:g}")
    out = Path(out)
    _check_folder(out, settings, resume, force)
    points = grid_points(T_values, J_values)
    csv_path = out / FILENAME
    existing = {point_key(r.T_des, r.J_des): r for r in read_results(csv_path, repair=True)} if resume else {}
    todo = [pt for pt in points if point_key(*pt) not in existing]
    skipped = tuple(pt for pt in points if point_key(*pt) in existing)
    computed, failed = [], []
    new: dict = {}
    with contextlib.ExitStack() as stack:
        # connect first: an unreachable scheduler fails before DIR is touched
        pool = stack.enter_context(grid_executor(workers, scheduler)) if todo else None
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / SETTINGS_FILE, settings.identity())
        bar = GridProgress(len(points), already=len(skipped), enabled=progress)
        bar.start()
        if todo:
            log = stack.enter_context(ResultLog(csv_path))
            futures = {pool.submit(compute_point, settings, T, J): (T, J) for T, J in todo}
            try:
                for fut in as_completed(futures):
                    T, J = futures[fut]
                    try:
                        r = fut.result()
                    except CancelledError:
                        continue
                    except Exception as exc:  # a point that raised: report, keep going
                        failed.append((T, J, f"{type(exc).__name__}: {exc}"))
                        bar.advance(f"T={T:g} J={J:g} FAILED: {exc}")
                        continue
                    write_point_scan(out, r)
                    log.append(r)
                    new[point_key(T, J)] = r
                    computed.append((T, J))
                    shown = "out of reach" if r.u_sat_min is None else f"u_sat_min={r.u_sat_min:.2f}" + (
                        "" if r.u_sat_robust is None else f" robust={r.u_sat_robust:.2f} intervals={r.n_intervals}")
                    bar.advance(f"T={T:g} J={J:g} {shown}")
                    if on_point is not None:
                        on_point(r)
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    allrows = {**existing, **new}
    results = tuple(allrows[point_key(*pt)] for pt in points if point_key(*pt) in allrows)
    fit = fit_results(results)
    atomic_write_json(out / FIT_FILE, fit)
    return GridRun(out, results, fit, tuple(computed), skipped, tuple(failed))
