"""The scan of U (pure logic, workbench/feasibility/scan.py) and the engine's batch window.

The scan is checked on a synthetic, non-monotone feasible set whose intervals are known exactly;
the batch window against one :meth:`Engine.run_window` per member (0.5 s horizon, interpreted).
"""

import math

import numpy as np
import pytest

from workbench.feasibility.scan import Verdict, intervals_of, scan, scan_values

#: a feasible set with a gap, an island and a robust tail: [10.2, 11.0] ∪ [11.53, 11.6] ∪ [12.31, ∞)
SETS = [(10.2, 11.0), (11.53, 11.6), (12.31, math.inf)]


def synthetic(Us):
    out = []
    for U in Us:
        ok = any(a <= U <= b for a, b in SETS)
        out.append(Verdict(U, ok, None if ok else 1.0, U))
    return out


def test_scan_finds_every_interval_and_refines_its_edges():
    calls = []

    def probe(Us):
        calls.append(len(Us))
        return synthetic(Us)

    r = scan(probe, floor=9.0, top=15.0, upper=200.0, resolution=0.05, tolerance=0.001)
    assert r.n_intervals == 3
    (a0, b0), (a1, b1), (a2, b2) = r.intervals
    # each edge within the tolerance of the true edge, on the feasible side
    assert 10.2 <= a0 <= 10.2 + 0.001 and 11.0 - 0.001 <= b0 <= 11.0
    assert 11.53 <= a1 <= 11.531 and 11.599 <= b1 <= 11.6
    assert 12.31 <= a2 <= 12.311 and b2 == 200.0
    assert r.u_sat_min == a0 and r.u_sat_robust == a2
    assert r.n_runs == sum(calls)
    assert len(calls) >= 2  # one scan batch, then refinement rounds (each batched)
    # nothing at or above top is run: the witness covers [top, upper]
    assert max(v.U for v in r.verdicts if v.source != "witness") < 15.0


def test_scan_misses_what_is_narrower_than_the_resolution():
    """An island narrower than δ between two probes is not seen: the scan claims nothing between probes."""
    r = scan(synthetic, floor=9.0, top=13.0, upper=20.0, resolution=0.5, tolerance=0.01)  # 11.0, 11.5, 12.0 ...
    assert r.n_intervals == 2 and 12.31 <= r.u_sat_robust <= 12.32 and 10.2 <= r.u_sat_min <= 10.21


def test_out_of_reach_and_probe_of_upper():
    r = scan(lambda Us: [Verdict(U, False, 0.0, U) for U in Us], floor=1.0, top=None, upper=5.0, resolution=0.1,
             tolerance=0.01)
    assert r.u_sat_min is None and r.u_sat_robust is None and r.n_runs == 1 and r.n_intervals == 0


def test_intervals_of_and_scan_values():
    vs = [Verdict(u, f, None, u) for u, f in [(1, True), (2, False), (3, True), (4, True)]]
    assert intervals_of(vs, 10.0) == ((1, 1), (3, 10.0))
    v = scan_values(1.0, 1.3, 0.1)
    assert len(v) == 3 and v[0] == 1.0 and abs(v[-1] - 1.2) < 1e-12


@pytest.fixture(scope="module")
def loop():
    from workbench.config.scenario import load_scenario
    from workbench.systems.closed_loop import ClosedLoop

    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.5, "allocation.method": "saturated"})
    return ClosedLoop(sc)


