"""Lane-vectorised batch kernels: many independent closed loops of one step, W per instruction.

:meth:`Engine.run_batch <workbench.simulation.engine.Engine.run_batch>` (:mod:`workbench.simulation.batch`)
runs members that differ only in their numbers (the feasibility scan's bounds U).  With JIT, this
module compiles the batch's chunk as one C kernel in which every scalar operation of the step acts on a vector of W
members (GCC/Clang vector extensions: W = 8 doubles with AVX-512, 4 with AVX2, 2 otherwise).

Each lane does *the same IEEE operations* as the scalar step -- +, −, ×, ÷ and √ are correctly
rounded in vector form as in scalar form, no FMA contraction, libm functions (sin, exp, pow, ...)
are called per lane, and fmin/fmax follow glibc's C99 semantics -- so a member's trajectory is
the scalar step's, bit for bit (tested in ``tests/core/test_lanes.py``).

The fixed C -- the lane types and operations, the drivers that loop over a chunk's groups, rows
and steps -- is in ``templates/*.c`` (:func:`~workbench.codegen.compile.template`); what is
vectorised is generated from the SX Functions' own algorithm (``instruction_id``,
``instruction_input``, ...), not from text:

* a step that is one SX Function (``pinv`` (145), no allocation): the whole step;
* the ``dual`` strategy (146): the SX Function before the allocation (the closest approach of
  :mod:`~workbench.simulation.separation`, reset, controller (139)-(142), (145) and the box test), stage A of the dual solver (UNROLLED: an SX Function) and
  the SX Function after the allocation (RK4 and the step's log) are vectorised.  Stage A runs
  when a lane's (145) is not kept; the full solver (LOOPED, CasADi's own generated C) runs per
  lane, only where stage A did not meet (146) -- the branches the step's ``Function.conditional``
  takes, lane by lane.

Without a C compiler (or for a step with an operation not listed here)
:meth:`Kernels.lanes <workbench.simulation.kernels.Kernels.lanes>` gives None and the batch runs as a
``map`` of the compiled row.
"""

from __future__ import annotations

import ctypes
import string
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.codegen.compile import CompilerUnavailable, Unit, cpu_flags, template
from workbench.codegen.signatures import ALLOCATOR, POST, PRE, STEP, Signature

#: extra flags of the lane kernels: no errno from sqrt, so that it vectorises (no change of values)
LANE_FLAGS = ("-fno-math-errno",)

_BINARY = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
_COMPARE = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}
#: libm functions called lane by lane (the scalar step calls the same ones)
_LIBM1 = {ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan", ca.OP_ASIN: "asin", ca.OP_ACOS: "acos",
          ca.OP_ATAN: "atan", ca.OP_EXP: "exp", ca.OP_LOG: "log", ca.OP_SINH: "sinh", ca.OP_COSH: "cosh",
          ca.OP_TANH: "tanh", ca.OP_ASINH: "asinh", ca.OP_ACOSH: "acosh", ca.OP_ATANH: "atanh",
          ca.OP_ERF: "erf", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil", ca.OP_LOG1P: "log1p",
          ca.OP_EXPM1: "expm1"}
_LIBM2 = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_FMOD: "fmod", ca.OP_ATAN2: "atan2",
          ca.OP_COPYSIGN: "copysign", ca.OP_HYPOT: "hypot"}

#: the C expression of each elementwise operation on its operands {0}, {1}
_TEMPLATES = {
    **{op: "{0} " + sym + " {1}" for op, sym in _BINARY.items()},
    **{op: "wb_b({0} " + sym + " {1})" for op, sym in _COMPARE.items()},
    ca.OP_NEG: "-{0}", ca.OP_SQ: "{0} * {0}", ca.OP_TWICE: "2.0 * {0}", ca.OP_INV: "1.0 / {0}", ca.OP_ASSIGN: "{0}",
    ca.OP_SQRT: "wb_sqrt({0})", ca.OP_FABS: "wb_fabs({0})", ca.OP_FMAX: "wb_fmax({0}, {1})",
    ca.OP_FMIN: "wb_fmin({0}, {1})", ca.OP_NOT: "wb_b({0} == 0)", ca.OP_AND: "wb_b(({0} != 0) & ({1} != 0))",
    ca.OP_OR: "wb_b(({0} != 0) | ({1} != 0))", ca.OP_IF_ELSE_ZERO: "wb_sel({0} != 0, {1}, wb_splat(0.0))",
    ca.OP_SIGN: "WB_LANE1(wb_sign1, {0})",
    **{op: "WB_LANE1(" + f + ", {0})" for op, f in _LIBM1.items()},
    **{op: "WB_LANE2(" + f + ", {0}, {1})" for op, f in _LIBM2.items()},
}

