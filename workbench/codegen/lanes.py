"""Lane-vectorised batch kernels: many independent closed loops of one step, W per instruction.

:meth:`Engine.run_batch <workbench.simulation.engine.Engine.run_batch>` runs members that differ
only in their numbers (the feasibility scan's bounds U).  With JIT, this module compiles the
batch's chunk as one C kernel in which every scalar operation of the step acts on a vector of W
members (GCC/Clang vector extensions: W = 8 doubles with AVX-512, 4 with AVX2, 2 otherwise).

Each lane does *the same IEEE operations* as the scalar step -- +, −, ×, ÷ and √ are correctly
rounded in vector form as in scalar form, no FMA contraction, libm functions (sin, exp, pow, ...)
are called per lane, and fmin/fmax follow glibc's C99 semantics -- so a member's trajectory is
the scalar step's, bit for bit (tested in ``tests/engine``).

What is vectorised is generated from the SX Functions' own algorithm (``instruction_id``,
``instruction_input``, ...), not from text:

* a step that is one SX Function (``pinv`` (145), no allocation): the whole step;
* the ``dual`` strategy (146): the SX Function before the allocation (the closest approach of
  :mod:`~workbench.simulation.separation`, reset, controller (139)-(142), (145) and the box test), stage A of the dual solver (UNROLLED: an SX Function) and
  the SX Function after the allocation (RK4 and the step's log) are vectorised.  Stage A runs
  when a lane's (145) is not kept; the full solver (LOOPED, CasADi's own generated C) runs per
  lane, only where stage A did not meet (146) -- the branches the step's ``Function.conditional``
  takes, lane by lane.

Without a C compiler (or for a step with an operation not listed here) ``Engine._lane_kernel``
returns None and the batch runs as a ``map`` of the compiled row.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.codegen.compile import CompilerUnavailable, build_library, cpu_flags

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

_PRELUDE = r"""
#include <math.h>
#include <string.h>
typedef double wb_v __attribute__((vector_size(8 * WB_W)));
typedef long long wb_m __attribute__((vector_size(8 * WB_W)));
static inline wb_v wb_splat(double x) { wb_v r; for (int i = 0; i < WB_W; ++i) r[i] = x; return r; }
static inline wb_v wb_b(wb_m m) { return __builtin_convertvector(-m, wb_v); }  /* -1/0 -> 1.0/0.0 */
static inline wb_v wb_sel(wb_m m, wb_v a, wb_v b) { return (wb_v)((m & (wb_m)a) | (~m & (wb_m)b)); }
static inline wb_v wb_sqrt(wb_v a) { wb_v r; for (int i = 0; i < WB_W; ++i) r[i] = __builtin_sqrt(a[i]); return r; }
static inline wb_v wb_fabs(wb_v a) { wb_v r; for (int i = 0; i < WB_W; ++i) r[i] = __builtin_fabs(a[i]); return r; }
/* glibc's fmax/fmin: x when x >= y (x <= y) or y is NaN, else y (the scalar code's are
   compile.INLINE_MINMAX, the same rule) */
