"""A feasibility map over a (T_des, J_des) grid: durable, resumable, local or on Dask.

Folder layout (``DIR``)::

    settings.json      what every point was computed with (checked on --resume)
    feasibility.csv    one row per finished point, appended and flushed as each one finishes
    points/T_J.csv     the scan behind a point: every U run (window, U, feasible, t_violation, ...)
    fit.json           planes (150) fitted to the grid's points, written at the end

    scenario.toml      the resolved scenario (overrides applied)
    run.json           the command line of the run (and of the runs it resumed)

DIR follows the output-folder rules of every verb (:class:`workbench.io.OutputFolder`): it is
created and locked before any point is computed (a second writer gets an InputError); a
non-empty DIR is never written unless ``resume=True`` continues it or ``force=True`` replaces it.

- ``resume`` continues only a folder a feasibility run wrote: its ``run.json`` and a
  ``settings.json`` equal to this run's; ``feasibility.csv`` is read whole and never changed
  (a row it cannot parse, an unknown method or status, a duplicate point or a last line
  without its newline is an error naming ``file:line``); points already in it are not
  recomputed.  Files the user put in DIR stay where they are.
- ``force`` replaces DIR only if everything in it is what a run wrote (``run.json`` lists it,
  :data:`RUN_FILES`); anything else is named and DIR is left alone.
- Points that ended out of reach, diverged or failed are warnings of the run
  (:class:`~workbench.run_warnings.RunWarning`, :attr:`GridRun.warnings`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from concurrent.futures import FIRST_COMPLETED, CancelledError, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from workbench.errors import InputError
from workbench.executors import progress_channel, refuse_unguarded_start, sweep_executor
from workbench.feasibility.fit import fit_planes
from workbench.feasibility.point import PointProgress, PointResult, PointStatus, compute_point
from workbench.feasibility.settings import FeasibilitySettings, comparable
from workbench.feasibility.store import FILENAME, POINTS_DIR, ResultLog, point_key, read_results, write_point_scan
from workbench.io import OutputFolder, atomic_write_json, atomic_write_text
from workbench.progress import Progress
from workbench.run_warnings import RunWarning, WarningCode
from workbench.simulation.jit_policy import resolve

SETTINGS_FILE = "settings.json"
#: the resolved scenario of the map (T_des, J_des and the bound are set per point)
SCENARIO_FILE = "scenario.toml"
FIT_FILE = "fit.json"
RESUME_HINT = "pass --resume to continue it or --force to replace it"
#: the most grid points a map may have (each is a bisection of closed-loop runs)
MAX_POINTS = 2500
#: what a map writes in DIR (recorded in run.json: a later --force deletes only these); the
#: figures in each format of ``--format`` (those of ``workbench.plots.FORMATS``)
RUN_FILES = (SETTINGS_FILE, SCENARIO_FILE, FILENAME, FIT_FILE, f"{POINTS_DIR}/*.csv",
             *(f"{figure}.{fmt}" for figure in ("surface", "surface_robust", "contour")
               for fmt in ("png", "pdf", "svg")))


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
    warnings: tuple[RunWarning, ...] = ()

    def __repr__(self) -> str:
        from collections import Counter

        from workbench.results import text_summary

        counts = Counter(r.status.value for r in self.results)
        lines = [f"points: {len(self.results)} ({', '.join(f'{n} {k}' for k, n in sorted(counts.items())) or 'none'}); "
                 f"computed {len(self.computed)}, from the file {len(self.skipped)}, failed {len(self.failed)}"]
        lines += [f"T_des={r.T_des:g}, J_des={r.J_des:g}: u_sat_min {_g(r.u_sat_min)}, transient "
                  f"{_g(r.u_sat_min_transient)} ({r.status.value})" for r in self.results[:6]]
        if len(self.results) > 6:
            lines.append(f"... and {len(self.results) - 6} more point(s); fit: {', '.join(map(str, self.fit))}")
        lines.append(f"{len(self.warnings)} warning(s)")
        return text_summary(f"GridRun in {self.out}", lines)

    def _repr_html_(self) -> str:
        from workbench.results import html_table

        rows = [(_g(r.T_des), _g(r.J_des), r.status.value, _g(r.u_sat_min), _g(r.u_sat_min_transient),
                 _g(r.u_sat_robust), r.n_runs) for r in self.results[:50]]
        more = f" (first 50 of {len(self.results)})" if len(self.results) > 50 else ""
        return html_table(rows, header=["T_des", "J_des", "status", "u_sat_min", "transient", "robust", "runs"],
                          caption=f"feasibility map in {self.out}{more}")


def _g(x) -> str:
    from workbench.results import format_number

    return format_number(x)


def _points_text(points, limit: int = 4) -> str:
    shown = ", ".join(f"T={T:g} J={J:g}" for T, J in points[:limit])
    return shown + (f" and {len(points) - limit} more" if len(points) > limit else "")


def grid_warnings(results, failed, u_upper: float) -> tuple[RunWarning, ...]:
    """What went wrong in a map, one :class:`RunWarning` per cause: points out of reach (even
    ``u_upper`` fails: the search found no bound, ``solver_not_converged``), points whose
    transient is out of reach (the same code), points whose reference run diverged and points
    whose computation failed (``incomplete``: no reading there)."""
    by = {st: [(r.T_des, r.J_des) for r in results if r.status is st] for st in PointStatus}
    out = []
    n = len(results) + len(failed)
    if by[PointStatus.OUT_OF_REACH]:
        pts = by[PointStatus.OUT_OF_REACH]
        out.append(RunWarning(WarningCode.SOLVER_NOT_CONVERGED,
                              f"{len(pts)} of {n} points out of reach: even --u-upper = {u_upper:g} fails in the steady "
                              f"window, u_sat_min left empty ({_points_text(pts)})"))
    if by[PointStatus.TRANSIENT_OUT_OF_REACH]:
        pts = by[PointStatus.TRANSIENT_OUT_OF_REACH]
        out.append(RunWarning(WarningCode.SOLVER_NOT_CONVERGED,
                              f"{len(pts)} of {n} points with the transient out of reach: even --u-upper = "
                              f"{u_upper:g} fails before the steady window ({_points_text(pts)})"))
    if by[PointStatus.DIVERGED]:
        pts = by[PointStatus.DIVERGED]
        out.append(RunWarning(WarningCode.INCOMPLETE,
                              f"{len(pts)} of {n} points diverged: the reference run did not reach its end, no reading "
                              f"({_points_text(pts)})"))
    if failed:
        pts = [(T, J) for T, J, _ in failed]
        out.append(RunWarning(WarningCode.INCOMPLETE,
                              f"{len(pts)} of {n} points failed and were not written (--resume retries them): "
                              f"{_points_text(pts)}: {failed[0][2]}"))
    return tuple(out)


def _check_resume(out: Path, settings: FeasibilitySettings) -> None:
    """--resume continues DIR only if its settings.json says it was computed with ``settings``."""
    from workbench.readers import read_json

    path = out / SETTINGS_FILE
    if not path.is_file() or path.is_symlink():
        if any(True for _ in out.iterdir()):
            raise InputError("--resume", f"{out} holds no {SETTINGS_FILE}: it is not a map a feasibility run wrote (or "
                                         "cannot be checked against these settings); --resume continues only such a "
                                         "folder: use another --out")
        return  # an empty folder: a new map
    old = read_json(path, str(path), what="settings file")
    if not isinstance(old, dict):
        raise InputError(str(path), "not a settings object; cannot check that --resume continues the same map")
    new, old = settings.identity(), comparable(old)
    diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    if diff:
        raise InputError("--resume", f"{out} was computed with other settings ({', '.join(diff)} differ); "
                                     "use another --out or --force")


def check_grid_size(T_values, J_values, settings: FeasibilitySettings | None = None) -> None:
    """Refuse a grid that cannot finish: more than :data:`MAX_POINTS` points, with an estimate."""
    points = len(T_values) * len(J_values)
    if points <= MAX_POINTS:
        return
    key = "--T" if len(T_values) >= len(J_values) else "--J"
    estimate = ""
    if settings is not None:
        sim = settings.scenario_raw.get("simulation", {})
        steps = float(sim.get("t_final", 20.0)) / float(sim.get("dt", 1e-3))
        probes = settings.probes_per_point
        hours = points * probes * steps * _STEP_SECONDS / 3600
        estimate = f", up to about {hours:.3g} CPU hours at {probes:.3g} runs of {steps:.0f} steps a point"
    raise InputError(key, f"{len(T_values)} x {len(J_values)} = {points} grid points{estimate}; "
                          f"at most {MAX_POINTS} are accepted")


#: rough cost of one saturated closed-loop step, for the size estimate only
_STEP_SECONDS = 1e-4


def _scenario_toml(settings: FeasibilitySettings) -> str:
    import tomli_w

    return ("# The scenario of this map; each point sets targets.T_des, targets.J_des and the bound of (146).\n"
            + tomli_w.dumps(settings.scenario_raw))


def grid_points(T_values, J_values) -> list[tuple[float, float]]:
    """Grid order: T outer, J inner."""
    return [(float(T), float(J)) for T in T_values for J in J_values]


#: the readings the planes (150) are fitted to, besides u_sat_min (the top level of fit.json)
READINGS = ("u_sat_robust", "u_sat_min_transient", "u_sat_robust_transient")


def _fit_reading(results, key: str) -> dict:
    have = [r for r in results if getattr(r, key) is not None]
    return fit_planes([r.T_des for r in have], [r.J_des for r in have], [getattr(r, key) for r in have],
                      excluded=len(results) - len(have))


def _as_completed(futures, between: Callable[[], None] | None = None, interval: float = 0.5):
    """The futures as they complete (``concurrent.futures.as_completed``), calling ``between()``
    at least every ``interval`` seconds while waiting (None: just wait)."""
    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=None if between is None else interval, return_when=FIRST_COMPLETED)
        if between is not None:
            between()
        yield from done


def _show_point_progress(channel, bar: Progress) -> None:
    """The messages the running points put on ``channel`` (:class:`PointProgress`), shown as the
    bar's note: ``T=5 J=5: probes 40/120`` (at most one log line every ``log_interval``), or a JIT
    build's line (always shown)."""
    import queue

    while True:
        try:
            T, J, done, planned, note = channel.get_nowait()
        except queue.Empty:
            return
        except Exception:  # noqa: BLE001 - the channel closed (the run is ending): progress only
            return
        text = note or f"probes {done}/{planned} planned"
        bar.note(f"T={T:g} J={J:g}: {text}", force=bool(note))


