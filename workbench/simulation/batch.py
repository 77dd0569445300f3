"""Many closed loops of one step side by side: :func:`run_batch`, the loop of
:meth:`Engine.run_batch <workbench.simulation.engine.Engine.run_batch>`.

The members run in one call per chunk (the lane kernel, or the row ``map``-ped over the members
and ``mapaccum``-ed over the rows); after every chunk each member's part goes through the one
cut-and-record (:meth:`Member.take <workbench.simulation.runner.Member.take>`), and the members it
cut leave the batch, so a member costs only the steps it runs (to a chunk).  A member may join
later, at its own start step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from workbench.codegen.signatures import RECORDED, row_signature, step_signature
from workbench.simulation.runner import ChunkOutput, Member, checks, until_stopped
from workbench.simulation.steplog import N_LOG

if TYPE_CHECKING:
    from workbench.simulation.engine import Engine


@dataclass(frozen=True)
class BatchOutput:
    """A chunk of b members: end states ``S`` (ns, b), row states ``Z`` (nz, rows, b), row inputs
    ``U`` (N, rows, b), logs ``L`` (b, N_LOG, steps), recorded ``X`` (each (dim, b, steps)) and
    the steps' times."""

    S: np.ndarray
    Z: np.ndarray
    U: np.ndarray
    L: np.ndarray
    X: list
    t: np.ndarray

    def member(self, j: int) -> ChunkOutput:
        return ChunkOutput(self.Z[:, :, j].T, self.U[:, :, j].T, self.t, self.L[j], [x[:, j, :] for x in self.X],
                           self.S[:, j])


class Batch:
    """The members' states and who runs: ``active`` members (columns of ``S``), ``pending`` ones
    (start, member) that join when the batch reaches their start."""

    def __init__(self, engine: "Engine", members: list[Member], states: np.ndarray, k0: int, k1: int,
                 bvecs: np.ndarray, rtol: float | None, record: bool, rows_max: int):
        self.engine, self.members, self.states = engine, members, states
        self.k, self.k1, self.bvecs, self.rtol, self.record, self.rows_max = k0, k1, bvecs, rtol, record, rows_max
        first = np.array([m.k for m in members], dtype=int)
        self.active = np.flatnonzero(first == k0)
        self.pending = sorted((int(first[m]), int(m)) for m in np.flatnonzero(first > k0))
        self.S = states[self.active].T.copy()  # (state_size, active members)

    def running(self) -> list[Member]:
        """The members a stop ends: the active ones, and the pending ones whose start is before k1."""
        return [self.members[m] for m in self.active] + [self.members[m] for st, m in self.pending if st < self.k1]

    def _join(self) -> None:
        joining = [m for st, m in self.pending if st <= self.k]
        if joining:
            self.pending = [(st, m) for st, m in self.pending if st > self.k]
            self.active = np.concatenate([self.active, joining]).astype(int)
            self.S = np.concatenate([self.S, self.states[joining].T], axis=1)
            for m in joining:
                self.members[m].started = True

    def run(self) -> None:
        E = self.engine.options.output_every
        while self.k < self.k1 and (self.active.size or self.pending):
            self._join()
            if not self.active.size:
                self.k = self.pending[0][0]
                continue
            rows = min(self.rows_max, (self.k1 - self.k) // E)
            if self.pending:
                rows = min(rows, (self.pending[0][0] - self.k) // E)
            out = self._rows(rows) if rows >= 1 else self._steps(self.k1 - self.k)
            cuts, unmet = checks(out.L, out.S, self.rtol)
            keep = np.array([self.members[m].take(out.member(j), int(cuts[j]), int(unmet[j]))
                             for j, m in enumerate(self.active)], dtype=bool)
            self.S = out.S[:, keep].copy()
            self.active = self.active[keep]
            self.k += len(out.t)

    def _rows(self, rows: int) -> BatchOutput:
        """``rows`` rows of every active member in one call: the lane kernel, or the mapped row,
        which takes every member's times."""
        e, E, b = self.engine, self.engine.options.output_every, self.active.size
        steps = rows * E
        ts = (e.dt * (self.k + np.arange(steps))).reshape(rows, 1, E)
        bounds = self.bvecs[:, self.active]
        lane = None if self.record else e.kernels.lanes()
        if lane is not None:
            out = lane(self.S, ts.reshape(-1), e.p, bounds, rows)
        else:
            out = e.kernels.batch_chunk(rows, b, self.record)(self.S, np.repeat(ts, b, axis=1).reshape(1, -1), e.p,
                                                              bounds)
        out = row_signature(self.record).named(out)
        ends = out["state_end"].reshape(-1, rows, b)  # member j after row r in column r·b + j
        starts = np.concatenate([self.S[:, None, :], ends[:, :-1, :]], axis=1)  # (ns, rows, b)
        L = out["logs"].reshape(N_LOG, rows, b, E).transpose(2, 0, 1, 3).reshape(b, N_LOG, steps)
        X = [x.reshape(x.shape[0], rows, b, E).transpose(0, 2, 1, 3).reshape(x.shape[0], b, steps)
             for x in (out[name] for name in RECORDED if name in out)]
        return BatchOutput(ends[:, -1, :], starts[: e.nz], out["u_first"].reshape(e.N, rows, b), L, X,
                           e.dt * (self.k + np.arange(steps)))

    def _steps(self, steps: int) -> BatchOutput:
        """Fewer than ``output_every`` steps left: one mapped step at a time."""
        e = self.engine
        fn, sig = e.kernels.batch_step(self.active.size, self.record), step_signature(self.record)
        recorded = [name for name in RECORDED if name in sig.results]
        cols, xcols, s, u0 = [], [], self.S, None
        for j in range(steps):
            o = sig.named(fn(s, e.dt * (self.k + j), e.p, self.bvecs[:, self.active]))
            u0 = o["u"] if j == 0 else u0
            cols.append(o["log"])
            xcols.append([o[name] for name in recorded])
            s = o["state_next"]
        L = np.stack(cols, axis=2).transpose(1, 0, 2)  # (b, N_LOG, steps)
        X = [np.stack([x[i] for x in xcols], axis=2) for i in range(len(recorded))]
        return BatchOutput(s, self.S[: e.nz, None, :], u0[:, None, :], L, X, e.dt * (self.k + np.arange(steps)))


def run_batch(engine: "Engine", states: np.ndarray, first: np.ndarray, k0: int, k1: int, bvecs: np.ndarray,
              rtol: float | None, record: bool, rows_max: int) -> list[Member]:
    """Every member ``m`` from its start ``first[m]`` (state ``states[m]``) to k1, side by side;
    the members, each with its record and how it ended."""
    members = [Member(int(first[m]), states[m].copy(), engine.layout, started=bool(first[m] == k0))
               for m in range(len(first))]
    batch = Batch(engine, members, states, k0, k1, bvecs, rtol, record, rows_max)
    until_stopped(batch.run, batch.running)
    return members


__all__ = ["Batch", "BatchOutput", "run_batch"]
