"""The lane-vectorised batch kernels (workbench/codegen/lanes.py) against the scalar step.

Each lane must do the same IEEE operations as the scalar step, so the reference is exact equality
(``np.array_equal``): the ops one by one on special values (±0, ±inf, NaN, subnormals), and whole
batched windows against ``run_window`` of each member through the scalar compiled row.
"""

import ctypes

import casadi as ca
import numpy as np
import pytest

from workbench.codegen import lanes
from workbench.codegen.compile import build_library, compiler
from workbench.config.scenario import load_scenario
from workbench.config.settings import Compile
from workbench.simulation.engine import BoundSchedule
from workbench.simulation.kernels import LanesKey
from workbench.systems.closed_loop import ClosedLoop

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")

SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 3.0, 1e-310, -1e-310, 1e300, np.inf, -np.inf, np.nan, 7.25, -0.75]


def _vectorised(fn: ca.Function, tmp_path, monkeypatch, W: int):
    """A C wrapper around lanes.vector_c(fn): x (n_in × lanes, lanes a multiple of W) -> out."""
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    n_in, n_out = fn.nnz_in(0), fn.nnz_out(0)
    code = (f"#define WB_W {W}\n" + lanes._PRELUDE + lanes.vector_c(fn, "wb_f") + f"""
int wb_eval(int n, const double* x, double* y) {{
  for (int g = 0; g < n; g += WB_W) {{
    wb_v a[{n_in}], r[{n_out}];
    for (int i = 0; i < {n_in}; ++i) for (int l = 0; l < WB_W; ++l) a[i][l] = x[i * n + g + l];
    const wb_v* arg[1] = {{a}};
    wb_v* res[1] = {{r}};
    wb_f(arg, res);
    for (int i = 0; i < {n_out}; ++i) for (int l = 0; l < WB_W; ++l) y[i * n + g + l] = r[i][l];
  }}
  return 0;
}}""")
    lib = ctypes.CDLL(str(build_library(code, f"lanes_test{W}", lanes.LANE_FLAGS)))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.wb_eval.argtypes = [ctypes.c_int, dp, dp]

    def run(x):
        x = np.ascontiguousarray(x, float)
        y = np.empty((n_out, x.shape[1]))
        lib.wb_eval(x.shape[1], x.ctypes.data_as(dp), y.ctypes.data_as(dp))
        return y
    return run, W


def _operations():
    """(the SX Function of every supported operation on x = (a, b), its expressions)."""
    x = ca.SX.sym("x", 2)
    a, b = x[0], x[1]
    exprs = [a + b, a - b, a * b, a / b, -a, a**2, 2 * a, 1 / a, ca.sqrt(a), ca.fabs(a), ca.fmax(a, b),
             ca.fmin(a, b), a < b, a <= b, a == b, a != b, ca.logic_not(a), ca.logic_and(a, b), ca.logic_or(a, b),
             ca.if_else(a < b, a, b), ca.if_else(a, b, 3.5), ca.sign(a), ca.sin(a), ca.cos(a), ca.exp(a), ca.log(a),
             ca.tanh(a), ca.floor(a), ca.ceil(a), ca.atan2(a, b), ca.fmod(a, b), a**b, a**3.5, ca.constpow(a, 3),
             a + 0.1, ca.copysign(a, b)]
    return ca.Function("ops", [x], [ca.vertcat(*exprs)]), exprs


def _same_bits(got, want, exprs, pairs):
    assert got.shape == want.shape
    nan = np.isnan(want)
    assert np.array_equal(np.isnan(got), nan)
    bits = lambda a: np.where(nan, 0.0, a).view(np.int64)  # noqa: E731 - the sign of a NaN is not kept
    bad = np.argwhere(bits(got) != bits(want))
    assert bad.size == 0, [(str(exprs[i]), pairs[:, j], got[i, j], want[i, j]) for i, j in bad[:5]]


