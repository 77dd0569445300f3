"""Safety diagnostics (workbench.diagnostics) against closed forms."""

import numpy as np
import pytest

from workbench.diagnostics import pairwise_distances, safety_report


def test_two_members_passing_each_other():
    """x_1 = (t, 0), x_2 = (2 - t, 0.3): distance sqrt((2 - 2t)^2 + 0.09), least 0.3 at t = 1."""
    t = np.linspace(0, 2, 201)
    x = np.stack([np.stack([t, 0 * t], -1), np.stack([2 - t, 0.3 + 0 * t], -1)], axis=1)  # (K, 2, 2)
    rep = safety_report(t, x, threshold=0.5)
    assert rep.min_distance == pytest.approx(0.3, abs=1e-12)
    assert rep.t_min_distance == pytest.approx(1.0, abs=1e-12)
    assert rep.agents == (1, 2)
    assert [(p.i, p.j) for p in rep.pairs_below] == [(1, 2)]
    assert safety_report(t, x, threshold=0.3).pairs_below == ()  # strictly below


def test_pairs_listed_closest_first_and_chunking_is_exact():
    rng = np.random.default_rng(3)
    t = np.arange(50) * 0.1
    x = rng.normal(size=(50, 5, 3))
    d = pairwise_distances(x)
    assert d.shape == (50, 10)
    i, j = np.triu_indices(5, 1)
    assert d[7, 3] == pytest.approx(np.linalg.norm(x[7, i[3]] - x[7, j[3]]))
    a = safety_report(t, x, threshold=10.0)
    b = safety_report(t, x, threshold=10.0, chunk_rows=7)
    assert a == b
    mins = [p.min_distance for p in a.pairs_below]
    assert mins == sorted(mins) and len(mins) == 10
    assert a.min_distance == pytest.approx(d.min())
    assert a.to_dict()["pairs_below"][0]["agents"] == [a.agents[0], a.agents[1]]


def test_base_run_near_collision_is_reported():
    """Issue 11 case 10, measured at every step (issue 20): in the base run members 1 and 2 pass
    within 0.0116 of each other at the row t = 1.20 s, and within about a fifth of that at full rate
    shortly after, against a balance distance B/A = 1 (threshold 0.5).  The rows' measurement of
    the same run is kept as an upper bound."""
    from workbench.config.scenario import load_scenario
    from workbench.systems.closed_loop import simulate

    sc = load_scenario("thesis-3.4", {"simulation.t_final": 2.0})
    r = simulate(sc)
    s = r.summary(sc)["safety"]
    rows = safety_report(r.t, r.x, 0.5)
    assert s["threshold"] == 0.5 and s["measured"] == "every step" and s["pair"] == [1, 2]
    assert rows.min_distance == pytest.approx(0.0116, abs=2e-4) and rows.t_min_distance == pytest.approx(1.2, abs=1e-9)
    assert s["min_distance"] < rows.min_distance / 3 and 1.2 < s["t"] < 1.21
    assert len(s["pairs_below"]) >= 1 and s["pairs_below"][0]["agents"] == [1, 2]
    assert [w["code"] for w in r.summary(sc)["warnings"]][0] == "near_collision"