#: the lane types and operations every kernel starts with (``wb_v``: W doubles; ``wb_b``, ``wb_sel``,
#: glibc's fmin/fmax per lane, libm per lane), after the kernel's sizes (``#define WB_W`` ...)
_PRELUDE = template("prelude.c")


class Unsupported(ValueError):
    """The Function has an operation (or sparsity) the lane code generator does not cover."""


def _const(x: float) -> str:
    if np.isnan(x):
        return "NAN"
    if np.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return float(x).hex()


def vector_c(fn: ca.Function, name: str) -> str:
    """C source of ``static void name(const wb_v** arg, wb_v** res)``: the SX Function ``fn`` on W
    lanes at once (inputs and outputs dense, one ``wb_v`` per nonzero)."""
    if not fn.is_a("SXFunction"):
        raise Unsupported(f"{fn.name()} is not an SX Function")
    for i in range(fn.n_in()):
        if fn.nnz_in(i) != fn.numel_in(i):
            raise Unsupported(f"input {fn.name_in(i)} of {fn.name()} is sparse")
    for i in range(fn.n_out()):
        if fn.nnz_out(i) != fn.numel_out(i):
            raise Unsupported(f"output {fn.name_out(i)} of {fn.name()} is sparse")
    lines = [f"static void {name}(const wb_v** arg, wb_v** res) {{"]
    n_w = fn.sz_w()
    if n_w:
        lines.append("  wb_v " + ", ".join(f"w{i}" for i in range(n_w)) + ";")
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        ins, outs = fn.instruction_input(k), fn.instruction_output(k)
        a = [f"w{i}" for i in ins]
        o = f"w{outs[0]}" if outs else None
        if op == ca.OP_INPUT:
            rhs = f"arg[{ins[0]}][{ins[1]}]"
        elif op == ca.OP_OUTPUT:
            lines.append(f"  res[{outs[0]}][{outs[1]}] = {a[0]};")
            continue
        elif op == ca.OP_CONST:
            rhs = f"wb_splat({_const(fn.instruction_constant(k))})"
        elif op in _TEMPLATES:
            rhs = _TEMPLATES[op].format(*a)
        else:
            raise Unsupported(f"operation {op} of {fn.name()}")
        lines.append(f"  {o} = {rhs};")
    lines.append("}")
    return "\n".join(lines)


def lane_width() -> int:
    """Doubles per vector register of the JIT target (``WORKBENCH_JIT_MARCH``; with the default
    ``native``, what this machine has: 8 with AVX-512, 4 with AVX2, else 2)."""
    flags = cpu_flags()
    return 8 if "avx512f" in flags else 4 if "avx2" in flags else 2


@dataclass(frozen=True)
class LaneLayout:
    """Sizes of a step's batch kernel (what the driver's loops need)."""

    ns: int  # engine state (plant state, then the dual's warm start)
    nz: int
    N: int
    k: int
    n_p: int
    n_b: int  # bounds vector (4N + 1)
    n_log: int
    E: int  # steps per row


#: gathering a group of W members into lanes, and writing a step's log and a row's state back
_DRIVER_COMMON = template("driver_common.c")

#: ``wb_chunk`` of a step that is one vectorised SX Function (``wb_step``); its ``$step_arg`` and
#: ``$step_res`` arrays are written by :func:`_driver` from :data:`~.signatures.STEP`
_DRIVER_SX = template("driver_sx.c")

#: ``wb_chunk`` of the dual strategy: ``wb_pre``, stage A ``wb_short`` and ``wb_post`` vectorised,
#: the full solver ``FULL`` (CasADi's generated C) per lane where stage A did not meet (146); its
#: ``$pre_arg`` ... ``$full_res`` are written from :data:`~.signatures.PRE`, ``ALLOCATOR`` and ``POST``
_DRIVER_DUAL = template("driver_dual.c")

