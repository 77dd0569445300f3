"""The closest approach measured at every step (issue 20): the step log's reduction
(workbench/simulation/separation.py) against a brute-force recomputation, and the summary's
``safety`` and ``warnings``.

Reference: with ``output_every = 1`` the trajectory's rows are the states every step starts from
(before its reset), and the end state; numpy's all-pairs distances over them are an independent
computation of what the log must hold.  Both evaluate sqrt(Δx² + Δy²) of the same doubles, so they
agree to round-off (1e-12 absolute on distances of order 1e-3..10).
"""

import json

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.config.scenario import load_scenario
from workbench.diagnostics import full_rate_safety, pairwise_distances
from workbench.simulation.engine import Engine
from workbench.systems.closed_loop import ClosedLoop, engine_options, simulate
from workbench.systems.energetic import bound_schedule, energetic_swarm

TOL = 1e-12


def brute_force(z_rows, n, M):
    """(K, pairs) distances, and each row's minimum and its pair (0-based i < j)."""
    x = np.asarray(z_rows)[:, : n * M].reshape(-1, M, n)
    d = pairwise_distances(x)
    iu, ju = np.triu_indices(M, 1)
    q = np.argmin(d, axis=1)
    return d, d.min(axis=1), np.stack([iu[q], ju[q]], axis=1)


def check_log(traj, n, M):
    """The log's closest approach equals the brute force over the rows each step started from."""
    _, dmin, pair = brute_force(traj.z[:-1], n, M)  # the last row is the end state (no step)
    assert len(dmin) == len(traj.log.t) > 0
    np.testing.assert_allclose(traj.log.min_distance, dmin, rtol=0, atol=TOL)
    unique = np.sort(pairwise_distances(traj.z[:-1, : n * M].reshape(-1, M, n)), axis=1)
    clear = unique[:, 1] - unique[:, 0] > 1e-9  # the pair is defined where the minimum is not a tie
    assert np.array_equal(traj.log.min_pair[clear], pair[clear])


def _loop(overrides):
    sc = load_scenario("thesis-3.4", {"simulation.output_every": 1, **overrides})
    return sc, ClosedLoop(sc)


@pytest.mark.parametrize("method", ["pinv", "saturated"])
def test_step_log_is_the_brute_force_minimum(method):
    """(145) (one SX step) and the dual strategy of (146) (pre/post SX Functions): every step's
    minimum and pair, and the run's, equal numpy's over all pairs at full rate."""
    over = {"simulation.t_final": 1.5, "allocation.method": method}
    if method == "saturated":
        over["allocation.u_max"] = 15.0  # the box binds: kept, stage A and full-solver steps
    sc, loop = _loop(over)
    traj = loop.engine.run_window(loop.engine.initial_state(loop.initial_state()), 0, 1500, loop.bounds)
    check_log(traj, 2, 6)
    d, _, _ = brute_force(traj.z, 2, 6)
    r = loop.result(traj)
    s = r.summary(sc)["safety"]
    k, q = np.unravel_index(np.argmin(d), d.shape)
    iu, ju = np.triu_indices(6, 1)
    assert s["min_distance"] == pytest.approx(d.min(), abs=TOL)
    assert s["t"] == pytest.approx(traj.t[k], abs=1e-12) and s["pair"] == [iu[q] + 1, ju[q] + 1]
    assert s["measured"] == "every step" and s["threshold"] == 0.5
    below = {tuple(p["agents"]) for p in s["pairs_below"]}
    want = {(iu[j] + 1, ju[j] + 1) for j in np.flatnonzero(d.min(axis=0) < 0.5)}
    assert below == want and s["n_pairs_below"] == len(want)


def test_reference_path_logs_the_same_reduction():
    """The Python reference path (qpOASES per step) logs the closest approach of the state each
    step starts from, as the compiled step does."""
    sc, loop = _loop({"simulation.t_final": 0.3, "allocation.method": "saturated", "allocation.u_max": 15.0,
                      "allocation.solver": "qpoases"})
    assert loop.engine.strategy.reference
    traj = loop.engine.run_window(loop.engine.initial_state(loop.initial_state()), 0, 300, loop.bounds)
    check_log(traj, 2, 6)