def fit_results(results) -> dict:
    """``fit.json``: the planes (150) of u_sat_min at the top level (as before), and of each other
    reading the points have under ``readings``."""
    out = _fit_reading(results, "u_sat_min")
    out["readings"] = {k: _fit_reading(results, k) for k in READINGS if any(getattr(r, k) is not None for r in results)}
    return out


def run_grid(settings: FeasibilitySettings, T_values, J_values, out, *, workers: int | None = None,
             scheduler: str | None = None, resume: bool = False, force: bool = False, progress: bool = True,
             on_point: Callable[[PointResult], None] | None = None, files: tuple[str, ...] = ()) -> GridRun:
    """Compute the readings at every (T, J) of the grid and write ``DIR`` (and ``DIR/points/`` for a scan).

    Parameters
    ----------
    settings : FeasibilitySettings
    T_values, J_values : sequence of float (> 0)
    out : path or OutputFolder
        The folder DIR, or one already opened (and locked) by the caller, e.g. to write figures
        into it under the same lock.
    workers : int, optional
        Local processes (default: all cores).  Exclusive with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler; points then run on its workers.
    resume, force : bool
        Continue an existing DIR / replace it.
    progress : bool
        Progress bar on stderr.
    on_point : callable, optional
        Called with each finished point after it is written (e.g. to stop a run in a test).
    files : tuple of str
        Further files the caller writes in DIR besides :data:`RUN_FILES` (names or ``fnmatch``
        patterns, e.g. a study's ``timing.json``): recorded in run.json, so ``--force`` may replace them.
    """
    for name, values in (("--T", T_values), ("--J", J_values)):
        if not len(values):
            raise InputError(name, "no values")
        bad = [v for v in values if not (math.isfinite(v) and v > 0)]
        if bad:
            raise InputError(name, f"{name[2:]} must be > 0, got {bad[0]:g}")
    check_grid_size(T_values, J_values, settings)
    refuse_unguarded_start()  # before the output folder: a worker re-running the script must not touch it
    if resume and force:
        raise InputError("--resume", "give either --resume or --force, not both")
    # how the step runs is decided once, here, for every worker (a map pays for a build; without a
    # compiler: one warning from this process, not one from each worker)
    settings = dataclasses.replace(settings, compile=resolve(settings.compile, pays=True))
    with contextlib.ExitStack() as stack:
        folder = out if isinstance(out, OutputFolder) else stack.enter_context(
            OutputFolder(out, force=force, keep=resume, hint=RESUME_HINT))
        return _run(settings, T_values, J_values, folder, stack, workers, scheduler, resume, progress, on_point,
                    files)


