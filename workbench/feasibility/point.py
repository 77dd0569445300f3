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

import math
import time
from dataclasses import dataclass

from workbench.allocation.linf import max_u_lp
from workbench.config.scenario import from_dict
from workbench.feasibility.bracket import bisect
from workbench.feasibility.settings import FeasibilitySettings
from workbench.feasibility.window import WindowRun, WindowRunner, lp_upper_bounds

OK = "ok"
OUT_OF_REACH = "out_of_reach"
TRANSIENT_OUT_OF_REACH = "transient_out_of_reach"
DIVERGED = "diverged"


@dataclass(frozen=True)
class PointResult:
    """One row of ``feasibility.csv`` (None is an empty cell)."""

    T_des: float
    J_des: float
    u_sat_min: float | None
    u_sat_min_transient: float | None
    u_lp_steady_max: float | None
    u_pinv_steady_max: float | None
    n_bisection: int
    status: str
    wall_s: float


def point_scenario(settings: FeasibilitySettings, T_des: float, J_des: float):
    """The scenario of one grid point: T_des, J_des set, saturated allocation (146)."""
    raw = settings.scenario_raw
    raw.setdefault("targets", {})
    raw["targets"]["T_des"] = float(T_des)
    raw["targets"]["J_des"] = float(J_des)
    alloc = raw.setdefault("allocation", {})
    alloc["method"] = "saturated"
    for k in ("u_max", "u_max_transient", "t_transient"):
        alloc.pop(k, None)
    return from_dict(raw, name=settings.scenario_name)


def _lp_max(run: WindowRun) -> float | None:
    if run.B is None or len(run.B) == 0:
        return None
    value, _ = max_u_lp(run.B, run.nu, lp_upper_bounds(run))
    return value if math.isfinite(value) else None


def compute_point(settings: FeasibilitySettings, T_des: float, J_des: float) -> PointResult:
    """Compute one grid point (a picklable top-level function, run in a worker)."""
    from workbench.simulation.closed_loop import ClosedLoop

    started = time.perf_counter()
    scenario = point_scenario(settings, T_des, J_des)
    loop = ClosedLoop(scenario)
    run_window = WindowRunner(loop).run
    sim = scenario.simulation
    n_steps = sim.n_steps
    k_ss = min(n_steps, int(math.ceil(sim.steady_state_start / sim.dt - 1e-9)))
    rtol, tol, upper = settings.residual_tolerance, settings.tolerance, settings.u_upper
    z0 = loop.initial_state()

    def done(**kw) -> PointResult:
        return PointResult(float(T_des), float(J_des), wall_s=time.perf_counter() - started, **kw)

    ref = run_window(z0, 0, k_ss, settings.allowed_transient_bound, rtol, stop_on_violation=False, record=True)
    if ref.diverged:
        return done(u_sat_min=None, u_sat_min_transient=None, u_lp_steady_max=None, u_pinv_steady_max=None,
                    n_bisection=0, status=DIVERGED)
    z_ss = ref.z_end

    # ---- steady window
    pinv = run_window(z_ss, k_ss, n_steps, math.inf, rtol, stop_on_violation=False, record=True)
    u_pinv = pinv.u_inf_max if not pinv.diverged else None
    floor = _lp_max(pinv) if not pinv.diverged else None
    final: dict[str, WindowRun] = {}
    if pinv.feasible:
        final["run"] = pinv

    def steady_probe(U: float):
        r = run_window(z_ss, k_ss, n_steps, U, rtol, stop_on_violation=True, record=True)
        if r.feasible:
            final["run"] = r
            return True, r.u_inf_max
        return False, None

    witness = pinv.u_inf_max if pinv.feasible and pinv.u_inf_max <= upper else None
    steady = bisect(steady_probe, floor or 0.0, upper, tol, upper_witness=witness)
    u_sat = steady.value
    u_lp_ss = _lp_max(final["run"]) if u_sat is not None else None

    # ---- transient window [0, t_ss)
    u_tr = None
    if k_ss > 0:
        if settings.allowed_transient_bound == upper:
            tr_upper = ref
        else:
            tr_upper = run_window(z0, 0, k_ss, upper, rtol, stop_on_violation=False, record=True)
        tr_floor = _lp_max(tr_upper) or 0.0

        def transient_probe(U: float):
            r = run_window(z0, 0, k_ss, U, rtol, stop_on_violation=True, record=False)
            return (True, r.u_inf_max) if r.feasible else (False, None)

        tr_witness = tr_upper.u_inf_max if tr_upper.feasible else None
        if tr_witness is not None:
            u_tr = bisect(transient_probe, tr_floor, upper, tol, upper_witness=tr_witness).value
    if u_sat is None:
        status = OUT_OF_REACH
    elif u_tr is None and k_ss > 0:
        status = TRANSIENT_OUT_OF_REACH
    else:
        status = OK
    return done(u_sat_min=u_sat, u_sat_min_transient=u_tr, u_lp_steady_max=u_lp_ss, u_pinv_steady_max=u_pinv,
                n_bisection=steady.n_probes, status=status)