def test_neighbour_lists_log_the_exact_minimum():
    """The matrix (MX) form over the neighbour lists of a cut-off (swarm-1000's, with 60 agents
    packed so that every step's minimum is below r_c): exact there, as every pair closer than r_c
    is listed."""
    base = {"simulation.t_final": 0.2, "simulation.output_every": 1, "targets.J_des": 100.0}
    sc = load_scenario("swarm-1000", {**base, "agents.count": 60,
                                      "agents.x0": {"disc": {"centre": [0.0, 0.0], "radius": 2.5}}})
    sw = energetic_swarm(sc)
    assert sw.system.auxiliary is not None
    engine = Engine(sw.system, engine_options(sc, chunk_steps=20))  # short chunks: a cheap graph at E = 1
    traj = engine.run_window(engine.initial_state(sw.z0), 0, 200, bound_schedule(sc))
    cut = sc.interaction.cutoff
    _, dmin, _ = brute_force(traj.z[:-1], 2, 60)
    assert (dmin < cut).all()  # so the lists' minimum must be exact at every step
    check_log(traj, 2, 60)
    assert traj.log.robot_min_distance is not None and np.isnan(traj.log.robot_min_distance).all()  # no robots


def test_all_pairs_matrix_form():
    """The all-pairs matrix form (large swarms without a cut-off) and the scalar form give numpy's
    minimum and its pair; on a lattice (many pairs at the same distance) both take the first pair
    in np.triu_indices order (ties to the first pair in the scan order, separation.py)."""
    from workbench.simulation.separation import closest_pair_all_mx, closest_pair_sx
    import casadi as ca

    rng = np.random.default_rng(5)
    for M, lattice in ((2, False), (3, False), (17, False), (45, False), (12, True), (30, True)):
        x = rng.normal(size=(2, M))
        if lattice:  # M distinct points of a 6 x 6 integer grid: distance 1 between many pairs, exactly
            cells = rng.choice(36, size=M, replace=False)
            x = np.stack([cells % 6, cells // 6]).astype(float)
            d_all = pairwise_distances(x.T[None])[0]
            assert np.count_nonzero(d_all == d_all.min()) >= 3  # ties to break
        X, Y = ca.MX.sym("x", 2, M), ca.SX.sym("x", 2, M)
        mx = np.asarray(ca.Function("f", [X], [ca.vertcat(*closest_pair_all_mx(X))])(x)).ravel()
        sx = np.asarray(ca.Function("g", [Y], [ca.vertcat(*closest_pair_sx(Y))])(x)).ravel()
        d = pairwise_distances(x.T[None])[0]
        iu, ju = np.triu_indices(M, 1)
        q = int(np.argmin(d))
        for got in (mx, sx):
            assert got[0] == pytest.approx(d[q], abs=TOL) and (got[1], got[2]) == (iu[q], ju[q])


def test_full_rate_safety_closed_form():
    """x_1 = (t, 0), x_2 = (2 - t, 0.3): least distance 0.3 at t = 1; a step log with that minimum
    (and the pair) between two stored rows is what the report gives, not the rows'."""
    step_t = np.linspace(0, 2, 2001)[:-1]
    step_d = np.sqrt((2 - 2 * step_t) ** 2 + 0.09)
    pair = np.tile([0, 1], (len(step_t), 1))
    t_rows = np.array([0.0, 0.55, 1.45, 2.0])
    x = np.stack([np.stack([t_rows, 0 * t_rows], -1), np.stack([2 - t_rows, 0.3 + 0 * t_rows], -1)], axis=1)
    rep = full_rate_safety(step_t, step_d, pair, t_rows, x, threshold=0.5)
    assert rep.min_distance == pytest.approx(0.3, abs=1e-12) and rep.t_min_distance == pytest.approx(1.0)
    assert rep.agents == (1, 2) and [(p.i, p.j) for p in rep.pairs_below] == [(1, 2)]
    assert min(np.linalg.norm(x[:, 0] - x[:, 1], axis=1)) > 0.9  # the rows alone would miss it
    w = rep.warning("members")
    assert w.code.value == "near_collision" and "1 and 2" in w.message and "0.3" in w.message and "t = 1" in w.message
    assert full_rate_safety(step_t, step_d, pair, t_rows, x, threshold=0.3).warning() is None  # strictly below


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_summary_value_does_not_depend_on_output_every(tmp_path, capsys):
    """`workbench simulate --set output_every=1` and `=50` (short run) give the same
    safety.min_distance, time and pair, bit for bit (the same steps), and one stderr line per
    warning of summary.json."""
    got = []
    for E in (1, 50):
        out = tmp_path / f"e{E}"
        code = main(["simulate", "--set", "t_final=1.5", "--set", f"output_every={E}", "--out", str(out),
                     "--quiet", "--no-plots"])
        err = capsys.readouterr().err
        assert code == 0
        s = json.loads((out / "summary.json").read_text())
        lines = [ln for ln in err.splitlines() if ln.startswith("workbench simulate: warning [")]
        assert [ln.split("[")[1].split("]")[0] for ln in lines] == [w["code"] for w in s["warnings"]]
        got.append(s["safety"])
    assert got[0]["min_distance"] == got[1]["min_distance"] and got[0]["t"] == got[1]["t"]
    assert got[0]["pair"] == got[1]["pair"] and got[0]["min_distance"] < 0.003  # not the rows' 0.0116
    assert main(["simulate", "--set", "t_final=1.5", "--out", str(tmp_path / "strict"), "--quiet", "--no-plots",
                 "--strict"]) == 3


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_warnings_of_a_result():
    """INCOMPLETE for a diverged run; BEST_EFFORT for (146) infeasible at some steps; the steady
    errors over the limits for a run too short to settle."""
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 1.0, "allocation.method": "saturated", "allocation.u_max": 5.0})
    r = simulate(sc)
    codes = [w.code.value for w in r.warnings(sc)]
    assert codes[0] == "best_effort"
    assert {"regulation_missed"} <= set(codes)  # J far from J_des after 1 s
    assert r.summary(sc)["warnings"][0]["code"] == "best_effort"
    div = load_scenario("thesis-3.4", {"agents.disturbance": ["exp(354*t)", "0"], "simulation.t_final": 2.0})
    rd = simulate(div)
    w = rd.warnings(div)
    assert w[0].code.value == "incomplete" and "non-finite" in w[0].message


