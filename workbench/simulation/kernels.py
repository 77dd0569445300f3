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

With JIT the Functions a run calls are compiled as ONE library, a :class:`Family` (the step, row
and whole chunk of each record flag asked for, and the lane kernel): their C is generated
together, so the step the row and the chunk contain is compiled once (thesis-3.4's dual step:
536 kB of C for the three, against 504 + 513 + 532 kB as three libraries), and the lane code
(-O3) compiles beside the rest (-O1 for the dual step) in a second compiler.  :meth:`Kernels.prepare`
asks for a family; a Function asked for outside one is compiled with its record flag's family.
With ``Compile.AUTO`` a family is compiled where the cache holds its library, else interpreted:
as a whole.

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
from workbench.codegen.compile import Compiled, FastCall, cached_jit_many, jit_many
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
class StepCallKey:
    """The symbolic step called through :class:`FastCall` (a row's steps one at a time)."""

    record_virtual: bool


@dataclass(frozen=True)
class RowCallKey:
    """The row as run, called through :class:`FastCall` (one, shared by every :class:`RowLoop`:
    a call's buffers hold the row's work arrays, tens of MB at M = 10 000)."""

    record_virtual: bool


@dataclass(frozen=True)
class RowKey:
    """``output_every`` steps, symbolic (``compiled`` False) or compiled if the options say so."""

    record_virtual: bool
    compiled: bool = True


@dataclass(frozen=True)
class WholeChunkKey:
    """The symbolic chunk of :attr:`Kernels.rows_per_chunk` rows (compiled as a whole with JIT)."""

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


@dataclass(frozen=True)
class Family:
    """Functions a run calls, compiled as one library: for each flag of ``records`` the step, the
    row and the whole chunk (with ``record_virtual`` that flag), and with ``lanes`` the lane
    kernel.  ``Family()`` is a window's (``workbench simulate``); a feasibility point's is
    ``Family((False, True), lanes=True)``: its probes record B and ν and run in batches."""

    records: tuple[bool, ...] = (False,)
    lanes: bool = False


