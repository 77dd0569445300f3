"""Large swarms at M = 200 (issue 24): the neighbour-list and all-pairs forms agree, (145) through
the k × k Gram matrix equals the dense pseudo-inverse, and the stored-row pair scan and the
trajectory figure's large-M form.  The large runs themselves are in benchmarks/bench_large.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from workbench.config.scenario import load_scenario
from workbench.systems.closed_loop import ClosedLoop

ALL_PAIRS = Path(__file__).resolve().parents[2] / "benchmarks" / "all-pairs-1000.toml"
M = 200


def _all_pairs_scenario(**changes):
    return load_scenario(ALL_PAIRS, {"agents.count": M, "simulation.t_final": 0.05, "targets.J_des": M * 15.0**2 / 4,
                                     **changes})


def test_neighbour_lists_beyond_every_pair_equal_all_pairs():
    """A cut-off beyond every pair's distance (the disc has diameter 30; the lists hold every
    other agent): the neighbour-list run is the all-pairs run to 1e-12, closest approach included."""
    a = ClosedLoop(_all_pairs_scenario()).run()
    b = ClosedLoop(_all_pairs_scenario(**{"interaction.cutoff": 1e3, "interaction.max_neighbours": M - 1})).run()
    assert a.completed and b.completed
    scale = max(1.0, np.abs(a.x).max())
    assert np.abs(b.x - a.x).max() < 1e-12 * scale
    assert np.abs(b.v - a.v).max() < 1e-12 * max(1.0, np.abs(a.v).max())
    np.testing.assert_allclose(b.step_min_distance, a.step_min_distance, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(b.step_min_pair, a.step_min_pair)


def test_large_pinv_equals_the_dense_pseudo_inverse():
    """(145) of the large-swarm step (B W⁻¹ Bᵀ formed from the diagonal of W⁻¹) and the numeric
    pseudo_inverse with the diagonal as a vector equal the dense Moore-Penrose solution to 1e-10."""
    from workbench.allocation.pseudo_inverse import pseudo_inverse

    loop = ClosedLoop(_all_pairs_scenario())
    z = loop.initial_state()
    B, nu, u = (np.asarray(a) for a in loop.engine.control_pinv(z, 0.3, loop.p))
    nu = nu.ravel()
    dense = np.linalg.pinv(B) @ nu  # W = I
    scale = np.abs(dense).max()
    assert np.abs(u.ravel() - dense).max() < 1e-10 * scale
    assert np.abs(pseudo_inverse(B, nu, W_inv=np.ones(B.shape[1])) - dense).max() < 1e-10 * scale
    w = np.random.default_rng(2).uniform(0.5, 2.0, B.shape[1])  # a general diagonal W
    ref = np.diag(1 / w) @ B.T @ np.linalg.solve(B @ np.diag(1 / w) @ B.T, nu)
    assert np.abs(pseudo_inverse(B, nu, W=w) - ref).max() < 1e-10 * np.abs(ref).max()
    np.testing.assert_array_equal(pseudo_inverse(B, nu, W=w), pseudo_inverse(B, nu, W_inv=1 / w))


def test_row_pair_scan_equals_every_pair():
    """The k-d tree over the stored rows finds every pair under the threshold with its least
    distance and first time, as the scan of every pair of every row does."""
    from workbench.diagnostics import _pair_minima, _row_pairs_below

    rng = np.random.default_rng(0)
    for K, m, threshold in ((40, 30, 0.3), (10, M, 0.15), (3, 5, 10.0)):
        x = rng.random((K, m, 2)) * 3
        x[1, 2, 0] = np.nan
        t = 0.1 * np.arange(K)
        best, best_t, iu, ju = _pair_minima(t, x)
        ref = sorted((int(iu[q]), int(ju[q]), float(best[q]), float(best_t[q])) for q in np.flatnonzero(best < threshold))
        assert sorted(_row_pairs_below(t, x, threshold)) == ref


def test_trajectory_figure_of_a_large_swarm_has_one_legend_entry():
    import types

    import matplotlib

    matplotlib.use("Agg")
    from workbench.plots.swarm import LEGEND_MEMBERS, trajectories

    m = LEGEND_MEMBERS + 1
    rng = np.random.default_rng(1)
    r = types.SimpleNamespace(M=m, x=rng.normal(size=(5, m, 2)), centre=rng.normal(size=(5, 2)),
                              centre_des=rng.normal(size=(5, 2)))
    fig = trajectories(r)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == [f"members 1-{m}", "centre x̄ (95)", "x̄_des"]


def test_kernels_compile_by_work(monkeypatch):
    """jit_policy.for_kernels: AUTO compiles a large swarm's kernels from KERNEL_PAYS_WORK agent-steps
    on (with a compiler), and leaves NONE and JIT as they are."""
    from workbench.codegen import compile as codegen
    from workbench.config.settings import Compile
    from workbench.simulation.jit_policy import KERNEL_PAYS_WORK, for_kernels

    monkeypatch.setattr(codegen, "compiler", lambda: "cc")
    assert for_kernels(Compile.AUTO, KERNEL_PAYS_WORK // 1000, 1000) is Compile.JIT
    assert for_kernels(Compile.AUTO, KERNEL_PAYS_WORK // 1000 - 1, 1000) is Compile.AUTO
    assert for_kernels(Compile.NONE, 10**6, 1000) is Compile.NONE
    assert for_kernels(Compile.JIT, 1, 2) is Compile.JIT


@pytest.mark.parametrize("agents,output_every,skin,capacity", [(120, 2, 0.05, 60), (100, 10, 0.05, 60),
                                                                 (120, 2, 1.0, 20)])
def test_lists_refreshed_as_they_go_stale_equal_lists_that_never_do(agents, output_every, skin, capacity):
    """Thin lists against lists wide enough to hold every pair for the whole run: the same run to
    1e-12, closest approach included -- with the interaction compiled (the C kernel) and
    interpreted (MX).  Agents up to 5.7 fast: at M = 120 (rows in Python) with rows of 2 steps
    the lists of skin 0.05 hold for a row or two and a chunk stops where they went stale (without
    it: 1e-3 off); at M = 100 (compiled chunks) they do not hold for one row of 10 steps, which
    runs a step at a time, refreshed between steps (without it: 1e-5 off); with 20 slots and skin
    1.0 lists are full (the closest 20), and hold only up to the first agent left out (without
    it: 2e-5 off).  Over 0.15 s: no pair yet as close as later, where the repulsion's stiffness
    amplifies rounding."""
    from workbench.config.settings import Compile

    base = {"agents.count": agents, "agents.x0": {"disc": {"centre": [0.0, 0.0], "radius": 8.0}},
            "agents.v0": {"box": [[-4.0, 4.0], [-4.0, 4.0]]}, "targets.J_des": agents * 8.0**2 / 4,
            "simulation.t_final": 0.15, "simulation.output_every": output_every, "interaction.cutoff": 2.0}
    for compile in (Compile.JIT, Compile.NONE):
        thin = load_scenario("swarm-1000", {**base, "interaction.skin": skin, "interaction.max_neighbours": capacity})
        wide = load_scenario("swarm-1000", {**base, "interaction.skin": 40.0, "interaction.max_neighbours": agents - 1})
        a, b = ClosedLoop(thin, compile=compile).run(), ClosedLoop(wide, compile=compile).run()
        assert a.completed and b.completed
        assert np.abs(a.x - b.x).max() < 1e-12 * np.abs(b.x).max()
        np.testing.assert_allclose(a.step_min_distance, b.step_min_distance, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(a.step_min_pair, b.step_min_pair)


def test_a_swarm_that_outgrows_its_lists_stops_there_and_keeps_its_rows(tmp_path):
    """100 agents pulled from a disc of radius 8 to J_des = 225 (radius 3) crowd more than 40
    within r_c: the run stops at the refresh that finds it (status lists_full), keeps every row
    before, says why in an `incomplete` warning, and the CLI writes the results and exits 1."""
    from workbench.cli.main import main
    from workbench.status import RunStatus

    changes = ["agents.count=100", "agents.x0={disc={centre=[0,0],radius=8.0}}", "targets.J_des=225",
               "interaction.max_neighbours=40", "t_final=3"]
    sc = load_scenario("swarm-1000", {"agents.x0": {"disc": {"centre": [0.0, 0.0], "radius": 8.0}}, "agents.count": 100,
                                      "targets.J_des": 225.0, "interaction.max_neighbours": 40,
                                      "simulation.t_final": 3.0})
    r = ClosedLoop(sc).run()
    assert r.status is RunStatus.LISTS_FULL
    assert "interaction.max_neighbours" in r.message and "more than 40" in r.message
    t_stop = float(r.message.split("stopped at t = ")[1].split(":")[0])
    assert 0.1 < t_stop < 3.0 and r.t[-1] == pytest.approx(t_stop)
    assert np.isfinite(r.x).all() and len(r.t) == round(t_stop / 0.01) + 1  # every row to the stop
    assert any(w.code.value == "incomplete" for w in r.warnings(sc))
    argv = ["simulate", "swarm-1000", "--quiet", "--out", str(tmp_path / "run")]
    for c in changes:
        argv += ["--set", c]
    assert main(argv) == 1
    assert (tmp_path / "run" / "summary.json").exists() and (tmp_path / "run" / "agents.csv").exists()


def test_row_loops_share_one_row_call():
    """Chunks of every length of a large swarm call one FastCall of the row: its buffers hold the
    row's work arrays (tens of MB at M = 10 000), once -- a chunk length each had taken swarm-10000
    from 0.8 to 2.6 GiB."""
    from workbench.simulation.kernels import RowLoop

    loop = ClosedLoop(_all_pairs_scenario())
    chunks = [loop.engine.kernels.chunk(R, False) for R in (1, 2, 7)]
    assert all(isinstance(c, RowLoop) for c in chunks)
    assert chunks[0].row is chunks[1].row is chunks[2].row
