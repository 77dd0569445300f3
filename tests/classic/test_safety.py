"""Chapter 2's models: the closest approach at every step (the NONE strategy's step log), the
summary's ``safety`` at the documented threshold, ``warnings`` and provenance (issue 20)."""

import json
import math

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.config.scenario import read_scenario
from workbench.diagnostics import pairwise_distances
from workbench.simulation.engine import BoundSchedule
from workbench.systems import classic as C


def _scenario(name, **over):
    raw, nm = read_scenario(name, over)
    return C.load(raw, nm)


@pytest.mark.parametrize("name", ["aggregation", "formation"])
def test_step_log_is_the_brute_force_minimum(name):
    """First-order (aggregation, z = x) and second-order (formation, z = [x; v]) plants: every
    step's logged minimum equals numpy's over all pairs of the state it started from (1e-12)."""
    sc = _scenario(name, **{"simulation.t_final": 0.5, "simulation.output_every": 1})
    loop = C.ClassicLoop(sc)
    traj = loop.engine.run_window(loop.engine.initial_state(loop.built.z0), 0, 500,
                                  BoundSchedule.unbounded(0))
    n, M = sc.dimension, sc.M
    d = pairwise_distances(traj.z[:, : n * M].reshape(-1, M, n))
    np.testing.assert_allclose(traj.log.min_distance, d[:-1].min(axis=1), rtol=0, atol=1e-12)
    r = loop.run()
    s = r.summary()["safety"]
    assert s["min_distance"] == pytest.approx(d.min(), abs=1e-12) and s["measured"] == "every step"
    assert s["threshold"] == C.safety_threshold(sc)


def test_thresholds_follow_the_balance_distance():
    """Half the balance distance of the pair interaction: Gaussian (3) δ = sqrt(c ln(b/a)); (18)-(19)
    δ = c1 + sqrt(b/a), never below c1; the formation: half the smallest d_ij."""
    agg = _scenario("aggregation")
    g = agg.interaction.parameters
    assert C.safety_threshold(agg) == pytest.approx(0.5 * math.sqrt(g["c"] * math.log(g["b"] / g["a"])))
    unb = _scenario("aggregation-unbounded")
    g = unb.interaction.parameters
    assert C.safety_threshold(unb) == pytest.approx(max(g["c1"], 0.5 * (g["c1"] + math.sqrt(g["b"] / g["a"]))))
    form = _scenario("formation")
    d = np.asarray(form.formation.d)
    assert C.safety_threshold(form) == pytest.approx(0.5 * d[~np.eye(len(d), dtype=bool)].min())


def test_cli_summary_has_safety_warnings_and_provenance(tmp_path, capsys):
    out = tmp_path / "agg"
    code = main(["simulate", "aggregation", "--set", "t_final=1", "--out", str(out), "--quiet", "--no-plots"])
    err = capsys.readouterr().err.splitlines()
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert set(s["safety"]) >= {"min_distance", "t", "pair", "threshold", "pairs_below"}
    assert s["scenario_source"] == "aggregation" and s["overrides"] == {"simulation.t_final": 1}
    assert s["workbench_version"]
    codes = [w["code"] for w in s["warnings"]]
    assert len([ln for ln in err if ln.startswith("workbench simulate: warning [")]) == len(codes)
    assert ("near_collision" in codes) == (s["safety"]["min_distance"] < s["safety"]["threshold"])