def _run(settings, T_values, J_values, folder: OutputFolder, stack, workers, scheduler, resume, progress,
         on_point, files=()) -> GridRun:
    out = folder.path
    if resume:
        _check_resume(out, settings)
    points = grid_points(T_values, J_values)
    csv_path = out / FILENAME
    existing = {point_key(r.T_des, r.J_des): r for r in read_results(csv_path)} if resume else {}
    todo = [pt for pt in points if point_key(*pt) not in existing]
    skipped = tuple(pt for pt in points if point_key(*pt) in existing)
    computed, failed = [], []
    new: dict = {}
    # connect first: an unreachable scheduler fails before DIR is touched
    pool = stack.enter_context(sweep_executor(workers, scheduler)) if todo else None
    folder.open_in_place(files=RUN_FILES + tuple(files))
    atomic_write_json(out / SETTINGS_FILE, settings.identity())
    atomic_write_text(out / SCENARIO_FILE, _scenario_toml(settings))
    bar = stack.enter_context(Progress(len(points), "feasibility", unit=" points", initial=len(skipped),
                                       enabled=progress))
    if todo:
        log = stack.enter_context(ResultLog(csv_path))
        # progress inside a point (probes done / planned, a JIT build) from local workers
        channel = stack.enter_context(progress_channel()) if progress and scheduler is None else None
        futures = {pool.submit(compute_point, settings, T, J,
                               **({} if channel is None else {"progress": PointProgress(channel, T, J)})): (T, J)
                   for T, J in todo}
        try:
            between = None if channel is None else (lambda: _show_point_progress(channel, bar))
            for fut in _as_completed(futures, between):
                T, J = futures[fut]
                try:
                    r = fut.result()
                except CancelledError:
                    continue
                except BrokenProcessPool:  # the workers are gone: no later point can run (local_executor says why)
                    raise
                except Exception as exc:  # a point that raised: report, keep going
                    failed.append((T, J, f"{type(exc).__name__}: {exc}"))
                    bar.advance(note=f"T={T:g} J={J:g} FAILED: {exc}")
                    continue
                write_point_scan(out, r)
                log.append(r)
                new[point_key(T, J)] = r
                computed.append((T, J))
                shown = "out of reach" if r.u_sat_min is None else f"u_sat_min={r.u_sat_min:.2f}" + (
                    "" if r.u_sat_robust is None else f" robust={r.u_sat_robust:.2f} intervals={r.n_intervals}")
                bar.advance(note=f"T={T:g} J={J:g} {shown}")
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
    return GridRun(out, results, fit, tuple(computed), skipped, tuple(failed),
                   grid_warnings(results, failed, settings.u_upper))
