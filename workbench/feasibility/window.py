"""What the feasibility map needs from an engine window (no loop in here: the engine runs it).

A probe is one :meth:`~workbench.simulation.engine.Engine.run_window` with a symmetric bound ±U
and ``stop_on_infeasible``: it ends at the first step with ‖Bu − ν‖ > rtol·‖ν‖.  With
``record_virtual`` the window also keeps B and ν of every step, for the LP bound u_lp.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.allocation.linf import max_u_lp
from workbench.simulation.engine import Trajectory


def probe_feasible(traj: Trajectory, rtol: float) -> bool:
    """Every step of the window met ν (to ``rtol``) and the state stayed finite."""
    return traj.status.finished and bool(traj.log.met(rtol).all())


def shared_steps(base: Trajectory, scale: float) -> int:
    """How many steps from its start a run shares with ``base`` (bit for bit) when its box
    contains ±``scale``: up to the first step where base's u was not (145) kept by the allocator or
    max|u| exceeded ``scale``.

    Before that step both runs are at the same state, where (145) lies in both boxes and meets ν,
    so both keep it (the dual strategy returns (145) itself when it lies in the box, and leaves
    its warm start unchanged): the same u, the same next state.
    """
    ok = base.log.kept & (base.log.u_inf <= scale)
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if bad.size else len(ok)


def lp_upper_bounds(traj: Trajectory, rtol: float) -> np.ndarray:
    """Upper bounds of u_lp per recorded step: max|u| where the step met ν, else inf.

    A tiny relative margin covers the residual the criterion allows.
    """
    return np.where(traj.log.met(rtol), traj.log.u_inf * (1 + 1e-4) + 1e-9, np.inf)


def lp_max(traj: Trajectory, rtol: float) -> float | None:
    """max over the window of u_lp(B_k, ν_k), exact (None if nothing was recorded or it is infinite)."""
    if traj.B is None or len(traj.B) == 0:
        return None
    value, _ = max_u_lp(traj.B, traj.nu, lp_upper_bounds(traj, rtol))
    return value if math.isfinite(value) else None