#: the driver's C variable of each argument and result of the step's Functions, by the names of
#: :mod:`.signatures` (``wb_v`` lanes: a vector ``x``, or ``&x`` for a scalar; the full solver's
#: per-lane doubles ``s...``).  The arrays are written in the table's order, so the driver never
#: repeats a position.
_LANE_VARIABLES = {
    "step_arg": (STEP.args, {"state": "st", "t": "&tv", "p": "pv", "bounds": "bv"}),
    "step_res": (STEP.results, {"state_next": "st1", "u": "uv", "log": "lv"}),
    "pre_arg": (PRE.args, {"z": "st", "t": "&tv", "p": "pv", "bounds": "bv"}),
    "pre_res": (PRE.results, {"z_reset": "zr", "B": "Bv", "nu": "nuv", "u_pinv": "upv", "lower": "lov",
                              "upper": "hiv", "kept": "&ins", "separation": "sepv"}),
    "a_arg": (ALLOCATOR.args, {"B": "Bv", "nu": "nuv", "u": "upv", "lower": "lov", "upper": "hiv", "warm": "st + NZ"}),
    "a_res": (ALLOCATOR.results, {"u": "uA", "warm": "wA", "iterations": "&itA", "converged": "&okA"}),
    "post_arg": (POST.args, {"z": "zr", "u": "uv", "t": "&tv", "p": "pv", "B": "Bv", "nu": "nuv", "lower": "lov",
                             "upper": "hiv", "iterations": "&itv", "kept": "&ins", "separation": "sepv"}),
    "post_res": (POST.results, {"z_next": "zn", "log": "lv"}),
    "full_arg": (ALLOCATOR.args, {"B": "sB", "nu": "snu", "u": "su1", "lower": "slo", "upper": "shi", "warm": "sw1"}),
    "full_res": (ALLOCATOR.results, {"u": "su", "warm": "swn", "iterations": "&sit", "converged": "&sok"}),
}
#: the full solver's arrays are filled in place (CasADi's ``casadi_real*`` work arrays)
_FULL_ARRAYS = {"full_arg": "wb_arg", "full_res": "wb_res"}


#: the C names of the other arrays (the slot's own name where not listed)
_C_ARRAYS = {"step_arg": "arg", "step_res": "res"}


def _c_array(slot: str) -> str:
    """The C of one argument or result array of the driver, from :data:`_LANE_VARIABLES`."""
    names, variables = _LANE_VARIABLES[slot]
    values = [variables[n] for n in names]
    if slot in _FULL_ARRAYS:
        return " ".join(f"{_FULL_ARRAYS[slot]}[{i}] = {v};" for i, v in enumerate(values))
    ctype = "const wb_v*" if slot.endswith("_arg") else "wb_v*"
    return f"{ctype} {_C_ARRAYS.get(slot, slot)}[{len(values)}] = {{{', '.join(values)}}};"


def _driver(text: str) -> str:
    """A driver template with its argument and result arrays written in."""
    return string.Template(text).substitute({slot: _c_array(slot) for slot in _LANE_VARIABLES})


def _check(fn: ca.Function, sig: Signature) -> None:
    """``fn`` has the arguments and results of ``sig`` (in number: the driver passes them by position)."""
    if (fn.n_in(), fn.n_out()) != (len(sig.args), len(sig.results)):
        raise Unsupported(f"{fn.name()} has {fn.n_in()} inputs and {fn.n_out()} outputs, {sig.name} of "
                          f"workbench.codegen.signatures {len(sig.args)} and {len(sig.results)}")


def _dense(fn: ca.Function) -> ca.Function:
    """``fn`` with dense outputs (structural zeros as 0.0, as a dense input would receive them)."""
    ins = fn.sx_in()
    outs = fn.call(ins)
    return ca.Function(fn.name() + "_dense", ins, [ca.densify(o) for o in outs])


