"""One closed-loop run over a window of steps with a fixed symmetric bound ±U.

Built on :class:`~workbench.simulation.ClosedLoop`'s public pieces (``control_fn``,
``step_fn``, ``allocator``, ``p``), with the same sampled-data loop as ``ClosedLoop.run``: at
step k (t = k·dt) the virtual controller and (146) are evaluated and u is held over the step.
What it adds is what the bisection needs (this is the "cheaper run that stops early" the
feasibility map needs, kept here rather than in the core):

- it starts from a given state and step, so every probe of the steady window continues the
  same transient (the run before the window does not depend on the bound inside it);
- it stops at the first step whose residual exceeds the tolerance (an infeasible probe is
  usually cheap);
- it can record B, ν and max|u| at every step, for the LP bound afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class WindowRun:
    """Outcome of :meth:`WindowRunner.run` over steps ``[k_start, k_stop)``.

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


class WindowRunner:
    """Window runs of one :class:`~workbench.simulation.ClosedLoop` (set up with saturated
    allocation, so that it has an ``allocator``).

    Setup builds one extra CasADi Function from the loop's public ``step_fn`` and
    ``control_pinv_fn`` (or ``control_fn``): ``(z, u, t, p) -> (z⁺, B, ν, u_(145))`` at
    ``(z⁺, t+dt)``, one call per step; (145) is handed to the allocator as its first candidate,
    exactly as ``ClosedLoop.allocate`` does, so a window run is step for step the loop's own.
    """

    def __init__(self, loop):
        self.loop = loop
        self.dt = loop.scenario.simulation.dt
        nz = loop.step_fn.size1_in(0)
        nu_ = loop.step_fn.size1_in(1)
        z, u, t = ca.SX.sym("z", nz), ca.SX.sym("u", nu_), ca.SX.sym("t")
        p = ca.SX.sym("p", loop.step_fn.size1_in(3))
        zn = loop.step_fn(z, u, t, p)
        # the loop's controller, with (145) fused in when it offers it (the allocator's first candidate)
        self._control = getattr(loop, "control_pinv_fn", None) or loop.control_fn
        outs = self._control(zn, t + self.dt, p)
        outs = outs if isinstance(outs, (tuple, list)) else [outs]
        self._step_control = ca.Function("step_control", [z, u, t, p], [zn, *outs])
        self.n_virtual = loop.control_fn.size1_out(0)
        self.N = nu_

    def _unpack(self, outs):
        B, nu = outs[0].full(), outs[1].full().ravel()
        return B, nu, (outs[2].full().ravel() if len(outs) > 2 else None)

    def run(self, z0: np.ndarray, k_start: int, k_stop: int, bound: float, rtol: float,
            stop_on_violation: bool = True, record: bool = False) -> WindowRun:
        """Simulate steps ``k_start .. k_stop-1`` from state ``z0`` with bound ±``bound``.

        Parameters
        ----------
        bound : float
            U of (146); ``inf`` gives the unconstrained optimum, i.e. (145).
        rtol : float
            A step meets ν when ‖Bu − ν‖ ≤ rtol·‖ν‖.
        stop_on_violation : bool
            Stop at the first step that does not meet ν.
        record : bool
            Keep B, ν, max|u| and the verdict of every step.
        """
        loop, dt = self.loop, self.dt
        alloc, p = loop.allocator, loop.p
        K = max(0, k_stop - k_start)
        logs = None
        if record:
            logs = (np.empty((K, self.n_virtual, self.N)), np.empty((K, self.n_virtual)), np.empty(K), np.zeros(K, bool))
        z = np.asarray(z0, float).copy()
        u_prev = None
        u_inf_max, rel_max = 0.0, 0.0
        first_bad, diverged, ran = None, False, 0
        if K:
            B, nu, u_free = self._unpack(self._control(z, k_start * dt, p))
        for j in range(K):
            t = (k_start + j) * dt
            r = alloc.allocate(B, nu, -bound, bound, u_prev, u_free=u_free) if u_free is not None else \
                alloc.allocate(B, nu, -bound, bound, u_prev)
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
            outs = self._step_control(z, r.u, t, p)
            z = outs[0].full().ravel()
            if not np.isfinite(z).all():
                diverged = True
                if first_bad is None:
                    first_bad = t + dt
                break
            B, nu, u_free = self._unpack(outs[1:])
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
