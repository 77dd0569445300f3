"""The engine: one step Function, one window API (issue 7).

References: the qpOASES reference path stepping in Python (SaturatedAllocator), the library's own
pseudo-inverse run, and invariants of the window API (continuation, stopping, witnesses).
Horizons are short (≤ 2 s): these check identities, not the thesis's figures.
"""

import casadi as ca
import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.config.settings import AllocationStrategy, Compile
from workbench.simulation.engine import BoundSchedule
from workbench.systems.closed_loop import ClosedLoop
from workbench.status import RunStatus


def _loop(U=None, solver="dual", t_final=1.0, **over):
    base = {"simulation.t_final": t_final, **over}
    if U is not None:
        base.update({"allocation.method": "saturated", "allocation.u_max": U, "allocation.solver": solver})
    return ClosedLoop(load_scenario("thesis-3.4", base))


@pytest.mark.slow  # two closed loops against the Python reference path
@pytest.mark.parametrize("U", [25.0, 20.0])
def test_compiled_dual_loop_equals_python_reference_path(U):
    """(146) by the dual solver inside the step = qpOASES in Python, to 1e-9 over 2 s, with the box
    active at many steps (U = 20, 25 bind in the transient, and (146) stays feasible)."""
    ref = _loop(U, "qpoases", t_final=2.0).run()
    r = _loop(U, "dual", t_final=2.0).run()
    assert r.completed and ref.completed and r.best_effort_steps == ref.best_effort_steps == 0
    assert (r.step_active_bounds > 0).sum() > 40  # the bounds did bind
    assert np.abs(r.x - ref.x).max() <= 1e-9
    assert np.abs(r.u - ref.u).max() <= 1e-9 * max(1.0, U)


def test_window_continuation_equals_one_window():
    """[0, k) then [k, n) from state_end (warm start included) is the run [0, n)."""
    loop = _loop(15.0)
    e, n = loop.engine, loop.scenario.simulation.n_steps
    s0 = e.initial_state(loop.initial_state())
    one = e.run_window(s0, 0, n, loop.bounds)
    a = e.run_window(s0, 0, 430, loop.bounds)
    b = e.run_window(a.state_end, 430, n, loop.bounds)
    np.testing.assert_allclose(b.z_end, one.z_end, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.r_[a.log.u_inf, b.log.u_inf], one.log.u_inf, rtol=0, atol=1e-12)


@pytest.mark.slow  # a saturated run to its first violation (~2 s)
def test_stop_on_infeasible_stops_at_the_first_violation():
    loop = _loop(5.0)
    e, n = loop.engine, loop.scenario.simulation.n_steps
    s0 = e.initial_state(loop.initial_state())
    full = e.run_window(s0, 0, n, loop.bounds)
    first = int(np.argmax(~full.log.met(1e-6)))
    stop = e.run_window(s0, 0, n, loop.bounds, stop_on_infeasible=True, rtol=1e-6)
    assert stop.status is RunStatus.INFEASIBLE and stop.first_violation == first
    assert len(stop.log.t) == first


def test_witness_run_is_the_same_run():
    """A feasible run at U that used at most m = max|u| < U is the run at m (the bisection's witness)."""
    loop = _loop(40.0)
    e, n, N = loop.engine, loop.scenario.simulation.n_steps, loop.engine.N
    s0 = e.initial_state(loop.initial_state())
    a = e.run_window(s0, 0, n, BoundSchedule.symmetric(40.0, N), stop_on_infeasible=True)
    m = a.log.u_inf.max()
    b = e.run_window(s0, 0, n, BoundSchedule.symmetric(m, N), stop_on_infeasible=True)
    assert a.status is b.status is RunStatus.COMPLETED
    np.testing.assert_allclose(b.z_end, a.z_end, rtol=0, atol=1e-9)


def test_bound_schedules_are_inputs():
    """Two-stage (Fig. 14), per-agent and asymmetric bounds all go through the same Function."""
    loop = _loop(30.0)
    e, N = loop.engine, loop.engine.N
    lo = -np.linspace(8.0, 30.0, N)
    hi = np.linspace(30.0, 12.0, N)
    sched = BoundSchedule(lo, hi, lower_transient=np.full(N, -40.0), upper_transient=np.full(N, 40.0), t_switch=0.3)
    tr = e.run_window(e.initial_state(loop.initial_state()), 0, 1000, sched)
    late = tr.t[:-1] >= 0.3
    assert np.all(tr.u[late] >= lo - 1e-12) and np.all(tr.u[late] <= hi + 1e-12)
    assert np.abs(tr.u[~late]).max() <= 40.0 + 1e-12
    assert np.any(tr.u[late] <= lo + 1e-9) or np.any(tr.u[late] >= hi - 1e-9)  # some bound is active


