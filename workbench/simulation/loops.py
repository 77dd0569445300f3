"""One closed loop over a window: the compiled chunks (:func:`run_compiled`) or the reference path
(:func:`run_reference`, (146) solved in Python at every step), both through the one
cut-and-record of :mod:`workbench.simulation.runner`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from workbench.codegen.signatures import RECORDED, row_signature, step_signature
from workbench.simulation.kernels import RowLoop
from workbench.simulation.runner import AuxiliaryFull, ChunkOutput, Member, take_one, until_stopped
from workbench.simulation.steplog import N_LOG, LogRow, met
from workbench.status import RunStatus

if TYPE_CHECKING:
    from workbench.simulation.engine import BoundSchedule, Engine


def run_compiled(engine: "Engine", member: Member, k1: int, bounds: "BoundSchedule", stop: bool, rtol: float,
                 record: bool, progress, p: np.ndarray) -> None:
    """Steps ``member.k .. k1-1`` in compiled chunks of :attr:`Kernels.rows_per_chunk` rows.

    With auxiliary values (a large swarm's neighbour lists) they are refreshed before each chunk,
    and a chunk keeps the rows over which they held (:meth:`Auxiliary.tracker`): a chunk of rows
    in Python (:class:`~workbench.simulation.kernels.RowLoop`) stops there; a compiled chunk, as
    long as the refresh's estimate, is cut there (kept: at least its first row)."""
    E = engine.options.output_every
    bvec = bounds.vector()
    aux, kernels = engine.system.auxiliary, engine.kernels
    p = p.copy()

    def loop():
        limit = None
        while member.k < k1:
            k, state = member.k, member.state
            if aux is not None:  # fresh values for every chunk
                values, valid_steps = aux.refresh(state[: engine.nz])
                p[p.size - aux.size :] = values
                limit = kernels.rows_per_chunk if kernels.unrolled else max(1, valid_steps // E)
            rows = min(kernels.rows_per_chunk, (k1 - k) // E, limit or kernels.rows_per_chunk)
            if rows < 1:  # the remainder of fewer than output_every steps, one step a call
                out = _steps(engine, state, k, k1 - k, p, bvec, record)
            else:
                ts = (engine.dt * (k + np.arange(rows * E))).reshape(1, -1)
                raw, holds = _chunk(engine, kernels.chunk(rows, record), state, ts, p, bvec, record)
                if holds is not None and not holds.first_held:  # faster than the skin allows in a row:
                    out = _steps(engine, state, k, E, p, bvec, record, aux)  # this row a step at a time
                else:
                    out = _rows(engine, state, k, np.shape(raw["state_end"])[1] * E, raw)
            if not take_one(member, out, rtol if stop else None):
                return
            if progress is not None:
                progress(member.k, k1)

    def loop_until_full():
        try:
            loop()
        except AuxiliaryFull as exc:  # mid-run (the initial state was checked before the build)
            member.stop(RunStatus.LISTS_FULL, f"{exc.key}: {exc.message}")

    until_stopped(loop_until_full, lambda: [member])


def _chunk(engine: "Engine", chunk, state, ts, p, bvec, record: bool):
    """A chunk's results by name, and None -- or, with auxiliary values, the results cut to the
    rows over which they held (the first row always kept) and the tracker that said so."""
    named = row_signature(record).named
    aux = engine.system.auxiliary
    if aux is None:
        return named(chunk(state, ts, p, bvec)), None
    holds = aux.tracker(state[: engine.nz], engine.options.output_every)
    if isinstance(chunk, RowLoop):  # it stops there itself
        return named(chunk(state, ts, p, bvec, holds)), holds
    raw = named(chunk(state, ts, p, bvec))
    ends = np.asarray(raw["state_end"])[: engine.nz].T
    kept = next((r for r in range(len(ends)) if not holds(ends[r]) and r > 0), len(ends))  # in turn
    return _first_rows(raw, kept, engine.options.output_every), holds


def _first_rows(raw: dict, rows: int, E: int) -> dict:
    """A chunk's results (:func:`~workbench.codegen.signatures.row_signature`) cut to its first
    ``rows`` rows: the per-row columns (state after, u at the start) and the per-step ones."""
    out = {}
    for name, value in raw.items():
        value = np.asarray(value)
        per_step = name not in ("state_end", "u_first")
        out[name] = value[:, : rows * E] if per_step else value[:, :rows]
    return out


def _rows(engine: "Engine", state, k: int, n: int, raw: dict) -> ChunkOutput:
    """A chunk's results by name (:func:`~workbench.codegen.signatures.row_signature`: the state
    after each row, u at each row start, logs(, B, ν)) as a ChunkOutput."""
    ends = raw["state_end"]
    starts = np.column_stack([state, ends[:, :-1]])
    extra = [raw[name] for name in RECORDED if name in raw]
    return ChunkOutput(starts[: engine.nz].T, raw["u_first"].T, engine.dt * (k + np.arange(n)),
                       np.asarray(raw["logs"], float).reshape(N_LOG, -1), extra, ends[:, -1])


def _steps(engine: "Engine", state, k: int, n: int, p, bvec, record: bool, aux=None) -> ChunkOutput:
    """n <= output_every steps (one row at most), one (interpreted) step Function call each.  With
    ``aux`` its values are refreshed before a step over which they would not hold (and the step
    done again after a refresh where they did not): a row whose agents outrun the skin."""
    fn, sig = engine.kernels.step_call(record), step_signature(record)
    recorded = [name for name in RECORDED if name in sig.results]
    cols, extra_cols, s = [], [], state
    z_rows = u_rows = None
    p, tracker = p.copy(), None

    def refresh(z):
        p[p.size - aux.size :] = aux.refresh(z[: engine.nz])[0]
        return aux.tracker(z[: engine.nz], 1)

    for j in range(n):
        if aux is not None and (tracker is None or not tracker.another_row()):
            tracker = refresh(s)
        o = sig.named(fn(s, engine.dt * (k + j), p, bvec))
        if aux is not None and not tracker(np.asarray(o["state_next"]).ravel()):
            tracker = refresh(s)  # stale within the step: again from fresh values (as exact as a step can be)
            o = sig.named(fn(s, engine.dt * (k + j), p, bvec))
            tracker(np.asarray(o["state_next"]).ravel())
        if j == 0:
            z_rows, u_rows = np.asarray([s[: engine.nz]]), np.asarray([np.asarray(o["u"]).ravel()])
        cols.append(np.asarray(o["log"]).ravel())
        extra_cols.append([np.asarray(o[name]).ravel() for name in recorded])
        s = np.asarray(o["state_next"]).ravel()
    extra = [np.column_stack([c[i] for c in extra_cols]) for i in range(len(recorded))]
    return ChunkOutput(z_rows, u_rows, engine.dt * (k + np.arange(n)), np.column_stack(cols), extra, s)


def run_reference(engine: "Engine", member: Member, k1: int, bounds: "BoundSchedule", stop: bool, rtol: float,
                  record: bool, progress, p: np.ndarray) -> None:
    """The reference path: (146) solved in Python at every step (qpOASES or IPOPT), in chunks of
    :attr:`Kernels.rows_per_chunk` rows; a chunk ends early at a step that did not meet ν (with
    ``stop``) or a non-finite state."""
    n_chunk = engine.kernels.rows_per_chunk * engine.options.output_every
    warm = [None]  # the allocator's warm start: the previous step's u

    def loop():
        while member.k < k1:
            out = _reference_chunk(engine, member.state, member.k, min(n_chunk, k1 - member.k), bounds,
                                   rtol if stop else None, record, p, warm)
            if not take_one(member, out, rtol if stop else None):
                return
            if progress is not None:
                progress(member.k, k1)

    until_stopped(loop, lambda: [member])


def _reference_chunk(engine: "Engine", state, k0: int, n: int, bounds, rtol, record, p, warm) -> ChunkOutput:
    E, dt, nz = engine.options.output_every, engine.dt, engine.nz
    reset = engine.system.reset if engine.system.sync_every > 0 else None
    z = state[:nz].copy()
    zs, us, cols, Bs, nus = [], [], [], [], []
    for k in range(k0, k0 + n):
        t = k * dt
        row = (k - k0) % E == 0
        if row:  # the row holds the state before this step's reset, as the compiled path does
            zs.append(z.copy())
        sep = engine.builder.separation_at(z, p)  # at the step's starting state, before its reset
        if reset is not None and k % engine.system.sync_every == 0:
            z = np.asarray(reset(z, t, p)).ravel()
        u, log, (B, nu) = engine.strategy.allocate_numeric(engine.builder, z, t, p, bounds, warm[0])
        log = np.concatenate([log, sep])
        warm[0] = u
        if row:
            us.append(u)
        cols.append(log)
        if record:
            Bs.append(B.ravel(order="F"))
            nus.append(nu)
        if rtol is not None and not met(log[LogRow.RESIDUAL], log[LogRow.NU_NORM], rtol):
            break  # the chunk ends at the step that did not meet ν (the check cuts it there)
        z = engine.integrate(z, u, t, p).full().ravel()
        if not np.isfinite(z).all():
            break
    extra = [np.stack(Bs, axis=1), np.stack(nus, axis=1)] if record else []
    state_end = np.concatenate([z, np.zeros(engine.state_size - nz)])
    return ChunkOutput(np.asarray(zs).reshape(-1, nz), np.asarray(us).reshape(-1, engine.N),
                       dt * (k0 + np.arange(len(cols))), np.column_stack(cols), extra, state_end)


__all__ = ["run_compiled", "run_reference"]