@pytest.mark.parametrize("width", sorted({2, 4, lanes.lane_width()}))
def test_every_operation_is_the_scalar_one_bit_for_bit(width, tmp_path, monkeypatch):
    """Each supported operation on all pairs of special values equals CasADi's own (scalar)
    evaluation bit for bit -- including glibc's fmin/fmax on ±0 and NaN, and if_else on NaN --
    at this machine's lane width and at the narrower ones other machines get."""
    fn, exprs = _operations()
    run, W = _vectorised(fn, tmp_path, monkeypatch, width)
    pairs = np.array([(u, v) for u in SPECIAL for v in SPECIAL]).T
    n = pairs.shape[1] // W * W
    pairs = pairs[:, :n]
    want = np.column_stack([np.asarray(fn(pairs[:, j])).ravel() for j in range(n)])
    _same_bits(run(pairs), want, exprs, pairs)


def test_the_scalar_jit_is_casadi_bit_for_bit(tmp_path, monkeypatch):
    """The same operations through ``compile.jit`` (CasADi's generated C, with fmin/fmax inline,
    compile.INLINE_MINMAX, and its helpers inlined) equal CasADi's interpreted evaluation, whose
    fmin/fmax are glibc's, bit for bit on all pairs of special values."""
    from workbench.codegen.compile import jit

    from workbench.codegen.compile import INLINE_MINMAX, runtime_patched

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    fn, exprs = _operations()
    cg = ca.CodeGenerator("ops.c", {"with_header": False})
    cg.add(fn)
    assert INLINE_MINMAX in runtime_patched(cg.dump())  # this CasADi's code has the <math.h> line it follows
    pairs = np.array([(u, v) for u in SPECIAL for v in SPECIAL]).T
    want = np.column_stack([np.asarray(fn(pairs[:, j])).ravel() for j in range(pairs.shape[1])])
    compiled = jit(fn)
    assert compiled.is_a("External")
    got = np.asarray(compiled.map(pairs.shape[1])(pairs))
    _same_bits(got, want, exprs, pairs)


@pytest.mark.parametrize("shape", [(4, 120, 1), (120, 4, 1), (4, 120, 4), (7, 5, 3), (1, 9, 1)])
def test_dense_products_compiled_sum_in_casadis_order(shape, tmp_path, monkeypatch):
    """MX products, whose generated ``casadi_mtimes_dense`` loop order compile.MTIMES_DENSE
    swaps, equal CasADi's interpreted product bit for bit (entries of wide magnitudes, so that a
    different summation order would show), and the swap applies to this CasADi's code."""
    from workbench.codegen import compile as C

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    m, n, p = shape
    X, Y, Z = ca.MX.sym("X", m, n), ca.MX.sym("Y", n, p), ca.MX.sym("Z", m, p)
    fn = ca.Function("prod", [X, Y, Z], [ca.mtimes(X, Y) + Z, ca.mtimes(X, Y)])
    cg = ca.CodeGenerator("prod.c", {"with_header": False})
    cg.add(fn)
    assert C.MTIMES_DENSE[0] in cg.dump() and C.MTIMES_DENSE[1] in C.runtime_patched(cg.dump())
    rng = np.random.default_rng(7)
    args = [rng.normal(size=s) * 10.0 ** rng.integers(-8, 9, size=s) for s in ((m, n), (n, p), (m, p))]
    want = [np.asarray(o) for o in fn(*args)]
    got = [np.asarray(o) for o in C.jit(fn)(*args)]
    for g, w in zip(got, want):
        assert np.array_equal(g.view(np.int64), w.view(np.int64))

    def summed(order):  # each entry of X·Y accumulated from 0.0 in the given order of k
        return np.array([[sum((args[0][i, k] * args[1][k, j] for k in order), 0.0) for j in range(p)]
                         for i in range(m)])
    assert np.array_equal(want[1], summed(range(n)))  # the order both keep: k ascending
    if n > 2:
        assert not np.array_equal(want[1], summed(reversed(range(n))))  # and it matters for this data