def test_best_effort_steps_are_counted_from_the_log():
    """200 steps at U = 5 (infeasible every step): 200 on the first run and on a repeat run."""
    loop = _loop(5.0, t_final=0.2)
    r1, r2 = loop.run(), loop.run()
    assert r1.best_effort_steps == r2.best_effort_steps == 200
    assert r1.status is RunStatus.COMPLETED_BEST_EFFORT


def test_divergence_keeps_the_rows_before_it():
    loop = _loop(None, **{"agents.disturbance": ["exp(t*400)", "0"]})
    r = loop.run()
    assert r.status is RunStatus.DIVERGED and "non-finite" in r.message
    assert len(r.t) >= 2 and np.all(np.isfinite(r.x))


def test_interrupt_keeps_what_was_computed():
    loop = _loop(None, t_final=2.0)
    e = loop.engine
    calls = []

    def progress(k, k1):
        calls.append(k)
        if len(calls) == 1:
            raise KeyboardInterrupt

    tr = e.run_window(e.initial_state(loop.initial_state()), 0, 2000, loop.bounds, progress=progress)
    assert tr.status is RunStatus.INTERRUPTED and tr.k_end == calls[0] and len(tr.log.t) == calls[0]


def test_strategy_from_the_scenario():
    assert _loop(None).engine.strategy.kind is AllocationStrategy.PINV
    assert _loop(10.0).engine.strategy.kind is AllocationStrategy.DUAL
    assert _loop(10.0, "qpoases").engine.strategy.kind is AllocationStrategy.QPOASES


@pytest.mark.slow  # a cold JIT build of the thesis-3.4 engine
def test_jit_equals_interpreted_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.5})
    a = ClosedLoop(sc).run()
    b = ClosedLoop(sc, compile=Compile.JIT).run()
    libs = sorted(tmp_path.glob("*.so"))
    assert libs, "nothing was compiled"
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)
    stamps = [p.stat().st_mtime_ns for p in libs]
    ClosedLoop(sc, compile=Compile.JIT)  # a second setup loads the cached libraries
    assert [p.stat().st_mtime_ns for p in sorted(tmp_path.glob("*.so"))] == stamps


def test_jit_without_a_compiler_warns_and_runs_interpreted(tmp_path, monkeypatch):
    from workbench.codegen import compile as C

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setattr(C, "_warned", False)
    monkeypatch.setattr(C.shutil, "which", lambda name: None)
    C.compiler.cache_clear()
    x = ca.SX.sym("x")
    f = ca.Function("f_nocc", [x], [2 * x])
    with pytest.warns(RuntimeWarning, match="JIT unavailable"):
        g = C.jit(f)
    C.compiler.cache_clear()
    assert g is f and float(g(3.0)) == 6.0


def test_large_swarm_forms_equal_the_scalar_graph(monkeypatch):
    """u^in outside the scalar graph -- all pairs (MX) and neighbour lists with every pair in
    range -- gives the run of the pairwise SX graph (91)."""
    import workbench.systems.energetic as E

    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.5})
    a = ClosedLoop(sc).run()
    monkeypatch.setattr(E, "LARGE_SWARM", 2)
    b = ClosedLoop(sc).run()
    c = ClosedLoop(sc.with_overrides({"interaction.cutoff": 1e3})).run()
    assert np.abs(b.x - a.x).max() < 1e-12 and np.abs(c.x - a.x).max() < 1e-12