static inline wb_v wb_fmax(wb_v a, wb_v b) { return wb_sel((a >= b) | (b != b), a, b); }
static inline wb_v wb_fmin(wb_v a, wb_v b) { return wb_sel((a <= b) | (b != b), a, b); }
static inline double wb_sign1(double x) { return x < 0 ? -1 : x > 0 ? 1 : x; }
#define WB_LANE1(f, a) ({ wb_v r_; for (int i_ = 0; i_ < WB_W; ++i_) r_[i_] = f((a)[i_]); r_; })
#define WB_LANE2(f, a, b) ({ wb_v r_; for (int i_ = 0; i_ < WB_W; ++i_) r_[i_] = f((a)[i_], (b)[i_]); r_; })
"""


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


_DRIVER_COMMON = r"""
/* member l of group g (padding lanes repeat the last member) */
static inline void wb_gather(wb_v* dst, const double* src, int n, int b, int g) {
  for (int i = 0; i < n; ++i) for (int l = 0; l < WB_W; ++l) dst[i][l] = src[(g + l < b ? g + l : b - 1) * n + i];
}
/* one step's outputs: the log of every step, u at a row's first step */
static inline void wb_put_step(const wb_v* lv, const wb_v* uv, int r, int e, int b, int g, double* logs, double* u_rows) {
  for (int l = 0; l < WB_W && g + l < b; ++l) {
    double* lg = logs + (((size_t)r * b + g + l) * E + e) * NLOG;
    for (int i = 0; i < NLOG; ++i) lg[i] = lv[i][l];
    if (e == 0) for (int i = 0; i < NN; ++i) u_rows[((size_t)r * b + g + l) * NN + i] = uv[i][l];
  }
}
static inline void wb_put_row(const wb_v* st, int r, int b, int g, double* S_rows) {
  for (int l = 0; l < WB_W && g + l < b; ++l)
    for (int i = 0; i < NS; ++i) S_rows[((size_t)r * b + g + l) * NS + i] = st[i][l];
}
"""


_DRIVER_SX = r"""
/* the whole step is one vectorised Function: (state, t, p, bounds) -> (state+, u, log) */
int wb_chunk(int b, int R, const double* S0, const double* ts, const double* p, const double* bnd,
             double* S_rows, double* u_rows, double* logs) {
  for (int g = 0; g < b; g += WB_W) {
    wb_v st[NS], st1[NS], tv, pv[NP > 0 ? NP : 1], bv[NB], uv[NN], lv[NLOG];
    wb_gather(st, S0, NS, b, g);
    wb_gather(bv, bnd, NB, b, g);
    for (int i = 0; i < NP; ++i) pv[i] = wb_splat(p[i]);
    const wb_v* arg[4] = {st, &tv, pv, bv};
    wb_v* res[3] = {st1, uv, lv};
    for (int r = 0; r < R; ++r) {
      for (int e = 0; e < E; ++e) {
        tv = wb_splat(ts[r * E + e]);
        wb_step(arg, res);
        memcpy(st, st1, sizeof st);
        wb_put_step(lv, uv, r, e, b, g, logs, u_rows);
      }
      wb_put_row(st, r, b, g, S_rows);
    }
  }
  return 0;
}
"""

_DRIVER_DUAL = r"""
/* pre (vectorised; it also gives the closest approach at the step's starting state, which post
   appends to the log) -> stage A of the dual, UNROLLED (vectorised) when a lane's (145) is not kept
   -> the full solver per lane where stage A did not meet (146) -> post (vectorised).  A lane
   takes branch 0 of the step's Function.conditional exactly where the step does: where
   (long long) c == 0, the conversion of CasADi's generated Switch (casadi_to_int). */