def test_an_operation_outside_the_list_is_refused():
    x = ca.SX.sym("x")
    with pytest.raises(lanes.Unsupported):
        lanes.vector_c(ca.Function("f", [x], [ca.erfinv(x)]), "f")
    with pytest.raises(lanes.Unsupported):  # sparse outputs: the caller densifies
        lanes.vector_c(ca.Function("g", [x], [ca.SX(2, 1)]), "g")


def _schedules(N):
    s = [BoundSchedule.symmetric(U, N) for U in (200.0, 25.0, 19.0, 18.2, 14.0, 10.0, 30.0, 22.0)]
    s.append(BoundSchedule(-np.linspace(15, 30, N), np.full(N, 22.0)))  # per input, asymmetric
    s.append(BoundSchedule.symmetric(18.0, N, U_transient=40.0, t_switch=0.2))  # the two-stage bound
    s.append(BoundSchedule.symmetric(5.0, N))  # best effort at every step
    return s  # 11 members: not a multiple of the lane width (padding lanes)


def _same(a, b):
    assert a.status is b.status and a.k_end == b.k_end and a.first_violation == b.first_violation
    for name in ("t", "z", "u", "state_end"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    for f in ("residual", "u_inf", "active", "feasible", "iterations", "nu_norm", "kept", "min_distance", "min_pair",
              "robot_min_distance", "robot_min_pair"):
        assert np.array_equal(getattr(a.log, f), getattr(b.log, f), equal_nan=True), f
    assert np.isfinite(a.log.min_distance).all()  # the closest approach is logged (the robots' NaN: none)


@pytest.fixture(scope="module")
def engines():
    """JIT engines of thesis-3.4 (dual and pinv), compiled once into the test run's one cache
    (tests/conftest.py), where the acceptance map of tests/feasibility finds the same libraries."""
    out = {}
    for method in ("saturated", "pinv"):
        sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.5, "allocation.method": method})
        loop = ClosedLoop(sc, compile=Compile.JIT)
        assert loop.engine.kernels.lanes() is not None
        loop.engine.prepare()
        out[method] = (loop.engine, loop.engine.initial_state(loop.initial_state()))
    yield out


@pytest.mark.slow  # the JIT engines fixture (a cold build of two thesis-3.4 engines)
@pytest.mark.parametrize("method", ["saturated", "pinv"])
@pytest.mark.parametrize("stop", [True, False])
def test_batched_lanes_equal_each_member_run_alone(method, stop, engines):
    """run_batch through the lane kernel equals run_window (the scalar compiled row) of every
    member exactly: kept (145) steps, active boxes, the best effort, stops at different steps,
    per-input and two-stage bounds, and a remainder of fewer than output_every steps."""
    e, s0 = engines[method]
    sched = _schedules(e.N)
    k1 = 503
    batch = e.run_batch(s0, 0, k1, sched, stop_on_infeasible=stop, chunk_steps=100)
    stops = set()
    for b, tr in zip(sched, batch):
        _same(tr, e.run_window(s0, 0, k1, b, stop_on_infeasible=stop))
        stops.add(tr.k_end)
    if method == "saturated":
        logs = np.concatenate([tr.log.kept for tr in batch])
        assert 0 < logs.mean() < 1  # both kinds of steps were exercised
        assert not stop or len(stops) >= 2
        assert stop or any(tr.log.best_effort_steps for tr in batch)


def test_the_steps_looped_stage_a_is_the_unrolled_one_bit_for_bit():
    """dual.step_allocators' stage A (LOOPED: converged iterations and full-step bisections skipped)
    equals step_stage_a_unrolled (branch-free: what the lane kernels vectorise) in every bit, cold
    and warm, on box-active, infeasible and rank-deficient instances."""
    from tests.allocation.test_dual import instance
    from workbench.allocation.dual import step_allocators, step_stage_a_unrolled, warm_size

    k, N = 4, 12
    w_inv = np.linspace(0.5, 2.0, N)
    looped, _, _ = step_allocators(k, N, w_inv, 1e-8, 3, 20)
    unrolled = step_stage_a_unrolled(k, N, w_inv, 1e-8, 3)
    rng = np.random.default_rng(7)
    cases = 0
    for seed in range(40):
        B, nu, U, u_lp = instance(seed)
        if seed % 5 == 0:
            U = 0.8 * u_lp  # infeasible: stage A does not converge
        if seed % 7 == 0:
            B = B.copy()
            B[3] = B[2]  # rank-deficient
        warm = np.zeros(warm_size(k)) if seed % 2 else rng.normal(size=warm_size(k))
        args = (B, nu, np.zeros(N), -np.full(N, U), np.full(N, U), warm)
        a, b = looped(*args), unrolled(*args)
        for x, y in zip(a, b):
            assert np.array_equal(np.asarray(x), np.asarray(y)), seed
        cases += 1
    assert cases == 40