class RowLoop:
    """A chunk of R rows as a Python loop over one (compiled) row Function, with the outputs of a
    mapaccum chunk (for unrolled systems)."""

    def __init__(self, row: FastCall, R: int, E: int):
        self.row, self.R, self.E = row, R, E

    def __call__(self, state, ts, p, bounds, holds: Callable[[np.ndarray], bool] | None = None):
        """The R rows -- or, with ``holds`` (:meth:`Auxiliary.tracker
        <workbench.simulation.engine.Auxiliary.tracker>`, given each row's end state), the rows up
        to the first after the first over which it says no, or up to where its ``another_row()``
        says no."""
        ts = np.asarray(ts).reshape(-1)
        outs = []
        s = state
        for r in range(self.R):
            o = self.row(s, ts[r * self.E : (r + 1) * self.E], p, bounds)
            s = o[0].ravel()
            if holds is not None and not holds(s) and r > 0:  # the first row: from fresh values
                break
            outs.append(o)
            if holds is not None and not holds.another_row():
                break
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

    @property
    def _whole_chunks(self) -> bool:
        """Whether a chunk of :attr:`rows_per_chunk` rows is compiled as a whole (its loop in C):
        not for auxiliaries (their chunks are cut where the values go stale) nor interpreted runs."""
        return self.auxiliary is None and self.options.compile is not Compile.NONE

    def prepare(self, family: Family = Family()) -> None:
        """Build the ``family``'s Functions not built yet -- with JIT compiled as one library, with
        ``AUTO`` loaded where the cache holds that library (else all interpreted)."""
        R = self.rows_per_chunk
        wanted: dict[object, ca.Function] = {}
        for r in family.records:
            wanted[StepKey(r, True)] = self.symbolic_step(r)
            wanted[RowKey(r)] = self.symbolic_row(r)
            if self._whole_chunks and not self.unrolled:
                wanted[ChunkKey(R, r)] = self._get(WholeChunkKey(r), lambda r=r: self._chunk_graph(R, r))
        wanted = {key: fn for key, fn in wanted.items() if key not in self._built}
        lane = self._lane_source() if family.lanes and LanesKey() not in self._built else None
        if family.lanes:
            self._built.setdefault(LanesKey(), None)
        if not wanted and lane is None:
            return
        records = sorted({key.record_virtual for key in wanted})  # the library's name: step+step_record+lanes_dual
        name = "+".join([step_signature(r).name for r in records] + ([lane.unit.name] if lane is not None else []))
        compiled = self._compile(tuple(wanted.values()), lane, name)
        for key, fn in zip(wanted, compiled.functions):
            self._built[key] = FastCall(fn) if isinstance(key, ChunkKey) else fn
        if lane is not None and compiled.library is not None:
            self._built[LanesKey()] = lanes.LaneKernel(str(compiled.library), self._lane_layout)

    def _compile(self, fns: tuple[ca.Function, ...], lane: lanes.LaneSource | None, name: str) -> Compiled:
        """``fns`` (and the lane kernel's C) as the options say: as they are (interpreted, and
        unrolled systems, whose builders compile their own kernels), from the cache (``AUTO``: all
        or none), or compiled as one library (``JIT``, the strategy's optimisation)."""
        if self.options.compile is Compile.NONE or self.unrolled:
            return Compiled(fns, None)
        level = self.strategy.optimisation
        called = self.builder.system.units  # the externals the system's Functions call, linked in
        if self.options.compile is Compile.AUTO:  # compiled where the cache holds it (jit_policy.resolve)
            return cached_jit_many(fns, optimisation=level, units=called, name=name) or Compiled(fns, None)
        extra, units = (lane.functions, (lane.unit,)) if lane is not None else ((), ())
        out = jit_many(fns + extra, optimisation=level, units=units + called, name=name)
        return Compiled(out.functions[: len(fns)], out.library)

    def _member(self, key, record_virtual: bool):
        """A compiled step, row or whole chunk: built with its record flag's family."""
        if key not in self._built:
            self.prepare(Family((record_virtual,)))
        return self._built[key]

    def _symbols(self, *cols: int):
        b = cols[0] if cols else 1
        B = self.builder
        return ca.MX.sym("state", self.state_size, b), ca.MX.sym("p", B.n_p), ca.MX.sym("bounds", B.n_bounds, b)

    # ------------------------------------------------------------------ one member
    def symbolic_step(self, record_virtual: bool = False) -> ca.Function | None:
        """The step Function as built (None on the reference path)."""
        return self._get(StepKey(record_virtual, False), lambda: self.strategy.step(self.builder, record_virtual))

    def step_call(self, record_virtual: bool = False) -> FastCall:
        """:meth:`symbolic_step` through the buffer API (numpy in and out, a few µs a call)."""
        return self._get(StepCallKey(record_virtual), lambda: FastCall(self.symbolic_step(record_virtual)))

    def step(self, record_virtual: bool = False) -> ca.Function:
        """The step Function, compiled if the options say so."""
        return self._member(StepKey(record_virtual, True), record_virtual)

    def symbolic_row(self, record_virtual: bool) -> ca.Function:
        """The row Function as built (one object: the chunks and the compiled row share it)."""
        return self._get(RowKey(record_virtual, False), lambda: self._row_graph(record_virtual))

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
        # B and ν dense: as the buffer calls read them (FastCall), without a sparsity table in the C
        res = {"state_end": o["state_next"], "u_first": o["u"], "logs": o["log"],
               **{name: ca.densify(o[name]) for name in RECORDED if record_virtual}}
        return ca.Function(row.name, [state, ts, p, bounds], row.outputs(res))

    def row(self, record_virtual: bool) -> ca.Function:
        """``(state, ts[1×E], p, bounds) -> (state_end, u_first, logs[N_LOG×E](, B, ν))``."""
        if self.unrolled:
            return self.symbolic_row(record_virtual)
        return self._member(RowKey(record_virtual), record_virtual)

    def chunk(self, R: int, record_virtual: bool):
        """R rows in one call.  A full chunk (:attr:`rows_per_chunk` rows) is compiled as a whole
        with JIT -- the loop then runs in C; a shorter remainder maps the compiled row."""
        return self._get(ChunkKey(R, record_virtual), lambda: self._build_chunk(R, record_virtual))

    def _build_chunk(self, R: int, record_virtual: bool):
        E = self.options.output_every
        if self.unrolled:
            return RowLoop(self._get(RowCallKey(record_virtual), lambda: FastCall(self.row(record_virtual))), R, E)
        if R == self.rows_per_chunk and self._whole_chunks:
            return self._member(ChunkKey(R, record_virtual), record_virtual)
        return FastCall(self._chunk_graph(R, record_virtual))

    def _chunk_graph(self, R: int, record_virtual: bool) -> ca.Function:
        """R rows as a ``mapaccum``: of the symbolic row for a whole chunk (compiled with it, as
        one), else of the row as it runs (a shorter remainder maps the compiled row)."""
        E = self.options.output_every
        whole = R == self.rows_per_chunk and self._whole_chunks
        row = self.symbolic_row(record_virtual) if whole else self.row(record_virtual)
        acc = row.mapaccum("rows", R, [0], [0])
        state, p, bounds = self._symbols()
        ts = ca.MX.sym("ts", 1, E * R)
        outs = acc(state, ts, ca.repmat(p, 1, R), ca.repmat(bounds, 1, R))
        return ca.Function(f"chunk{R}" + ("_record" if record_virtual else ""), [state, ts, p, bounds], list(outs))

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
        if LanesKey() not in self._built:
            self.prepare(Family((), lanes=True))
        return self._built[LanesKey()]

    @property
    def _lane_layout(self) -> lanes.LaneLayout:
        B = self.builder
        return lanes.LaneLayout(ns=self.state_size, nz=B.nz, N=B.N, k=B.k_virtual, n_p=B.n_p, n_b=B.n_bounds,
                                n_log=N_LOG, E=self.options.output_every)

    def _lane_source(self) -> lanes.LaneSource | None:
        B = self.builder
        if self.options.compile is not Compile.JIT or B.sym is not ca.SX or self.auxiliary is not None \
                or self.strategy.reference or self.unrolled or B.N > SX_BODY_MAX:
            return None
        try:
            return self.strategy.lane_source(B, self.symbolic_step(False), self._lane_layout)
        except lanes.Unsupported:
            return None


__all__ = ["BatchKey", "ChunkKey", "Family", "Kernels", "LanesKey", "RowCallKey", "RowKey", "RowLoop", "StepCallKey",
           "StepKey", "WholeChunkKey"]