int wb_chunk(int b, int R, const double* S0, const double* ts, const double* p, const double* bnd,
             double* S_rows, double* u_rows, double* logs) {
  /* the full solver's work space on this call's stack: concurrent calls (threads) share nothing */
  casadi_real wb_w[FULL_W > 0 ? FULL_W : 1];
  casadi_int wb_iw[FULL_IW > 0 ? FULL_IW : 1];
  const casadi_real* wb_arg[FULL_ARG > 0 ? FULL_ARG : 1];
  casadi_real* wb_res[FULL_RES > 0 ? FULL_RES : 1];
  double sB[NK * NN], snu[NK], su1[NN], slo[NN], shi[NN], sw1[NWARM], su[NN], sit, swn[NWARM], sok;
  for (int g = 0; g < b; g += WB_W) {
    wb_v st[NS], tv, pv[NP > 0 ? NP : 1], bv[NB];
    wb_v zr[NZ], Bv[NK * NN], nuv[NK], upv[NN], lov[NN], hiv[NN], ins;
    wb_v uA[NN], wA[NWARM], itA, okA;
    wb_v uv[NN], itv, zn[NZ], lv[NLOG], sepv[NSEP];
    wb_gather(st, S0, NS, b, g);
    wb_gather(bv, bnd, NB, b, g);
    for (int i = 0; i < NP; ++i) pv[i] = wb_splat(p[i]);
    const wb_v* pre_arg[4] = {st, &tv, pv, bv};
    wb_v* pre_res[8] = {zr, Bv, nuv, upv, lov, hiv, &ins, sepv};  /* sepv: the closest approach at st */
    const wb_v* a_arg[6] = {Bv, nuv, upv, lov, hiv, st + NZ};
    wb_v* a_res[4] = {uA, wA, &itA, &okA};
    const wb_v* post_arg[11] = {zr, uv, &tv, pv, Bv, nuv, lov, hiv, &itv, &ins, sepv};
    wb_v* post_res[2] = {zn, lv};
    for (int r = 0; r < R; ++r) {
      for (int e = 0; e < E; ++e) {
        tv = wb_splat(ts[r * E + e]);
        wb_pre(pre_arg, pre_res);
        memcpy(uv, upv, sizeof uv);
        itv = wb_splat(0.0);
        int any = 0;
        for (int l = 0; l < WB_W; ++l) any |= (long long) ins[l] == 0;
        if (any) {
          wb_short(a_arg, a_res);
          for (int l = 0; l < WB_W; ++l) {
            if ((long long) ins[l] != 0) continue;  /* (145) kept: u, the warm start, 0 iterations */
            if ((long long) okA[l] != 0) {  /* stage A met (146) */
              for (int i = 0; i < NN; ++i) uv[i][l] = uA[i][l];
              for (int i = 0; i < NWARM; ++i) st[NZ + i][l] = wA[i][l];
              itv[l] = itA[l];
              continue;
            }
            for (int i = 0; i < NK * NN; ++i) sB[i] = Bv[i][l];
            for (int i = 0; i < NK; ++i) snu[i] = nuv[i][l];
            for (int i = 0; i < NN; ++i) { su1[i] = uA[i][l]; slo[i] = lov[i][l]; shi[i] = hiv[i][l]; }
            for (int i = 0; i < NWARM; ++i) sw1[i] = wA[i][l];
            wb_arg[0] = sB; wb_arg[1] = snu; wb_arg[2] = su1; wb_arg[3] = slo; wb_arg[4] = shi; wb_arg[5] = sw1;
            wb_res[0] = su; wb_res[1] = swn; wb_res[2] = &sit; wb_res[3] = &sok;
            FULL(wb_arg, wb_res, wb_iw, wb_w, 0);
            for (int i = 0; i < NN; ++i) uv[i][l] = su[i];
            for (int i = 0; i < NWARM; ++i) st[NZ + i][l] = swn[i];
            itv[l] = itA[l] + sit;
          }
        }
        wb_post(post_arg, post_res);
        for (int i = 0; i < NZ; ++i) st[i] = zn[i];
        wb_put_step(lv, uv, r, e, b, g, logs, u_rows);
      }
      wb_put_row(st, r, b, g, S_rows);
    }
  }
  return 0;
}
"""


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


def sx_step_kernel(step: ca.Function, layout: LaneLayout) -> LaneKernel:
    """The batch kernel of a step that is one SX Function."""
    width = lane_width()
    code = _defines(layout, width) + _PRELUDE + vector_c(step, "wb_step") + _DRIVER_COMMON + _DRIVER_SX
    return LaneKernel(str(build_library(code, "lanes_step", LANE_FLAGS)), layout)


def dual_step_kernel(pre: ca.Function, short: ca.Function, full: ca.Function, post: ca.Function,
                     layout: LaneLayout) -> LaneKernel:
    """The batch kernel of the dual strategy: ``pre``, stage A (``short``, an SX Function) and
    ``post`` vectorised; the full solver ``full`` (``(B, ν, u, lo, hi, warm) -> (u, warm,
    iterations, converged)``) per lane, in CasADi's generated C."""
    import tempfile

    width = lane_width()
    cg = ca.CodeGenerator("wb_full.c", {"with_header": False})
    cg.add(full)
    with tempfile.TemporaryDirectory(prefix="workbench-lanes-") as tmp:
        cg.generate(tmp + os.sep)
        with open(os.path.join(tmp, "wb_full.c")) as fh:
            full_code = fh.read()
    extra = {"FULL": full.name(), "FULL_W": full.sz_w(), "FULL_IW": full.sz_iw(), "FULL_ARG": full.sz_arg(),
             "FULL_RES": full.sz_res(), "NSEP": pre.numel_out(pre.n_out() - 1)}
    code = (full_code + "\n" + _defines(layout, width, extra) + _PRELUDE + vector_c(_dense(pre), "wb_pre") + "\n"
            + vector_c(_dense(short), "wb_short") + "\n" + vector_c(post, "wb_post") + _DRIVER_COMMON + _DRIVER_DUAL)
    return LaneKernel(str(build_library(code, "lanes_dual", LANE_FLAGS)), layout)


__all__ = ["LaneKernel", "LaneLayout", "Unsupported", "dual_step_kernel", "lane_width", "sx_step_kernel",
           "vector_c", "CompilerUnavailable"]