@pytest.mark.slow  # the JIT engines fixture, and a second lane kernel built
def test_a_narrower_machine_gets_the_same_runs(engines, monkeypatch):
    """The kernel built for 4 lanes (an AVX2 machine's width) gives the same runs as 8 lanes and as
    each member alone: the lane width changes the code, never the numbers."""
    e, s0 = engines["saturated"]
    sched = _schedules(e.N)
    wide = e.run_batch(s0, 0, 300, sched, stop_on_infeasible=True, chunk_steps=100)
    monkeypatch.setattr(lanes, "lane_width", lambda: 4)
    saved = e.kernels.lanes()
    e.kernels.forget(LanesKey())
    try:
        assert e.kernels.lanes() is not None and e.kernels.lanes() is not saved
        narrow = e.run_batch(s0, 0, 300, sched, stop_on_infeasible=True, chunk_steps=100)
    finally:
        e.kernels.forget(LanesKey())  # the next use builds the machine's width again (from the cache)
    for a, b, sc in zip(wide, narrow, sched):
        _same(a, b)
        _same(b, e.run_window(s0, 0, 300, sc, stop_on_infeasible=True))


def test_fastcall_rewrites_a_float_input_only_when_its_bits_change():
    """FastCall skips rewriting a float input equal, bit for bit, to the float it last broadcast
    there: a changed value, a sign of zero (1/x tells -0.0 from 0.0), NaN and an array between
    two equal floats are all written."""
    from workbench.codegen.compile import FastCall

    x, y = ca.MX.sym("x", 3), ca.MX.sym("y")
    f = FastCall(ca.Function("f", [x, y], [1.0 / x + y]))
    for xv, yv in [(2.0, 1.0), (2.0, 1.0), (4.0, 1.0), (0.0, 1.0), (-0.0, 1.0), (-0.0, 1.0),
                   (np.array([1.0, -0.0, 0.0]), 2.0), (1.0, 2.0), (float("nan"), 0.0), (1.0, 0.0)]:
        with np.errstate(divide="ignore", invalid="ignore"):
            expected = 1.0 / np.broadcast_to(np.asarray(xv, float), (3,)) + yv
        np.testing.assert_array_equal(f(xv, yv)[0].ravel(), expected)


def test_the_drivers_arrays_come_from_the_signature_table():
    """The lane drivers' argument and result arrays are written from codegen/signatures.py, in the
    table's order (every argument and result has its C variable; nothing is left unwritten)."""
    from workbench.codegen import signatures as S

    for slot, (names, variables) in lanes._LANE_VARIABLES.items():
        assert set(names) == set(variables), slot
    dual, sx = lanes._driver(lanes._DRIVER_DUAL), lanes._driver(lanes._DRIVER_SX)
    assert "$" not in dual and "$" not in sx
    assert f"wb_v* pre_res[{len(S.PRE.results)}] = {{zr, Bv, nuv, upv, lov, hiv, &ins, sepv}};" in dual
    assert f"const wb_v* post_arg[{len(S.POST.args)}] = " in dual and f"wb_v* res[{len(S.STEP.results)}] = " in sx
    with pytest.raises(lanes.Unsupported, match="signatures"):
        x = ca.SX.sym("x")
        lanes._check(ca.Function("f", [x], [2 * x]), S.STEP)
