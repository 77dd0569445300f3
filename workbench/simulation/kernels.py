"""The engine's Functions, built (and compiled, with JIT) once each: :class:`Kernels`, a cache with
typed keys.

- the step (:data:`~workbench.codegen.signatures.STEP`), symbolic and compiled;
- the row: ``output_every`` steps (:data:`~workbench.codegen.signatures.ROW`);
- the chunk: R rows in one call, for :meth:`Engine.run_window
  <workbench.simulation.engine.Engine.run_window>` (a full chunk is compiled as a whole with JIT,
  so that its loop runs in C; a shorter remainder maps the compiled row);
- the batch chunk and batch step: the row and the step ``map``-ped over b members, for
  :meth:`Engine.run_batch <workbench.simulation.engine.Engine.run_batch>`;
- the lane kernel (:mod:`workbench.codegen.lanes`), or None where it does not apply.

Large matrix (MX) systems are *unrolled*: rows are unrolled step calls and chunks a Python loop of
rows (:class:`RowLoop`; mapaccum's set-up cost grows with the graph, and a step of such a system
costs milliseconds, so the loop overhead is nothing); their builders compile their own kernels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, TypeVar

import casadi as ca
import numpy as np

from workbench.allocation.dual import SX_BODY_MAX
from workbench.codegen import lanes
from workbench.codegen.compile import FastCall, cached_jit, jit
from workbench.codegen.signatures import RECORDED, row_signature, step_signature
from workbench.config.settings import Compile
from workbench.simulation.step import StepBuilder
from workbench.simulation.steplog import N_LOG
from workbench.simulation.strategies import Strategy

V = TypeVar("V")


# ----------------------------------------------------------------------------- keys
@dataclass(frozen=True)
class StepKey:
    """The step Function, symbolic (``compiled`` False) or as run."""

    record_virtual: bool
    compiled: bool


@dataclass(frozen=True)
class RowKey:
    """``output_every`` steps, compiled if the options say so."""

    record_virtual: bool


@dataclass(frozen=True)
class ChunkKey:
    """``rows`` rows of one member."""

    rows: int
    record_virtual: bool


@dataclass(frozen=True)
class BatchKey:
    """``rows`` rows (0: one step) of ``members`` members."""

    rows: int
    members: int
    record_virtual: bool


@dataclass(frozen=True)
class LanesKey:
    """The lane-vectorised batch chunk."""


class RowLoop:
    """A chunk of R rows as a Python loop over one (compiled) row Function, with the outputs of a
    mapaccum chunk (for unrolled systems)."""

    def __init__(self, row: FastCall, R: int, E: int):
        self.row, self.R, self.E = row, R, E

    def __call__(self, state, ts, p, bounds):
        ts = np.asarray(ts).reshape(-1)
        outs = []
        s = state
        for r in range(self.R):
            o = self.row(s, ts[r * self.E : (r + 1) * self.E], p, bounds)
            outs.append(o)
            s = o[0].ravel()
        return [np.column_stack([o[i] for o in outs]) for i in range(len(outs[0]))]


# ----------------------------------------------------------------------------- the cache
class Kernels:
    """Every Function a run calls, built on first use and kept (one per key)."""

    def __init__(self, builder: StepBuilder, strategy: Strategy, options, auxiliary):
        self.builder, self.strategy, self.options = builder, strategy, options
        self.auxiliary = auxiliary
        self.state_size = builder.nz + strategy.n_warm
        self._built: dict[object, object] = {}

    def _get(self, key, build: Callable[[], V]) -> V:
        if key not in self._built:
            self._built[key] = build()
        return self._built[key]

    def forget(self, key) -> None:
        """Drop what ``key`` holds (built again on next use)."""
        self._built.pop(key, None)

    @property
    def unrolled(self) -> bool:
        """Large matrix (MX) systems: rows unrolled, chunks a Python loop of rows."""
        return self.builder.sym is ca.MX and self.builder.nz > 400

    @property
    def rows_per_chunk(self) -> int:
        return max(1, self.options.chunk_steps // self.options.output_every)

    def _compiled(self, fn: ca.Function) -> ca.Function:
        """``fn`` compiled when the options ask for JIT (with the strategy's optimisation) --
        except for unrolled systems, whose builders compile their own kernels."""
        if self.options.compile is Compile.NONE or self.unrolled:
            return fn
        level = self.strategy.optimisation
        if self.options.compile is Compile.AUTO:  # compiled where the cache holds it (jit_policy.resolve)
            return cached_jit(fn, optimisation=level) or fn
        return jit(fn, optimisation=level)

    def _symbols(self, *cols: int):
        b = cols[0] if cols else 1
        B = self.builder
        return ca.MX.sym("state", self.state_size, b), ca.MX.sym("p", B.n_p), ca.MX.sym("bounds", B.n_bounds, b)

    # ------------------------------------------------------------------ one member
    def symbolic_step(self, record_virtual: bool = False) -> ca.Function | None:
        """The step Function as built (None on the reference path)."""
        return self._get(StepKey(record_virtual, False), lambda: self.strategy.step(self.builder, record_virtual))

    def step(self, record_virtual: bool = False) -> ca.Function:
        """The step Function, compiled if the options say so."""
        return self._get(StepKey(record_virtual, True), lambda: self._compiled(self.symbolic_step(record_virtual)))

    def _row_graph(self, record_virtual: bool) -> ca.Function:
        E = self.options.output_every
        base = self.symbolic_step(record_virtual)
        step, row = step_signature(record_virtual), row_signature(record_virtual)
        state, p, bounds = self._symbols()
        ts = ca.MX.sym("ts", 1, E)
        if self.unrolled:
            s, cols = state, []
            for j in range(E):
                o = step.named(base(s, ts[0, j], p, bounds))
                cols.append(o)
                s = o["state_next"]
            o = {name: ca.horzcat(*[c[name] for c in cols]) for name in step.results if name not in ("state_next", "u")}
            o.update(state_next=s, u=cols[0]["u"])
        else:
            acc = base.mapaccum("steps", E, [0], [0])
            o = step.named(acc(state, ts, ca.repmat(p, 1, E), ca.repmat(bounds, 1, E)))
            o.update(state_next=o["state_next"][:, -1], u=o["u"][:, 0])
        res = {"state_end": o["state_next"], "u_first": o["u"], "logs": o["log"],
               **{name: o[name] for name in RECORDED if record_virtual}}
        return ca.Function("row", [state, ts, p, bounds], row.outputs(res))

    def row(self, record_virtual: bool) -> ca.Function:
        """``(state, ts[1×E], p, bounds) -> (state_end, u_first, logs[N_LOG×E](, B, ν))``."""
        return self._get(RowKey(record_virtual), lambda: self._compiled(self._row_graph(record_virtual)))

    def chunk(self, R: int, record_virtual: bool):
        """R rows in one call.  A full chunk (:attr:`rows_per_chunk` rows) is compiled as a whole
        with JIT -- the loop then runs in C; a shorter remainder maps the compiled row."""
        return self._get(ChunkKey(R, record_virtual), lambda: self._build_chunk(R, record_virtual))

    def _build_chunk(self, R: int, record_virtual: bool):
        E = self.options.output_every
        if self.unrolled:
            return RowLoop(FastCall(self.row(record_virtual)), R, E)
        full = R == self.rows_per_chunk and self.auxiliary is None
        if full and self.options.compile is not Compile.NONE:
            row = self._row_graph(record_virtual)  # compiled with the chunk, as a whole
        else:
            row = self.row(record_virtual)
        acc = row.mapaccum("rows", R, [0], [0])
        state, p, bounds = self._symbols()
        ts = ca.MX.sym("ts", 1, E * R)
        outs = acc(state, ts, ca.repmat(p, 1, R), ca.repmat(bounds, 1, R))
        fn = ca.Function(f"chunk{R}", [state, ts, p, bounds], list(outs))
        return FastCall(self._compiled(fn) if full else fn)

    # ------------------------------------------------------------------ many members
    def batch_chunk(self, R: int, b: int, record_virtual: bool) -> FastCall:
        """R rows of b members: ``(S[ns×b], ts[1×R·b·E], p, bounds[(4N+1)×b]) -> (S after each row
        [ns×R·b], u at each row start [N×R·b], logs [N_LOG×R·b·E](, B, ν))``."""
        return self._get(BatchKey(R, b, record_virtual), lambda: self._build_batch_chunk(R, b, record_virtual))

    def _build_batch_chunk(self, R: int, b: int, record_virtual: bool) -> FastCall:
        E = self.options.output_every
        acc = self.row(record_virtual).map(b).mapaccum("batch_rows", R, [0], [0])
        S, p, bounds = self._symbols(b)
        ts = ca.MX.sym("ts", 1, E * b * R)
        outs = acc(S, ts, ca.repmat(p, 1, b * R), ca.repmat(bounds, 1, R))
        return FastCall(ca.Function(f"batch{R}x{b}", [S, ts, p, bounds], list(outs)))

    def batch_step(self, b: int, record_virtual: bool) -> FastCall:
        """One step of b members (the remainder of fewer than ``output_every`` steps)."""
        return self._get(BatchKey(0, b, record_virtual), lambda: self._build_batch_step(b, record_virtual))

    def _build_batch_step(self, b: int, record_virtual: bool) -> FastCall:
        fn = self.step(record_virtual).map(b)
        S, p, bounds = self._symbols(b)
        t = ca.MX.sym("t")
        outs = fn(S, ca.repmat(t, 1, b), ca.repmat(p, 1, b), bounds)
        return FastCall(ca.Function(f"batch_step{b}", [S, t, p, bounds], list(outs)))

    def lanes(self) -> lanes.LaneKernel | None:
        """The lane-vectorised batch chunk, or None where it does not apply: interpreted runs,
        matrix (MX) systems, auxiliaries, the reference path, and N above ``dual.SX_BODY_MAX``
        (there the step's dual iteration is MX, and the UNROLLED stage A the kernel vectorises
        would not be the step's bit for bit)."""
        return self._get(LanesKey(), self._build_lanes)

    def _build_lanes(self) -> lanes.LaneKernel | None:
        B = self.builder
        if self.options.compile is not Compile.JIT or B.sym is not ca.SX or self.auxiliary is not None \
                or self.strategy.reference or self.unrolled or B.N > SX_BODY_MAX:
            return None
        layout = lanes.LaneLayout(ns=self.state_size, nz=B.nz, N=B.N, k=B.k_virtual, n_p=B.n_p, n_b=B.n_bounds,
                                  n_log=N_LOG, E=self.options.output_every)
        try:
            return self.strategy.lane_kernel(B, self.symbolic_step(False), layout)
        except (lanes.Unsupported, lanes.CompilerUnavailable):
            return None


__all__ = ["BatchKey", "ChunkKey", "Kernels", "LanesKey", "RowKey", "RowLoop", "StepKey"]