def test_batch_window_equals_one_window_per_member(loop):
    """Engine.run_batch: every member is the run_window of its bounds (exactly), including members
    that stop at different steps, a remainder of fewer than output_every steps, per-agent and
    asymmetric bounds, and recorded B, ν."""
    from workbench.simulation.engine import BoundSchedule

    e = loop.engine
    s0 = e.initial_state(loop.initial_state())
    N = e.N
    sched = [BoundSchedule.symmetric(U, N) for U in (200.0, 25.0, 19.0, 18.2, 10.0)]
    sched.append(BoundSchedule(-np.linspace(15, 30, N), np.full(N, 22.0)))
    sched.append(BoundSchedule.symmetric(18.0, N, U_transient=40.0, t_switch=0.2))
    k1 = 503
    batch = e.run_batch(s0, 0, k1, sched, stop_on_infeasible=True, record_virtual=True, chunk_steps=100)
    stops = set()
    for b, tr in zip(sched, batch):
        ref = e.run_window(s0, 0, k1, b, stop_on_infeasible=True, record_virtual=True)
        assert tr.status is ref.status and tr.first_violation == ref.first_violation and tr.k_end == ref.k_end
        stops.add(tr.k_end)
        np.testing.assert_array_equal(tr.t, ref.t)
        np.testing.assert_allclose(tr.z, ref.z, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.u, ref.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.log.u_inf, ref.log.u_inf, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.log.residual, ref.log.residual, rtol=0, atol=1e-12)
        if ref.B is not None:
            np.testing.assert_allclose(tr.B, ref.B, rtol=0, atol=1e-12)
        if ref.status.finished:
            np.testing.assert_allclose(tr.state_end, ref.state_end, rtol=0, atol=1e-12)
    assert len(stops) >= 2 and k1 in stops  # some ran to the end, some stopped early


def test_a_floor_that_works_is_extended_below():
    """The LP floor holds along the (145) run only: a floor inside a feasible interval is no lower end."""
    r = scan(synthetic, floor=10.8, top=15.0, upper=200.0, resolution=0.05, tolerance=0.01)
    assert 10.2 <= r.u_sat_min <= 10.21
    assert min(v.U for v in r.verdicts) < 10.2 and not min(r.verdicts, key=lambda v: v.U).feasible


def test_a_probe_restarted_on_the_base_run_is_the_full_run(loop):
    """The prefix argument (feasibility/window.py shared_steps): a run at U equals the base run
    (here the (145) run, U = inf) bit for bit up to the first step where the base's u was not kept
    or max|u| > U.  So a member started there from the base's recorded row state (run_batch
    ``starts``) ends exactly where the run from the window start ends, with the same log tail."""
    from workbench.feasibility.window import shared_steps
    from workbench.simulation.engine import BoundSchedule

    e = loop.engine
    N, E = e.N, e.options.output_every
    k0, k1 = 1000, 1500  # after the first second (at t = 0 max|u| of (145) is its largest)
    s0 = e.run_window(e.initial_state(loop.initial_state()), 0, k0, BoundSchedule.symmetric(200.0, N)).state_end
    base = e.run_window(s0, k0, k1, BoundSchedule.unbounded(N))
    assert base.log.kept.all()
    # bounds cutting the (145) run at different steps: levels of its running max|u|
    levels = np.unique(np.maximum.accumulate(base.log.u_inf))
    Us = [float(levels[i]) for i in (len(levels) // 4, len(levels) // 2, -2)]
    shared = [shared_steps(base, U) for U in Us]
    starts = [n // 50 * 50 for n in shared]
    assert len(set(starts)) >= 2 and max(starts) > 0
    states = np.stack([np.concatenate([base.z[st // E], s0[e.nz:]]) for st in starts])
    part = e.run_batch(states, k0, k1, [BoundSchedule.symmetric(U, N) for U in Us], chunk_steps=50,
                       starts=[k0 + st for st in starts])
    for U, st, tr in zip(Us, starts, part):
        full = e.run_window(s0, k0, k1, BoundSchedule.symmetric(U, N))
        assert tr.k0 == k0 + st and tr.k_end == full.k_end and tr.status is full.status
        assert np.array_equal(tr.state_end, full.state_end)
        assert np.array_equal(tr.log.residual, full.log.residual[st:])
        assert np.array_equal(tr.log.u_inf, full.log.u_inf[st:])
        assert np.array_equal(full.log.u_inf[:st], base.log.u_inf[:st])  # the shared prefix


def test_refinement_stops_at_the_tolerance_despite_rounding():
    """δ = 0.05 halved once is the default tolerance 0.025 up to the last bit: one round, not two."""
    rounds = []

    def probe(Us):
        rounds.append(len(Us))
        return synthetic(Us)

    scan(probe, floor=10.0, top=12.0, upper=200.0, resolution=0.05, tolerance=0.025)
    assert len(rounds) == 2  # the scan batch and one refinement round