@pytest.mark.slow
def test_default_simulate_full_run(tmp_path, capsys):
    """`workbench simulate` at its defaults (thesis-3.4, 20 s): exactly the near-collision warning
    on stderr, the full-rate minimum (identical with output_every = 1 and = 50, and equal to the
    brute force over every step's state to 1e-12), and exit 3 under --strict."""
    mins = []
    for E in (1, 50):
        out = tmp_path / f"e{E}"
        assert main(["simulate", "--set", f"output_every={E}", "--out", str(out), "--quiet", "--no-plots"]) == 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("workbench simulate: warning [near_collision]: members 1 and 2")
        s = json.loads((out / "summary.json").read_text())
        assert [w["code"] for w in s["warnings"]] == ["near_collision"]
        mins.append(s["safety"]["min_distance"])
        if E == 1:
            import pandas as pd

            a = pd.read_csv(out / "agents.csv")
            x = a[["x", "y"]].to_numpy().reshape(-1, 6, 2)
            assert s["safety"]["min_distance"] == pytest.approx(pairwise_distances(x).min(), abs=1e-9)  # CSV: 10 digits
    assert mins[0] == mins[1]
    sc = load_scenario("thesis-3.4", {"simulation.output_every": 1})
    loop = ClosedLoop(sc)
    traj = loop.engine.run_window(loop.engine.initial_state(loop.initial_state()), 0, sc.simulation.n_steps,
                                  loop.bounds)
    check_log(traj, 2, 6)
    assert mins[0] == pytest.approx(brute_force(traj.z, 2, 6)[1].min(), abs=TOL)
    assert main(["simulate", "--out", str(tmp_path / "strict"), "--quiet", "--no-plots", "--strict"]) == 3