def test_neighbour_kernel_matches_a_cut_off_reference():
    """The neighbour-list kernel equals a brute-force numpy sum over pairs closer than r_c, and
    Σ u^in = 0 (Newton's third law survives the cut-off)."""
    from workbench.models.interaction import InversePower, internal_inputs_neighbours
    from workbench.systems.energetic import NeighbourLists

    rng = np.random.default_rng(3)
    M, n, rc = 60, 2, 2.5
    x = rng.uniform(-6, 6, (M, n))
    lists = NeighbourLists(M, n, rc, 0.5, 40, 1e-3)
    idx, _ = lists.refresh(np.r_[x.ravel(), np.zeros(M * n)])
    X, nb = ca.MX.sym("x", n, M), ca.MX.sym("nb", idx.size)
    f = ca.Function("k", [X, nb], [internal_inputs_neighbours(X, InversePower(), [0.2, 0.3], nb, rc)])
    got = np.asarray(f(x.T, idx))
    ref = np.zeros((n, M))
    for i in range(M):
        for j in range(M):
            y = x[i] - x[j]
            r = np.linalg.norm(y)
            if i != j and r < rc:
                ref[:, i] -= y * (0.2 / r - 0.3 / r**2)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    assert np.abs(got.sum(axis=1)).max() < 1e-12


def test_agents_generator_is_seeded_and_validated():
    from workbench.errors import InputError

    a = load_scenario("swarm-1000", {"agents.count": 50})
    b = load_scenario("swarm-1000", {"agents.count": 50})
    c = load_scenario("swarm-1000", {"agents.count": 50, "agents.seed": 2})
    assert a.M == 50 and a.agents.x0 == b.agents.x0 and a.agents.x0 != c.agents.x0
    r = np.linalg.norm(np.asarray(a.agents.x0), axis=1)
    assert r.max() <= 15.0
    with pytest.raises(InputError) as exc:
        load_scenario("swarm-1000", {"agents.x0": {"ring": 3}})
    assert exc.value.key == "agents.x0"
    with pytest.raises(InputError) as exc:
        load_scenario("swarm-1000", {"agents.count": 1})
    assert exc.value.key == "agents.count"


def test_reset_every_sync_steps():
    """A reset applied at the start of every 10th step (Sec. 5.3's re-synchronisation): ż = 1 from
    z = 0 gives z(t_k) = (k mod 10)·dt after the reset, and rows hold the state before it."""
    from workbench.simulation.engine import Engine, EngineOptions, System

    z, u, t, p = ca.SX.sym("z"), ca.SX.sym("u", 0), ca.SX.sym("t"), ca.SX.sym("p", 0)
    dyn = ca.Function("f", [z, u, t, p], [1.0 + 0 * z])
    reset = ca.Function("r", [z, t, p], [0 * z])
    sysm = System("ramp", dyn, np.zeros(0), reset=reset, sync_every=10)
    e = Engine(sysm, EngineOptions(dt=0.01, output_every=5, chunk_steps=20)).prepare()
    tr = e.run_window(e.initial_state([0.3]), 0, 47, BoundSchedule.unbounded(0))
    # rows at k = 0, 5, ..., 45 hold the state before the step's reset; the end (k = 47) after 7 steps
    expect = [0.3] + [0.05 if k % 10 == 5 else 0.1 for k in range(5, 50, 5)]
    np.testing.assert_allclose(tr.z[:-1, 0], expect, atol=1e-12)
    np.testing.assert_allclose(tr.z_end, [0.07], atol=1e-12)


def test_parameters_per_window():
    """run_window(p=...) runs the same built step with other parameter values."""
    loop = _loop(None)
    e = loop.engine
    p = e.p.copy()
    p[loop.swarm.target_slots["T_des"]] = 9.0
    a = e.run_window(e.initial_state(loop.initial_state()), 0, 200, loop.bounds, p=p)
    loop.set_targets(9.0, float(e.p[loop.swarm.target_slots["J_des"]]))
    b = e.run_window(e.initial_state(loop.initial_state()), 0, 200, loop.bounds)
    np.testing.assert_allclose(a.z_end, b.z_end, rtol=0, atol=0)