class LaneKernel:
    """A compiled batch chunk: ``(S[ns×b], ts[R·E], p, bounds[(4N+1)×b]) -> (S after each row
    [ns×R·b], u at each row start [N×R·b], logs [n_log×R·b·E])`` -- the layout of the engine's
    mapped chunk (member j after row r in column r·b + j)."""

    def __init__(self, library: str, layout: LaneLayout):
        self.layout = layout
        self._lib = ctypes.CDLL(library)
        self._fn = self._lib.wb_chunk
        dp = ctypes.POINTER(ctypes.c_double)
        self._fn.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, dp, dp, dp, dp, dp]
        self._fn.restype = ctypes.c_int

    def __call__(self, S, ts, p, bounds, R: int):
        L = self.layout
        S = np.ascontiguousarray(np.asarray(S, float).T)  # (b, ns)
        b = S.shape[0]
        ts = np.ascontiguousarray(ts, float).reshape(-1)
        p = np.ascontiguousarray(p, float).reshape(-1)
        bnd = np.ascontiguousarray(np.asarray(bounds, float).T)  # (b, 4N+1)
        S_rows = np.empty((R, b, L.ns))
        u_rows = np.empty((R, b, L.N))
        logs = np.empty((R, b, L.E, L.n_log))
        ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
        self._fn(b, R, ptr(S), ptr(ts), ptr(p if p.size else np.zeros(1)), ptr(bnd), ptr(S_rows), ptr(u_rows),
                 ptr(logs))
        return [S_rows.reshape(R * b, L.ns).T, u_rows.reshape(R * b, L.N).T,
                logs.transpose(3, 0, 1, 2).reshape(L.n_log, R * b * L.E)]


def _defines(layout: LaneLayout, width: int, extra: dict | None = None) -> str:
    d = {"WB_W": width, "NS": layout.ns, "NZ": layout.nz, "NN": layout.N, "NK": layout.k, "NP": layout.n_p,
         "NB": layout.n_b, "NLOG": layout.n_log, "E": layout.E, "NWARM": layout.ns - layout.nz, **(extra or {})}
    return "".join(f"#define {k} {v}\n" for k, v in d.items())


@dataclass(frozen=True)
class LaneSource:
    """A batch kernel's C, before it is compiled: the lane code (``unit``, at -O3 with
    :data:`LANE_FLAGS`: it vectorises) and the CasADi Functions it calls (``functions``: the dual's
    full solver, per lane), which the library that holds the unit must also hold (their code at
    the step's optimisation: :func:`~workbench.codegen.compile.jit_many` with ``units``)."""

    unit: Unit
    functions: tuple[ca.Function, ...] = ()


def sx_step_source(step: ca.Function, layout: LaneLayout) -> LaneSource:
    """The batch kernel of a step that is one SX Function."""
    _check(step, STEP)
    code = _defines(layout, lane_width()) + _PRELUDE + vector_c(step, "wb_step") + _DRIVER_COMMON + _driver(_DRIVER_SX)
    return LaneSource(Unit(code, LANE_FLAGS, "lanes_step"))


def dual_step_source(pre: ca.Function, short: ca.Function, full: ca.Function, post: ca.Function,
                     layout: LaneLayout) -> LaneSource:
    """The batch kernel of the dual strategy: ``pre``, stage A (``short``, an SX Function) and
    ``post`` vectorised; the full solver ``full`` (``(B, ν, u, lo, hi, warm) -> (u, warm,
    iterations, converged)``) per lane, a Function of the library (its C is CasADi's, declared
    here by its exported name)."""
    for fn, sig in ((pre, PRE), (short, ALLOCATOR), (full, ALLOCATOR), (post, POST)):
        _check(fn, sig)
    extra = {"FULL": full.name(), "FULL_W": full.sz_w(), "FULL_IW": full.sz_iw(), "FULL_ARG": full.sz_arg(),
             "FULL_RES": full.sz_res(), "NSEP": pre.numel_out(PRE.result("separation"))}
    declare = (f"typedef double casadi_real;\ntypedef long long int casadi_int;\n"
               f"int {full.name()}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);\n")
    code = (declare + _defines(layout, lane_width(), extra) + _PRELUDE + vector_c(_dense(pre), "wb_pre") + "\n"
            + vector_c(_dense(short), "wb_short") + "\n" + vector_c(post, "wb_post") + _DRIVER_COMMON
            + _driver(_DRIVER_DUAL))
    return LaneSource(Unit(code, LANE_FLAGS, "lanes_dual"), (full,))


__all__ = ["LaneKernel", "LaneLayout", "LaneSource", "Unsupported", "dual_step_source", "lane_width",
           "sx_step_source", "vector_c", "CompilerUnavailable"]
