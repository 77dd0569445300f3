"""The step's Functions, their arguments and results declared once, by name.

The engine builds and calls these Functions (:mod:`workbench.simulation.step`,
:mod:`workbench.simulation.kernels`) and the lane kernels' C driver (:mod:`.lanes`) passes them
their argument and result arrays, both in the order this table gives; neither repeats a position.

- :data:`STEP` -- one closed-loop step ``(state, t, p, bounds) -> (state⁺, u, log)``; with
  ``record_virtual`` also B (column-major, vec) and ν: :data:`STEP_RECORDED`;
- :data:`ROW` -- ``output_every`` steps (the engine's row, mapaccum-ed into chunks);
- the ``dual`` strategy's split SX step: :data:`PRE` (reset, controller, (145), the box test and the
  closest approach), the allocator :data:`ALLOCATOR` (:func:`workbench.allocation.dual.step_allocators`'
  one signature, stage A and the full solver alike), then :data:`POST` (the integrator and the log).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Signature:
    """A Function's argument and result names, in order."""

    name: str
    args: tuple[str, ...]
    results: tuple[str, ...]

    def arg(self, name: str) -> int:
        """The position of argument ``name``."""
        return self.args.index(name)

    def result(self, name: str) -> int:
        """The position of result ``name``."""
        return self.results.index(name)

    def inputs(self, values: dict) -> list:
        """``values`` (by argument name, every one given) in argument order."""
        return _ordered(self, "argument", self.args, values)

    def outputs(self, values: dict) -> list:
        """``values`` (by result name, every one given) in result order."""
        return _ordered(self, "result", self.results, values)

    def named(self, results) -> dict:
        """A call's results (in order) by name."""
        results = list(results)
        if len(results) != len(self.results):
            raise ValueError(f"{self.name} gave {len(results)} results, its signature has {len(self.results)}")
        return dict(zip(self.results, results))

    def call(self, fn, **args) -> dict:
        """``fn`` called with ``args`` by name; its results by name."""
        return self.named(fn(*self.inputs(args)))


def _ordered(sig: Signature, what: str, names: tuple[str, ...], values: dict) -> list:
    if set(values) != set(names):
        raise TypeError(f"{sig.name}: {what}s {sorted(values)}, the signature has {list(names)}")
    return [values[n] for n in names]


#: the results ``record_virtual`` adds to a step, a row and a chunk: B (vec) and ν
RECORDED = ("B", "nu")
#: one step of the closed loop
STEP = Signature("step", ("state", "t", "p", "bounds"), ("state_next", "u", "log"))
#: one step that also gives B (vec) and ν (``record_virtual``)
STEP_RECORDED = Signature("step_record", STEP.args, STEP.results + RECORDED)
#: ``output_every`` steps: the state after them, u of the first, the log of each (ts: their times)
ROW = Signature("row", ("state", "ts", "p", "bounds"), ("state_end", "u_first", "logs"))
#: a row that also gives B and ν of each step
ROW_RECORDED = Signature("row_record", ROW.args, ROW.results + RECORDED)
#: the dual step before the allocation: at plant state z, the reset state, B, ν, (145), the box at
#: t, whether (145) is kept, and the closest approach at z
PRE = Signature("pre", ("z", "t", "p", "bounds"),
                ("z_reset", "B", "nu", "u_pinv", "lower", "upper", "kept", "separation"))
#: the dual solver inside the step (stage A, the full solver, keep): one signature
ALLOCATOR = Signature("allocator", ("B", "nu", "u", "lower", "upper", "warm"),
                      ("u", "warm", "iterations", "converged"))
#: the dual step after the allocation: the integrator from the reset state, and the step's log
POST = Signature("post", ("z", "u", "t", "p", "B", "nu", "lower", "upper", "iterations", "kept", "separation"),
                 ("z_next", "log"))


def step_signature(record_virtual: bool) -> Signature:
    """:data:`STEP_RECORDED` or :data:`STEP`."""
    return STEP_RECORDED if record_virtual else STEP


def row_signature(record_virtual: bool) -> Signature:
    """:data:`ROW_RECORDED` or :data:`ROW` (a chunk of rows, mapped or not, gives the same results,
    each row's side by side)."""
    return ROW_RECORDED if record_virtual else ROW


__all__ = ["ALLOCATOR", "POST", "PRE", "RECORDED", "ROW", "ROW_RECORDED", "STEP", "STEP_RECORDED", "Signature",
           "row_signature", "step_signature"]
