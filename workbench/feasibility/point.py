"""u_sat_min and its companions at one grid point (T_des, J_des).

For a point, with the scenario's steady-state window [t_ss, t_final] (``steady_state_start``):

1. **Reference transient.** Run [0, t_ss) with the allowed transient bound (default
   ``u_upper``).  Its end state starts every steady-window probe: the run before the window
   does not depend on the bound used inside it.
2. **Pseudo-inverse continuation.** Run the steady window with U = inf, i.e. (145).
   ``u_pinv_steady_max`` is its max|u|; because the run at any U ≥ that max is the very same
   run, it is also a feasible upper end of the bracket.  max u_lp along it is the floor.
3. **Steady bisection** (:func:`~workbench.feasibility.bracket.bisect`) on the steady window,
   each probe stopping at its first step with ‖Bu − ν‖ > 1e-6·‖ν‖.  The result is
   ``u_sat_min``; ``u_lp_steady_max`` is max u_lp over the steady window of the run that
   proved it feasible (the final run).
4. **Transient bisection** on [0, t_ss) in the same way (floor: max u_lp along the run at
   ``u_upper``); the result is ``u_sat_min_transient`` (Fig. 14).

A point is ``out_of_reach`` when even ``u_upper`` fails in the steady window: ``u_sat_min``
is then left empty (never a number).  ``transient_out_of_reach`` likewise for the transient.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Callable

import numpy as np

from workbench.config.scenario import from_dict
from workbench.feasibility.bracket import bisect
from workbench.feasibility.scan import ScanResult, Verdict, scan
from workbench.feasibility.settings import FeasibilitySettings, Method
from workbench.feasibility.window import lp_max, probe_feasible, shared_steps
from workbench.simulation.engine import BoundSchedule, Trajectory
from workbench.status import RunStatus

class PointStatus(str, Enum):
    """How a grid point ended (the ``status`` column of ``feasibility.csv``)."""

    #: both readings found
    OK = "ok"
    #: even ``--u-upper`` fails in the steady window: ``u_sat_min`` is empty
    OUT_OF_REACH = "out_of_reach"
    #: the steady reading found, but even ``--u-upper`` fails in the transient window
    TRANSIENT_OUT_OF_REACH = "transient_out_of_reach"
    #: the reference run diverged: no reading
    DIVERGED = "diverged"


OK = PointStatus.OK
OUT_OF_REACH = PointStatus.OUT_OF_REACH
TRANSIENT_OUT_OF_REACH = PointStatus.TRANSIENT_OUT_OF_REACH
DIVERGED = PointStatus.DIVERGED


@dataclass(frozen=True)
class PointResult:
    """One row of ``feasibility.csv`` (None is an empty cell).

    Scan method: ``u_sat_min`` (least U shown to work), ``u_sat_robust`` (least U from which every
    probed U up to ``--u-upper`` works), ``n_intervals`` (disjoint feasible intervals), the same
    three for the transient window, and ``t_binding(_transient)``: the first violation time of the
    largest failing probe below the robust reading.  The bisection method fills ``u_sat_min`` and
    ``u_sat_min_transient`` only.  ``scan`` / ``scan_transient`` hold the record behind them
    (written to ``points/T_J.csv``, not to the row).
    """

    T_des: float
    J_des: float
    u_sat_min: float | None
    u_sat_min_transient: float | None
    u_lp_steady_max: float | None
    u_pinv_steady_max: float | None
    n_runs: int
    status: PointStatus
    wall_s: float
    u_sat_robust: float | None = None
    n_intervals: int | None = None
    t_binding: float | None = None
    u_sat_robust_transient: float | None = None
    n_intervals_transient: int | None = None
    t_binding_transient: float | None = None
    method: Method = Method.SCAN
    scan: ScanResult | None = field(default=None, repr=False, compare=False)
    scan_transient: ScanResult | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):  # a status or method as text (a CSV row) becomes its enum; ValueError if unknown
        object.__setattr__(self, "status", PointStatus(self.status))
        object.__setattr__(self, "method", Method(self.method))

    def _rows(self) -> list:
        from workbench.results import format_number as f

        rows = [("T_des, J_des", f"{f(self.T_des)}, {f(self.J_des)}"), ("status", self.status.value),
                ("u_sat_min (steady)", f(self.u_sat_min)), ("u_sat_min (transient)", f(self.u_sat_min_transient))]
        if self.method is Method.SCAN:
            rows += [("u_sat_robust (steady / transient)",
                      f"{f(self.u_sat_robust)} / {f(self.u_sat_robust_transient)}"),
                     ("feasible intervals (steady / transient)", f"{f(self.n_intervals, '.0f')} / "
                                                                 f"{f(self.n_intervals_transient, '.0f')}")]
        rows += [("u_lp / u_pinv steady max", f"{f(self.u_lp_steady_max)} / {f(self.u_pinv_steady_max)}"),
                 ("closed-loop runs", self.n_runs), ("method", self.method.value),
                 ("wall time", f"{f(self.wall_s, '.3g')} s")]
        return rows

    def __repr__(self) -> str:
        from workbench.results import text_summary

        rows = self._rows()
        return text_summary(f"PointResult T_des, J_des = {rows[0][1]}: {self.status.value}",
                            ["; ".join(f"{k} {v}" for k, v in rows[2:5]), "; ".join(f"{k} {v}" for k, v in rows[5:])])

    def _repr_html_(self) -> str:
        from workbench.results import html_table

        return html_table(self._rows(), caption="feasibility point (Section 3.5)")


def point_scenario(settings: FeasibilitySettings, T_des: float, J_des: float):
    """The scenario of one grid point: T_des, J_des set, saturated allocation (146)."""
    raw = settings.scenario_raw
    raw.setdefault("targets", {})
    raw["targets"]["T_des"] = float(T_des)
    raw["targets"]["J_des"] = float(J_des)
    alloc = raw.setdefault("allocation", {})
    alloc["method"] = "saturated"
    for k in ("u_max", "u_min", "u_max_transient", "t_transient"):  # the scan sets the box (settings.shape)
        alloc.pop(k, None)
    return from_dict(raw, name=settings.scenario_name)


#: one closed loop per worker process and settings: the grid points differ only in T_des, J_des,
#: which are parameters of the step (so a compiled step is built once and serves every point)
_LOOPS: dict = {}


def _loop_for(settings: FeasibilitySettings, T_des: float, J_des: float):
    from workbench.simulation.jit_policy import resolve
    from workbench.simulation.kernels import Family
    from workbench.systems.closed_loop import ClosedLoop

    key = (settings.scenario_json, settings.compile)
    loop = _LOOPS.get(key)
    if loop is None or not loop.set_targets(T_des, J_des):
        # a map's probes are many runs of one step: compiling pays (AUTO is JIT with a compiler)
        # its runs record B and ν and (the scan) run in batches: all of it one library
        loop = ClosedLoop(point_scenario(settings, T_des, J_des), compile=resolve(settings.compile, pays=True),
                          family=Family((False, True), lanes=settings.method is Method.SCAN))
        _LOOPS.clear()
        _LOOPS[key] = loop
    return loop


class ProbeCount:
    """The probes of one point: planned so far (the scan plans each batch when it decides on it:
    the sweep, the extensions below, each round of refinement) and done; each change is told to
    ``progress(done, planned, note)``.  One per :func:`compute_point` call."""

    def __init__(self, progress: Callable[[int, int, str], None] | None = None):
        self.progress = progress
        self.done = 0
        self.planned = 0

    def plan(self, n: int) -> None:
        self.planned += n
        self.tell()

    def finish(self, n: int) -> None:
        self.done += n
        self.tell()

    def tell(self, note: str = "") -> None:
        if self.progress is not None:
            self.progress(self.done, self.planned, note)


@dataclass(frozen=True)
class PointProgress:
    """A picklable ``progress(done, planned, note)`` for :func:`compute_point` in a worker process:
    puts ``(T_des, J_des, done, planned, note)`` on a queue the grid reads
    (:func:`workbench.executors.progress_channel`).  Best effort: a closed queue (the
    run is ending) never fails the point."""

    queue: Any
    T_des: float
    J_des: float

    def __call__(self, done: int, planned: int, note: str = "") -> None:
        try:
            self.queue.put((self.T_des, self.J_des, int(done), int(planned), str(note)))
        except Exception:  # noqa: BLE001 - progress must never end a computation
            pass


def compute_point(settings: FeasibilitySettings, T_des: float, J_des: float,
                  progress: Callable[[int, int, str], None] | None = None) -> PointResult:
    """Compute one grid point (a picklable top-level function, run in a worker).

    ``progress(done, planned, note)``, if given, is called as probes are planned and done (the
    closed-loop runs of the scan or the bisection, :class:`ProbeCount`) and, with a ``note``, before
    a JIT build that is not cached yet (:func:`workbench.codegen.compile.build_notices`)."""
    count = ProbeCount(progress)
    with contextlib.ExitStack() as stack:
        if progress is not None:
            from workbench.codegen.compile import build_notices

            stack.enter_context(build_notices(lambda notice: count.tell(notice.line())))
        if settings.method is Method.SCAN:
            return compute_point_scan(settings, T_des, J_des, count)
        return compute_point_bisection(settings, T_des, J_des, count)


def _step_index(t: float, dt: float) -> int:
    return int(math.ceil(t / dt - 1e-9))


@dataclass(frozen=True)
class _SteadyBase:
    """The reference transient (to the start of the steady window) and the (145) continuation over
    the steady window, shared by both methods: ``ref`` ends where every steady probe starts;
    ``pinv`` is the run at U = inf, ``u_pinv`` its max|u| and ``lp`` the exact max u_lp along it."""

    ref: Trajectory
    pinv: Trajectory
    ok: bool
    u_pinv: float | None
    lp: float | None


def _steady_base(window, state, k0: int, k_ss: int, n_steps: int, allowed: float, rtol: float) -> _SteadyBase | None:
    """Run the reference transient [k0, k_ss) at the allowed bound, then (145) to ``n_steps``;
    None if the reference diverges."""
    ref = window(state, k0, k_ss, allowed, False)
    if ref.status is RunStatus.DIVERGED:
        return None
    pinv = window(ref.state_end, k_ss, n_steps, math.inf, False)
    ok = pinv.status is not RunStatus.DIVERGED
    u_pinv = float(pinv.log.u_inf.max()) if ok and len(pinv.log.t) else None
    return _SteadyBase(ref, pinv, ok, u_pinv, lp_max(pinv, rtol) if ok else None)


def _diverged(done) -> PointResult:
    return done(u_sat_min=None, u_sat_min_transient=None, u_lp_steady_max=None, u_pinv_steady_max=None,
                n_runs=0, status=DIVERGED)


def compute_point_bisection(settings: FeasibilitySettings, T_des: float, J_des: float,
                            count: ProbeCount | None = None) -> PointResult:
    """One point by bisection (today's map definition, kept for ``--method bisection``); each probe
    is counted in ``count``."""
    count = count if count is not None else ProbeCount()
    started = time.perf_counter()
    loop = _loop_for(settings, T_des, J_des)
    engine = loop.engine
    N = engine.N
    sim = loop.scenario.simulation
    n_steps = sim.n_steps
    k_ss = min(n_steps, _step_index(sim.steady_state_start, sim.dt))
    rtol, tol, upper = settings.residual_tolerance, settings.tolerance, settings.u_upper
    s0 = engine.initial_state(loop.initial_state())

    def window(state, k0, k1, U, stop, record=True) -> Trajectory:
        return engine.run_window(state, k0, k1, BoundSchedule.symmetric(U, N), stop_on_infeasible=stop, rtol=rtol,
                                 record_virtual=record)

    def done(**kw) -> PointResult:
        return PointResult(float(T_des), float(J_des), wall_s=time.perf_counter() - started, method=Method.BISECTION,
                           **kw)

    base = _steady_base(window, s0, 0, k_ss, n_steps, settings.allowed_transient_bound, rtol)
    if base is None:
        return _diverged(done)
    ref, pinv, u_pinv, floor, s_ss = base.ref, base.pinv, base.u_pinv, base.lp, base.ref.state_end

    # ---- steady window
    final: dict[str, Trajectory] = {}
    pinv_feasible = base.ok and probe_feasible(pinv, rtol)
    if pinv_feasible:
        final["run"] = pinv

    def steady_probe(U: float):
        count.plan(1)
        r = window(s_ss, k_ss, n_steps, U, True)
        count.finish(1)
        if probe_feasible(r, rtol):
            final["run"] = r
            return True, float(r.log.u_inf.max())
        return False, None

    witness = u_pinv if pinv_feasible and u_pinv is not None and u_pinv <= upper else None
    steady = bisect(steady_probe, floor or 0.0, upper, tol, upper_witness=witness)
    u_sat = steady.value
    u_lp_ss = lp_max(final["run"], rtol) if u_sat is not None else None

    # ---- transient window [0, t_ss)
    u_tr = None
    if k_ss > 0:
        tr_upper = ref if settings.allowed_transient_bound == upper else window(s0, 0, k_ss, upper, False)
        tr_floor = lp_max(tr_upper, rtol) or 0.0

        def transient_probe(U: float):
            count.plan(1)
            r = window(s0, 0, k_ss, U, True, record=False)
            count.finish(1)
            return (True, float(r.log.u_inf.max())) if probe_feasible(r, rtol) else (False, None)

        tr_witness = float(tr_upper.log.u_inf.max()) if probe_feasible(tr_upper, rtol) else None
        if tr_witness is not None:
            u_tr = bisect(transient_probe, tr_floor, upper, tol, upper_witness=tr_witness).value
    if u_sat is None:
        status = OUT_OF_REACH
    elif u_tr is None and k_ss > 0:
        status = TRANSIENT_OUT_OF_REACH
    else:
        status = OK
    return done(u_sat_min=u_sat, u_sat_min_transient=u_tr, u_lp_steady_max=u_lp_ss, u_pinv_steady_max=u_pinv,
                n_runs=steady.n_probes, status=status)


def _verdict(U: float, tr: Trajectory, rtol: float, symmetric: bool, prefix_u: float = 0.0) -> Verdict:
    """The verdict of one member; ``u_used`` (max|u|, the witness) only for symmetric boxes;
    ``prefix_u``: max|u| over the steps before the member's start (shared with the base run)."""
    ok = probe_feasible(tr, rtol)
    used = max(prefix_u, float(tr.log.u_inf.max()) if len(tr.log.t) else 0.0) if symmetric else None
    t_v = None if tr.first_violation is None else tr.first_violation * tr.dt
    if not ok and t_v is None:  # diverged (or interrupted): no violation instant, not feasible
        t_v = tr.k_end * tr.dt
    return Verdict(float(U), ok, t_v, used)


def _restarts(base: Trajectory | None, Us, m: float, rtol: float, chunk: int, every: int):
    """Where each probe starts on ``base`` (the prefix argument, :func:`~.window.shared_steps`):
    per U the step offset (on the chunk grid, so every batched call stays a full chunk) and, when
    base already fails inside the shared prefix, the step of that failure (the probe's verdict,
    no run needed).  ``m``: the box at U contains ±m·U."""
    out = []
    if base is None or m <= 0 or not len(base.log.t):
        return [(0, None)] * len(Us)
    unmet = np.flatnonzero(~base.log.met(rtol))
    for U in Us:
        n = shared_steps(base, m * U) if math.isfinite(U) else len(base.log.t)
        if unmet.size and unmet[0] < n:
            out.append((0, int(unmet[0])))
            continue
        out.append(((n // chunk) * chunk // every * every, None))
    return out


#: steps per batched call of a scan (the granularity at which failed members leave the batch)
SCAN_CHUNK_STEPS = 250
#: most probes run in one batch: a probe's trajectory (its rows and step log) is held until its
#: verdict is read, so a scan's memory is bounded by this many runs, whatever the number of probes
#: (``--resolution`` allows up to MAX_SCAN_VALUES = 20 000 a window; a default scan sweeps tens)
PROBE_BATCH = 64


class _Probes:
    """The closed-loop runs of one point's scan: a window at a bound (the box of the map's shape
    scaled by U), and the batched probes of a window (:meth:`prober`)."""

    def __init__(self, settings: FeasibilitySettings, engine, n_axes: int, count: ProbeCount):
        self.settings, self.engine, self.count = settings, engine, count
        self.rtol = settings.residual_tolerance
        self.lo_shape, self.hi_shape = settings.shape.arrays(engine.N, n_axes)
        self.m_shape = float(min(np.abs(self.lo_shape).min(), self.hi_shape.min()))  # the box at U contains ±m·U
        self.E = engine.options.output_every
        self.chunk = max(self.E, SCAN_CHUNK_STEPS // self.E * self.E)

    def bounds(self, U: float) -> BoundSchedule:
        if math.isinf(U):
            return BoundSchedule.unbounded(self.engine.N)
        return BoundSchedule(U * self.lo_shape, U * self.hi_shape)

    def window(self, state, k0, k1, U, stop, record=True) -> Trajectory:
        return self.engine.run_window(state, k0, k1, self.bounds(U), stop_on_infeasible=stop, rtol=self.rtol,
                                      record_virtual=record)

    def prober(self, state, k0: int, k1: int, base: Trajectory | None) -> Callable:
        """Probes of the window [k0, k1) from ``state``; each starts where its run leaves ``base``
        (a run of this window from ``state``, kept with its rows), from base's state there."""
        return lambda Us: self._probe(state, k0, k1, base, Us)

    def _probe(self, state, k0: int, k1: int, base: Trajectory | None, Us) -> list[Verdict]:
        engine, count, rtol, E, symmetric = self.engine, self.count, self.rtol, self.E, self.settings.shape.symmetric
        count.plan(len(Us))
        plan = _restarts(base, Us, self.m_shape, rtol, self.chunk, E)
        out: list[Verdict | None] = [None] * len(Us)
        run = [i for i, (_, fail) in enumerate(plan) if fail is None]
        for i, (_, fail) in enumerate(plan):
            if fail is not None:  # base fails inside the shared prefix: so does the probe, there
                out[i] = Verdict(float(Us[i]), False, (k0 + fail) * engine.dt,
                                 float(base.log.u_inf[:fail].max(initial=0.0)) if symmetric else None)
        count.finish(len(Us) - len(run))
        # at most PROBE_BATCH members at once, each reduced to its verdict before the next
        # slice: memory is bounded by the slice, not by the number of probes (members of a
        # batch run independently, so the slicing changes no number)
        for lo in range(0, len(run), PROBE_BATCH):
            part = run[lo : lo + PROBE_BATCH]
            states = np.stack([state if plan[i][0] == 0 else
                               np.concatenate([base.z[plan[i][0] // E], state[engine.nz:]]) for i in part])
            trajs = engine.run_batch(states, k0, k1, [self.bounds(Us[i]) for i in part], stop_on_infeasible=True,
                                     rtol=rtol, chunk_steps=self.chunk, starts=[k0 + plan[i][0] for i in part])
            for i, tr in zip(part, trajs):
                off = plan[i][0]
                prefix_u = float(base.log.u_inf[:off].max(initial=0.0)) if off else 0.0
                out[i] = _verdict(Us[i], tr, rtol, symmetric, prefix_u)
            del trajs
            count.finish(len(part))
        return out


def compute_point_scan(settings: FeasibilitySettings, T_des: float, J_des: float,
                       count: ProbeCount | None = None) -> PointResult:
    """One point by the scan (:mod:`workbench.feasibility.scan`), both windows; each batch of probes
    is planned and done in ``count`` (in all, ``n_runs`` probes).

    Steady window [t_ss, t_final]: from the end state of the reference transient (at the allowed
    transient bound); floor = max u_lp along the (145) continuation (exact);
    top = max|u| of that continuation.  Transient window [t_settle, t_ss): from the state the
    run at ``--u-upper`` reaches at t_settle; floor = max u_lp along that run (exact); top = its
    max|u| over the window.  The probes of a window run in batched engine calls
    (:meth:`~workbench.simulation.engine.Engine.run_batch`, at most :data:`PROBE_BATCH` members
    a call, each reduced to its verdict before the next call), each starting where its run leaves
    that window's base run (the (145) continuation, the run at ``--u-upper``): before that step the
    two runs are the same, bit for bit (:func:`~workbench.feasibility.window.shared_steps`).
    """
    started = time.perf_counter()
    loop = _loop_for(settings, T_des, J_des)
    sim = loop.scenario.simulation
    probes = _Probes(settings, loop.engine, loop.scenario.dimension, count if count is not None else ProbeCount())
    n_steps = sim.n_steps
    k_ss = min(n_steps, _step_index(sim.steady_state_start, sim.dt))
    k_settle = min(k_ss, _step_index(settings.t_settle, sim.dt))
    c = settings.shape.scale(loop.engine.N, loop.scenario.dimension)

    def done(**kw) -> PointResult:
        return PointResult(float(T_des), float(J_des), wall_s=time.perf_counter() - started, method=Method.SCAN, **kw)

    s0 = loop.engine.initial_state(loop.initial_state())
    allowed = settings.allowed_transient_bound
    settle = probes.window(s0, 0, k_settle, allowed, False, record=False) if k_settle > 0 else None
    if settle is not None and settle.status is RunStatus.DIVERGED:
        return _diverged(done)
    s_settle = s0 if settle is None else settle.state_end
    base = _steady_base(probes.window, s_settle, k_settle, k_ss, n_steps, allowed, probes.rtol)
    if base is None:
        return _diverged(done)
    steady, u_lp_ss = _steady_scan(probes, base, k_ss, n_steps, c)
    tr_scan = _transient_scan(probes, base.ref, s_settle, k_settle, k_ss, c) if k_ss > k_settle else None
    if steady.u_sat_min is None:
        status = OUT_OF_REACH
    elif tr_scan is not None and tr_scan.u_sat_min is None:
        status = TRANSIENT_OUT_OF_REACH
    else:
        status = OK
    return done(u_sat_min=steady.u_sat_min, u_sat_robust=steady.u_sat_robust, n_intervals=steady.n_intervals,
                t_binding=steady.t_binding,
                u_sat_min_transient=None if tr_scan is None else tr_scan.u_sat_min,
                u_sat_robust_transient=None if tr_scan is None else tr_scan.u_sat_robust,
                n_intervals_transient=None if tr_scan is None else tr_scan.n_intervals,
                t_binding_transient=None if tr_scan is None else tr_scan.t_binding,
                u_lp_steady_max=u_lp_ss, u_pinv_steady_max=base.u_pinv,
                n_runs=steady.n_runs + (0 if tr_scan is None else tr_scan.n_runs), status=status,
                scan=steady, scan_transient=tr_scan)


def _steady_scan(probes: _Probes, base: _SteadyBase, k_ss: int, n_steps: int,
                 c: float) -> tuple[ScanResult, float | None]:
    """The scan of the steady window [k_ss, n_steps) from the reference's end (floor: the exact
    max u_lp of the (145) continuation, scaled by the shape's ``c``), and max u_lp along the run
    at its u_sat_min."""
    settings, rtol, s_ss = probes.settings, probes.rtol, base.ref.state_end
    floor = (base.lp or 0.0) / c
    # the witness top needs max|u| to be the scale of the box: only for the symmetric shape
    top = base.u_pinv if (base.ok and probe_feasible(base.pinv, rtol) and settings.shape.symmetric) else None
    steady = scan(probes.prober(s_ss, k_ss, n_steps, base.pinv if base.ok else None), floor, top, settings.u_upper,
                  settings.resolution, settings.tolerance)
    if steady.u_sat_min is None:
        return steady, None
    return steady, lp_max(probes.window(s_ss, k_ss, n_steps, steady.u_sat_min, True), rtol)


def _transient_scan(probes: _Probes, ref: Trajectory, s_settle, k_settle: int, k_ss: int, c: float) -> ScanResult:
    """The scan of the transient window [k_settle, k_ss) from ``s_settle`` (floor: the exact max u_lp
    of the run at ``--u-upper``, which is the reference when the allowed bound is u_upper)."""
    settings, rtol, upper = probes.settings, probes.rtol, probes.settings.u_upper
    tr_upper = ref if settings.allowed_transient_bound == upper \
        else probes.window(s_settle, k_settle, k_ss, upper, False)
    tr_floor = (lp_max(tr_upper, rtol) or 0.0) / c
    tr_top = float(tr_upper.log.u_inf.max()) if probe_feasible(tr_upper, rtol) and settings.shape.symmetric else None
    return scan(probes.prober(s_settle, k_settle, k_ss, tr_upper if tr_upper.status.finished else None), tr_floor,
                tr_top, upper, settings.resolution, settings.tolerance)