@pytest.mark.parametrize("mode", ["window", "batch", "reference"])
def test_an_interrupt_inside_a_casadi_call_stops_every_mode(mode, monkeypatch):
    """CasADi raises a SystemError (from the KeyboardInterrupt) when Ctrl-C or SIGTERM comes
    inside one of its calls: run_window, run_batch and the reference path all end INTERRUPTED
    through the runner's one stop and keep the chunks they completed (run_batch caught only
    KeyboardInterrupt before: issue 22); a SystemError of CasADi's own is not taken for an
    interrupt."""
    from dataclasses import replace

    from workbench.simulation.engine import Engine

    solver = {"allocation.solver": "qpoases"} if mode == "reference" else {}
    loop = ClosedLoop(load_scenario("thesis-3.4", {"simulation.t_final": 4.0, "allocation.method": "saturated",
                                                   **solver}), compile=Compile.NONE)
    e = loop.engine
    if mode == "reference":  # chunks of 100 steps, 185 µs a step
        e = Engine(loop.swarm.system, replace(e.options, chunk_steps=100))
    s0 = e.initial_state(loop.initial_state())
    bounds = [BoundSchedule.symmetric(U, e.N) for U in (200.0, 25.0)]

    def interrupt(*_a, **_k):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("error return without exception set") from exc

    def run():
        if mode == "window":  # chunks of the engine's 2000 steps
            return [e.run_window(s0, 0, 4000, bounds[0])]
        if mode == "reference":
            return [e.run_window(s0, 0, 300, bounds[0])]
        return e.run_batch(s0, 0, 300, bounds, chunk_steps=100)

    calls = {"n": 0}
    owner, name = {"window": (e.kernels, "chunk"), "batch": (e.kernels, "batch_chunk"),
                   "reference": (e.strategy, "allocate_numeric")}[mode]
    real = getattr(owner, name)
    interrupted_call = 150 if mode == "reference" else 2  # a step of the second chunk, or the second chunk

    def interrupting(*a, **k):
        if mode == "reference":
            calls["n"] += 1
            if calls["n"] == interrupted_call:
                interrupt()
            return real(*a, **k)
        fn = real(*a, **k)

        def call(*args):
            calls["n"] += 1
            if calls["n"] == interrupted_call:
                interrupt()
            return fn(*args)
        return call

    monkeypatch.setattr(owner, name, interrupting)
    for tr in run():
        first_chunk = 2000 if mode == "window" else 100
        assert tr.status is RunStatus.INTERRUPTED and tr.k_end == first_chunk, (tr.status, tr.k_end)
        assert len(tr.t) > 0 and len(tr.log.t) == first_chunk  # the first chunk is kept

    def own_error(*a, **k):
        raise SystemError("CasADi's own")

    monkeypatch.setattr(owner, name, own_error if mode == "reference" else lambda *a, **k: own_error)
    with pytest.raises(SystemError, match="CasADi's own"):
        run()


def test_the_step_log_is_one_record_by_name():
    """LOG_FIELDS, LogRow and StepLog name the same rows; a column is built from names."""
    from workbench.simulation.steplog import LOG_FIELDS, N_LOG, LogRow, StepLog, allocation_column

    assert [r.name.lower() for r in LogRow] == list(LOG_FIELDS) and len(LogRow) == N_LOG
    m = np.arange(N_LOG * 2, dtype=float).reshape(N_LOG, 2)
    log = StepLog.from_matrix(np.zeros(2), m)
    assert np.array_equal(log.nu_norm, m[LogRow.NU_NORM]) and np.array_equal(log.robot_min_distance,
                                                                              m[LogRow.ROBOT_MIN_DISTANCE])
    assert np.array_equal(log.min_pair, m[[LogRow.MIN_I, LogRow.MIN_J]].T)
    values = dict(residual=1, u_inf=2, active=3, feasible=4, iterations=5, nu_norm=6, kept=7)
    assert allocation_column(**values) == [1, 2, 3, 4, 5, 6, 7]
    with pytest.raises(TypeError, match="missing"):
        allocation_column(residual=1)


def test_the_kernel_cache_builds_each_function_once():
    """Kernels are kept by typed keys: asking twice gives the same object; a batch of another
    size or with record_virtual is another kernel."""
    from workbench.simulation.kernels import BatchKey, ChunkKey

    e = _loop(None, t_final=0.2).engine
    k = e.kernels
    assert k.chunk(3, False) is k.chunk(3, False) and k.chunk(3, True) is not k.chunk(3, False)
    assert k.batch_chunk(2, 4, False) is k.batch_chunk(2, 4, False) is not k.batch_chunk(2, 5, False)
    assert k.step() is e.step_function() and k.symbolic_step() is e.step
    assert ChunkKey(3, False) in k._built and BatchKey(2, 4, False) in k._built
