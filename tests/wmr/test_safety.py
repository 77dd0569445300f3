"""The robots' own closest approach and the WMR summary's safety, warnings and provenance (issue 20).

Reference: with ``output_every = 1`` the rows are the states every step starts from (before its
reset: the re-synchronisation of Section 5.3 moves the members, never the robots) and the end
state; numpy's all-pairs distances of the robots' true positions (and of the members') over them
are what the step log must hold, to round-off (1e-12).
"""

import json

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.config.scenario import read_scenario
from workbench.diagnostics import pairwise_distances
from workbench.systems import wmr_swarm as W

TOL = 1e-12


def scenario(name, **overrides):
    raw, nm = read_scenario(name, overrides)
    return W.load(raw, nm)


def _min_and_pair(x):
    d = pairwise_distances(x)
    iu, ju = np.triu_indices(x.shape[1], 1)
    q = np.argmin(d, axis=1)
    return d, d.min(axis=1), np.stack([iu[q], ju[q]], axis=1)


@pytest.mark.parametrize("name", ["thesis-5.2", "thesis-5.4"])
def test_robots_and_members_closest_approach_at_every_step(name):
    """thesis-5.4 re-synchronises at t = 1 s (T_swarm): the log is of the step's starting state,
    before the reset, as the rows."""
    sc = scenario(name, **{"simulation.t_final": 1.2, "simulation.output_every": 1})
    loop = W.WmrSwarmLoop(sc)
    n_steps = 1200
    traj = loop.engine.run_window(loop.engine.initial_state(loop.built.z0), 0, n_steps, loop.bounds)
    lay = loop.built.layout
    robots = np.stack([traj.z[:, lay.start(i) : lay.start(i) + 2] for i in range(sc.M)], axis=1)
    members = traj.z[:, : 2 * sc.M].reshape(-1, sc.M, 2)
    for x, d_log, p_log in ((members, traj.log.min_distance, traj.log.min_pair),
                            (robots, traj.log.robot_min_distance, traj.log.robot_min_pair)):
        _, dmin, pair = _min_and_pair(x[:-1])
        np.testing.assert_allclose(d_log, dmin, rtol=0, atol=TOL)
        assert np.array_equal(p_log, pair)
    r = loop.result(traj, 1.2)
    s = r.summary()
    d, _, _ = _min_and_pair(robots)
    rs = s["wmr"]["safety"]
    assert rs["min_distance"] == pytest.approx(d.min(), abs=TOL) and rs["measured"] == "every step"
    assert rs["threshold"] == W.robot_safety_threshold(sc) == sc.wmr.L
    assert s["safety"]["threshold"] == sc.swarm.safety.threshold == 0.5
    assert s["safety"]["min_distance"] == pytest.approx(_min_and_pair(members)[1].min(), abs=TOL)


def test_wmr_summary_has_provenance_threshold_and_warnings(tmp_path, capsys):
    """`workbench simulate thesis-5.2` (short): safety with a threshold, the robots' own closest
    approach, the provenance of Chapter 3's summaries, and one stderr line per warning."""
    out = tmp_path / "t52"
    code = main(["simulate", "thesis-5.2", "--set", "t_final=3", "--out", str(out), "--quiet", "--no-plots", "--strict"])
    err = capsys.readouterr().err.splitlines()
    assert code == 3  # --strict: warnings turn into exit 3 (the run itself completed)
    s = json.loads((out / "summary.json").read_text())
    assert s["safety"]["threshold"] == 0.5 and s["wmr"]["safety"]["threshold"] == 0.12
    assert s["scenario_source"] == "thesis-5.2" and s["overrides"] == {"simulation.t_final": 3}
    assert s["workbench_version"] and s["allocation"]["u_max"] == 25.0 and s["T_des"] == 5.0
    # members 2 and 6 (and their robots) pass within 7 mm at t = 2.657 s: far inside both thresholds
    assert s["safety"]["min_distance"] < 0.01 and s["wmr"]["safety"]["min_distance"] < 0.01
    codes = [w["code"] for w in s["warnings"]]
    assert codes.count("near_collision") == 2
    assert any("robots 2 and 6" in w["message"] for w in s["warnings"])
    lines = [ln for ln in err if ln.startswith("workbench simulate: warning [")]
    assert len(lines) == len(codes)


def test_robot_tracking_and_regulation_warnings():
    """A result whose robots miss their paths (far-off starting poses, a short run) warns
    TRACKING_MISSED naming the robots; the swarm model's own errors are reported separately."""
    sc = scenario("thesis-5.4", **{"simulation.t_final": 2.0,
                                   "wmr.initial_pose": [[12.0, 3.0, 0.0], [5.0, -9.0, 1.0]]})
    r = W.simulate(sc)
    w = r.warnings()
    msgs = [x.message for x in w if x.code.value == "tracking_missed"]
    assert any("WMR 1" in m and "WMR 2" in m for m in msgs)
    assert any(m.startswith("the robots") for m in msgs)
