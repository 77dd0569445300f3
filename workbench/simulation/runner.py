"""The engine's loops: a window (:func:`run_window`), a batch of windows side by side
(:func:`run_batch`) and the reference path (:func:`run_reference`), with ONE cut-and-record routine.

Each loop produces a chunk of steps at a time, a :class:`ChunkOutput` per closed loop, and hands it
to :meth:`Member.take`, which checks it (:func:`checks`: a non-finite state, or ν not met with
``stop_on_infeasible``), cuts it there and records what stands.  A stop -- Ctrl-C, or SIGTERM,
which the CLI turns into a KeyboardInterrupt (:mod:`workbench.interrupts`) -- ends every loop the
same way, through :func:`until_stopped`: the members still running end INTERRUPTED and keep the
chunks they completed.  A chunk is one compiled call (or ``chunk_steps`` steps of the reference
path), so a stop is honoured within one chunk's time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from workbench.errors import InputError
from workbench.simulation.steplog import LogRow, met
from workbench.simulation.trajectory import Layout, Trajectory, TrajectoryParts
from workbench.status import RunStatus


@dataclass(frozen=True)
class ChunkOutput:
    """One closed loop's chunk of steps: the rows (state at a row's first step, before its reset,
    and the input from it), the steps' times and logs (``N_LOG × steps``), B and ν if recorded,
    and the engine state after the chunk."""

    z_rows: np.ndarray
    u_rows: np.ndarray
    t: np.ndarray
    logs: np.ndarray
    extra: list
    state_end: np.ndarray


class AuxiliaryFull(InputError):
    """Raised by :meth:`Auxiliary.refresh <workbench.simulation.engine.Auxiliary.refresh>` when the
    values cannot hold the state (a neighbour list too short for an agent's crowd): before a run,
    an input error naming the key; during one, it stops the run there, what was computed kept
    (``RunStatus.LISTS_FULL``)."""


class Member:
    """One closed loop being run: where it is (step ``k``, engine ``state``), what it has recorded,
    and how it ended."""

    def __init__(self, k: int, state: np.ndarray, layout: Layout, started: bool = True):
        self.k0 = self.k = int(k)
        self.state = state
        self.layout = layout
        self.started = started
        self.parts = TrajectoryParts()
        self.status, self.message, self.violation = RunStatus.COMPLETED, "", None

    def take(self, out: ChunkOutput, bad: int, unmet: int) -> bool:
        """THE cut-and-record: record the chunk ``out`` up to its first non-finite step ``bad`` or
        its first step that did not meet ν ``unmet`` (-1: none; :func:`checks`), whichever comes
        first.  Returns whether the member runs on (False: it was cut, its state is NaN)."""
        dt, cut = self.layout.dt, None
        if bad >= 0:
            self.status, self.message = RunStatus.DIVERGED, f"non-finite state at t = {dt * (self.k + bad):.6g}"
            cut = int(bad)
        if unmet >= 0 and (cut is None or unmet < cut):
            cut = int(unmet)
            self.status, self.violation = RunStatus.INFEASIBLE, self.k + cut
            self.message = f"ν not met at t = {dt * self.violation:.6g}"
        if cut is not None:  # the state after a cut is not kept: the window ends there
            self.parts.add(out.z_rows, out.u_rows, out.t, out.logs, out.extra, upto=cut, every=self.layout.output_every)
            self.k += cut
            self.state = np.full(np.shape(out.state_end), np.nan)
            return False
        self.parts.add(out.z_rows, out.u_rows, out.t, out.logs, out.extra)
        self.k += len(out.t)
        self.state = out.state_end
        return True

    def interrupt(self) -> None:
        """Stopped by Ctrl-C or SIGTERM at step ``k``."""
        t = self.k * self.layout.dt
        self.status = RunStatus.INTERRUPTED
        self.message = f"interrupted at t = {t:.6g}" if self.started else f"interrupted before its start t = {t:.6g}"

    def stop(self, status: RunStatus, message: str) -> None:
        """Stopped early at step ``k``, its state kept (``status.stopped``)."""
        self.status, self.message = status, f"stopped at t = {self.k * self.layout.dt:.6g}: {message}"

    def trajectory(self) -> Trajectory:
        return self.parts.trajectory(self.layout, self.k0, self.k, np.array(self.state, float, copy=True),
                                     self.status, self.message, self.violation)


def checks(L: np.ndarray, ends: np.ndarray, rtol: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The checks after a chunk, for every member of it at once: logs ``L`` (b, N_LOG, steps), end
    states (ns, b).  Returns (first step whose input state was non-finite -- its log is then
    non-finite; ``steps`` if only the end state is --, first step that did not meet ν by
    :func:`~workbench.simulation.steplog.met`, or -1 for none) per member; the second is all -1
    without ``rtol``."""
    res, u_inf, nu = L[:, LogRow.RESIDUAL], L[:, LogRow.U_INF], L[:, LogRow.NU_NORM]
    finite = np.isfinite(res) & np.isfinite(u_inf) & np.isfinite(nu)
    steps = L.shape[2]
    cuts = np.where(finite.all(axis=1), np.where(np.isfinite(ends).all(axis=0), -1, steps), np.argmin(finite, axis=1))
    if rtol is None:
        return cuts, np.full(L.shape[0], -1)
    unmet = ~met(res, nu, rtol)
    return cuts, np.where(unmet.any(axis=1), np.argmax(unmet, axis=1), -1)


def take_one(member: Member, out: ChunkOutput, rtol: float | None) -> bool:
    """:meth:`Member.take` of one member's chunk, checked alone."""
    bad, unmet = checks(np.asarray(out.logs, float)[None], np.asarray(out.state_end)[:, None], rtol)
    return member.take(out, int(bad[0]), int(unmet[0]))


def interrupted(exc: BaseException) -> bool:
    """Whether an exception is a stop: a KeyboardInterrupt (Ctrl-C; SIGTERM, which the CLI turns
    into one, :mod:`workbench.interrupts`), or an error caused by one -- the ``SystemError``
    CasADi raises when the interrupt comes inside one of its calls."""
    seen = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def until_stopped(loop: Callable[[], None], running: Callable[[], Iterable[Member]]) -> None:
    """Run ``loop``; on a stop (:func:`interrupted`), the members ``running()`` then names end
    INTERRUPTED.  Any other exception propagates (a SystemError of CasADi's own included)."""
    try:
        loop()
    except (KeyboardInterrupt, SystemError) as exc:
        if not interrupted(exc):
            raise
        for m in running():
            m.interrupt()


__all__ = ["AuxiliaryFull", "ChunkOutput", "Member", "checks", "interrupted", "take_one", "until_stopped"]
