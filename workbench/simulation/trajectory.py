"""What a window of the engine gives: :class:`Trajectory`, assembled chunk by chunk by
:class:`TrajectoryParts`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.simulation.steplog import N_LOG, StepLog
from workbench.status import RunStatus


@dataclass(frozen=True)
class Trajectory:
    """One window ``[k0, k_end)`` of a run (python-control's TimeResponseData, in spirit).

    Attributes
    ----------
    k0, k_end : int
        First step and one past the last step run.
    t : ndarray (R,)
        Row times: ``k0·dt``, then every ``output_every`` steps, and the end if it is not a row.
    z : ndarray (R, nz)
        States at the row times.
    u : ndarray (R-1, nu) or (R, nu)
        Input applied from each row time on (the end row has none).
    log : StepLog
        Per step.
    state_end : ndarray
        The engine state after the last step (plant state and warm start): start the next window here.
    status : RunStatus
    message : str
    first_violation : int or None
        With ``stop_on_infeasible``: the first step that did not meet ν.
    wall_time_s : float
    B, nu : ndarray or None
        With ``record_virtual``: B (K, k, N) and ν (K, k) at every step.
    """

    k0: int
    k_end: int
    dt: float
    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    log: StepLog
    state_end: np.ndarray
    nz: int
    status: RunStatus
    message: str = ""
    first_violation: int | None = None
    wall_time_s: float = 0.0
    B: np.ndarray | None = field(default=None, repr=False)
    nu: np.ndarray | None = field(default=None, repr=False)

    @property
    def z_end(self) -> np.ndarray:
        return self.state_end[: self.nz]

    @property
    def steps(self) -> int:
        return self.k_end - self.k0

    @property
    def feasible(self) -> bool:
        """Every step met ν and the state stayed finite."""
        return self.status is RunStatus.COMPLETED


@dataclass(frozen=True)
class Layout:
    """The sizes a trajectory is assembled with: plant state nz, inputs N, ν's size k, dt and
    steps per row."""

    nz: int
    N: int
    k_virtual: int
    dt: float
    output_every: int


class TrajectoryParts:
    """Accumulates rows, logs (raw ``N_LOG × steps`` matrices, one StepLog at the end) and recorded
    B, ν chunk by chunk."""

    def __init__(self):
        self.z, self.u, self.t, self.logs, self.extra = [], [], [], [], []

    def add(self, z_rows, u_rows, t, logs, extra, upto: int | None = None, every: int = 1):
        """A chunk's rows, step times, logs and recorded B, ν; only its first ``upto`` steps (and
        their rows, one every ``every`` steps) if given."""
        if upto is not None:
            n_rows = -(-upto // every) if upto > 0 else 0
            z_rows, u_rows = z_rows[:n_rows], u_rows[:n_rows]
            t, logs = t[:upto], logs[:, :upto]
            extra = [e[:, :upto] for e in extra]
        self.z.append(np.asarray(z_rows).reshape(len(z_rows), -1) if len(z_rows) else None)
        self.u.append(np.asarray(u_rows).reshape(len(u_rows), -1) if len(u_rows) else None)
        self.t.append(t)
        self.logs.append(logs)
        self.extra.append(extra)

    def trajectory(self, layout: Layout, k0, k_end, state_end, status, message, violation) -> Trajectory:
        nz, N = layout.nz, layout.N
        z = np.concatenate([a for a in self.z if a is not None] or [np.zeros((0, nz))])
        u = np.concatenate([a for a in self.u if a is not None] or [np.zeros((0, N))])
        if self.logs:
            log = StepLog.from_matrix(np.concatenate(self.t), np.concatenate(self.logs, axis=1))
        else:
            log = StepLog.from_matrix(np.zeros(0), np.zeros((N_LOG, 0)))
        t = layout.dt * (k0 + layout.output_every * np.arange(len(z)))
        B = nu = None
        ex = [e for e in self.extra if e]
        if ex:
            Bcat = np.concatenate([e[0] for e in ex], axis=1)
            B = Bcat.T.reshape(-1, N, layout.k_virtual).transpose(0, 2, 1)
            nu = np.concatenate([e[1] for e in ex], axis=1).T
        z_end = np.asarray(state_end, float)[:nz]
        if status.finished or status.stopped:  # the end state is the last row
            t = np.append(t, layout.dt * k_end)
            z = np.vstack([z, z_end[None, :]])
        if status is RunStatus.COMPLETED and log.best_effort_steps:
            status = RunStatus.COMPLETED_BEST_EFFORT
            message = message or f"(146) infeasible at {log.best_effort_steps} steps: best effort used"
        return Trajectory(k0=k0, k_end=k_end, dt=layout.dt, t=t, z=z, u=u, log=log,
                          state_end=np.asarray(state_end), nz=nz, status=status, message=message,
                          first_violation=violation, B=B, nu=nu)


__all__ = ["Layout", "Trajectory", "TrajectoryParts"]
