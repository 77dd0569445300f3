"""One closed-loop run over a window of steps with a fixed symmetric bound ±U.

Built on :class:`~workbench.simulation.ClosedLoop`'s public pieces (``control_fn``,
``step_fn``, ``allocator``, ``p``), with the same sampled-data loop as ``ClosedLoop.run``: at
step k (t = k·dt) the virtual controller and (146) are evaluated and u is held over the step.
What it adds is what the bisection needs:

- it starts from a given state and step, so every probe of the steady window continues the
  same transient (the run before the window does not depend on the bound inside it);
- it stops at the first step whose residual exceeds the tolerance (an infeasible probe is
  usually cheap);
- it can record B, ν and max|u| at every step, for the LP bound afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WindowRun:
    """Outcome of :func:`run_window` over steps ``[k_start, k_stop)``.

    Attributes
    ----------
    bound : float
    feasible : bool
        Every step met ‖Bu − ν‖ ≤ rtol·‖ν‖ and the state stayed finite.
    steps_run : int
    u_inf_max : float
        max|u_i| over the steps run.
    rel_residual_max : float
    first_violation_t : float or None
    diverged : bool
    z_end : ndarray
        State after the last step run.
    B, nu, u_inf, met : ndarray or None
        Per-step logs (only with ``record=True``).
    """

    bound: float
    k_start: int
    k_stop: int
    feasible: bool
    steps_run: int
    u_inf_max: float
    rel_residual_max: float
    first_violation_t: float | None
    diverged: bool
    z_end: np.ndarray
    B: np.ndarray | None = None
    nu: np.ndarray | None = None
    u_inf: np.ndarray | None = None
    met: np.ndarray | None = None


def run_window(loop, z0: np.ndarray, k_start: int, k_stop: int, bound: float, rtol: float,
               stop_on_violation: bool = True, record: bool = False) -> WindowRun:
    """Simulate steps ``k_start .. k_stop-1`` from state ``z0`` with bound ±``bound``.

    Parameters
    ----------
    loop : ClosedLoop
        Set up with saturated allocation (it must have an ``allocator``).
    bound : float
        U of (146); ``inf`` gives the unconstrained optimum, i.e. (145).
    rtol : float
        Relative residual criterion.
    """
    dt = loop.scenario.simulation.dt
    control, step, alloc, p = loop.control_fn, loop.step_fn, loop.allocator, loop.p
    K = max(0, k_stop - k_start)
    logs = None
    if record:
        nk, N = loop.controller.n_virtual, loop.model.n * loop.model.M
        logs = (np.empty((K, nk, N)), np.empty((K, nk)), np.empty(K), np.zeros(K, bool))
    z = np.asarray(z0, float).copy()
    u_prev = None
    u_inf_max, rel_max = 0.0, 0.0
    first_bad, diverged, ran = None, False, 0
    for j in range(K):
        t = (k_start + j) * dt
        Bd, nud = control(z, t, p)
        B = np.asarray(Bd, float)
        nu = np.asarray(nud, float).ravel()
        r = alloc.allocate(B, nu, -bound, bound, u_prev)
        nrm = float(np.linalg.norm(nu))
        met = r.residual <= rtol * nrm
        rel = r.residual / nrm if nrm > 0 else (0.0 if r.residual == 0 else np.inf)
        rel_max = max(rel_max, rel)
        u_inf_max = max(u_inf_max, r.u_inf)
        if logs is not None:
            logs[0][j], logs[1][j], logs[2][j], logs[3][j] = B, nu, r.u_inf, met
        ran = j + 1
        if not met and first_bad is None:
            first_bad = t
            if stop_on_violation:
                break
        u_prev = r.u
        z = np.asarray(step(z, r.u, t, p), float).ravel()
        if not np.isfinite(z).all():
            diverged = True
            if first_bad is None:
                first_bad = t + dt
            break
    if logs is not None and ran < K:
        logs = tuple(a[:ran] for a in logs)
    feasible = first_bad is None and not diverged
    B_log, nu_log, ui_log, met_log = logs if logs is not None else (None,) * 4
    return WindowRun(bound, k_start, k_stop, feasible, ran, u_inf_max, rel_max, first_bad, diverged, z,
                     B_log, nu_log, ui_log, met_log)


def lp_upper_bounds(run: WindowRun) -> np.ndarray:
    """Upper bounds of u_lp per recorded step: max|u| where the step met ν, else inf.

    A tiny relative margin covers the residual the criterion allows.
    """
    return np.where(run.met, run.u_inf * (1 + 1e-4) + 1e-9, np.inf)
