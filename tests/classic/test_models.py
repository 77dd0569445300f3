"""Classic swarm models of Section 2.1: invariants (4), (36), (39) and the analytic bounds
(6), (7), (15), (22), (32), (40) against simulation over random starts drawn from a seed."""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest

from tests.classic.conftest import scenario
from workbench import bounds as Bd
from workbench.cli.main import main
from workbench.systems import classic as K

SEED = 20261214
STARTS = 20


def _rhs(loop, z, t=0.0):
    return np.asarray(loop.built.system.dynamics(z, ca.DM.zeros(0, 1), t, loop.p)).ravel()


def test_bound_formulas_closed_forms():
    """(6), (7), (15), (22), (32), (40) evaluated by hand for round numbers."""
    assert Bd.aggregation_radius(1.0, 2.0, 2.0) == pytest.approx(2.0 * np.exp(-0.5))
    # (7): r̄ = 1, ‖e(0)‖ = e → t̄ = -1/(2a) ln(e^-2) = 1/a
    assert Bd.aggregation_time(0.5, 1.0, [np.e, 1.0]) == pytest.approx(2.0)
    assert Bd.aggregation_time(1.0, 10.0, [1.0, 2.0]) == 0.0
    assert Bd.bounded_repulsion_error(2.0, 4.0, 5) == pytest.approx((4 * 4 / 10, 2.0))
    assert Bd.gaussian_repulsion_bound(3.0, 2.0) == pytest.approx(3.0 * np.exp(-0.5))
    assert Bd.rms_error_bound(2.0, 16.0) == pytest.approx(2.0)
    assert Bd.reaching_time([3.0, 4.0], 2.0) == pytest.approx(2.0)
    assert Bd.reaching_time_32([3.0, 4.0], 2.0) == pytest.approx(8.0)
    assert Bd.foraging_radius(1.0, 2.0, 2.0, 3, 1.0, 0.0) == pytest.approx(2 * 2 / 4 * np.exp(-0.5))
    assert Bd.foraging_radius(1.0, 2.0, 2.0, 3, -5.0, 0.0) == np.inf
    assert Bd.sliding_gain_31(1.0, 1.0, 0.3, 40.0, 1.0) == pytest.approx(Bd.sliding_gain(1.0, 0.3, 40.0, 1.0))


def test_centre_stationary_under_1(loops):
    """(4): Σ_i ẋ_i = 0 at any state (the pair terms cancel), so x̄ is constant along the run."""
    loop = loops("aggregation")
    rng = np.random.default_rng(SEED)
    for _ in range(10):
        z = rng.uniform(-5, 5, loop.built.z0.size)
        assert np.abs(_rhs(loop, z).reshape(-1, 2).sum(axis=0)).max() < 1e-11
    r = loop.run()
    assert np.abs(r.centre - r.centre[0]).max() < 1e-12
    # (8): the swarm comes to rest (speeds fall by five orders of magnitude over the run)
    assert np.abs(_rhs(loop, r.x[-1].ravel())).max() < 1e-5 * np.abs(_rhs(loop, r.x[0].ravel())).max()


def _grad_sigma_closed_form(prof: K.ProfileSettings, y: np.ndarray) -> np.ndarray:
    """∇σ̄ of (37), (38), (41) by hand, for the (36) check (independent of the AD in the model)."""
    if prof.kind is K.ProfileKind.PLANE:
        return np.broadcast_to(np.asarray(prof.a_sigma), y.shape)
    if prof.kind is K.ProfileKind.QUADRATIC:
        return prof.A_sigma * (y - np.asarray(prof.c_sigma))
    g = np.zeros_like(y)
    for A, c, l in prof.components:
        d = y - np.asarray(c)
        g += A / l * d * np.exp(-np.sum(d**2, axis=1, keepdims=True) / l)
    return g


@pytest.mark.parametrize("name", ["foraging-plane", "foraging-quadratic", "foraging-gaussian"])
def test_centre_velocity_obeys_36(loops, name):
    """(36): dx̄/dt = -(1/M) Σ ∇σ̄(x_i), at random states, to rounding."""
    loop = loops(name)
    prof = loop.scenario.profile
    rng = np.random.default_rng(SEED)
    for _ in range(10):
        x = rng.uniform(-6, 6, (loop.scenario.M, 2))
        xbar_dot = _rhs(loop, x.ravel()).reshape(-1, 2).mean(axis=0)
        np.testing.assert_allclose(xbar_dot, -_grad_sigma_closed_form(prof, x).mean(axis=0), atol=1e-10)


def test_plane_profile_centre_moves_at_minus_a_sigma(loops):
    """(37): the centre moves with constant velocity -a_σ; the swarm stays within r̄ (6) after t̄ (7)."""
    r = loops("foraging-plane").run()
    b = r.bounds
    np.testing.assert_allclose(b["measured_centre_velocity"], [1.0, 0.5], atol=1e-9)
    assert b["measured_radius"] <= b["r_bar"] and b["measured_time"] <= b["t_bar"]


def test_profile_field_is_the_plane_37_over_the_positions_visited(loops):
    """``ClassicResult.profile_field`` (the contour plot's data): σ̄ = a_σᵀy + b_σ (37) on a grid
    spanning every position of the run, widened by the margin; none for a run without a profile."""
    loop = loops("foraging-plane")
    r = loop.run()
    prof = loop.scenario.profile
    gx, gy, sigma = r.profile_field(resolution=7, margin=0.5)
    assert gx.shape == gy.shape == sigma.shape == (7, 7)
    np.testing.assert_allclose(sigma, prof.a_sigma[0] * gx + prof.a_sigma[1] * gy + prof.b_sigma, rtol=1e-12,
                               atol=1e-12)
    pts = r.x.reshape(-1, 2)
    np.testing.assert_allclose([gx.min(), gy.min()], pts.min(axis=0) - 0.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose([gx.max(), gy.max()], pts.max(axis=0) + 0.5, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="formation"):
        r.distance_error
    with pytest.raises(ValueError, match="profile"):
        loops("formation").run().profile_field()


def test_quadratic_profile_centre_converges_to_c_sigma(loops):
    """Text after (39): A_σ > 0 → x̄ → c_σ; in fact ė_σ = -A_σ e_σ exactly (pair terms cancel)."""
    loop = loops("foraging-quadratic")
    r = loop.run()
    c = np.asarray(loop.scenario.profile.c_sigma)
    e = np.linalg.norm(r.centre - c, axis=1)
    np.testing.assert_allclose(e, e[0] * np.exp(-loop.scenario.profile.A_sigma * r.t), rtol=1e-9, atol=1e-12)
    assert e[-1] < 1e-2 * e[0]
    assert r.bounds["measured_radius"] <= r.bounds["r1"]


def test_quadratic_profile_negative_A_sigma_diverges(loops):
    """Text after (39): A_σ < 0 and x̄(0) ≠ c_σ → x̄ runs away from c_σ."""
    loop = loops("foraging-quadratic", (("profile.A_sigma", -0.5), ("simulation.t_final", 2.0)))
    r = loop.run()
    e = np.linalg.norm(r.centre - np.asarray(loop.scenario.profile.c_sigma), axis=1)
    np.testing.assert_allclose(e[-1], e[0] * np.exp(0.5 * r.t[-1]), rtol=1e-9)


def _ratios(loop, keys_bound_measured, count=STARTS, seed=SEED):
    starts = K.initial_conditions(loop.scenario, count, seed)
    rows = []
    for x0 in starts:
        b = loop.run(x0).bounds
        for bound, measured in keys_bound_measured:
            assert b[measured] is not None, (bound, measured, b)
            assert b[measured] <= b[bound], (bound, measured, b)
        rows.append(b)
    return rows


@pytest.mark.slow  # closed loops from many random starts
def test_aggregation_bounds_6_7_15_hold_over_random_starts(loops):
    """r̄ (6) ≥ sup_{t ≥ t̄} max_i ‖x_i - x̄‖, t̄ (7) ≥ the time every agent has entered the ball,
    and (15) ≥ the final max ‖e_i‖, over 20 starts drawn from a seed.  r̄ is conservative by a
    factor of several (the thesis's remark after (7))."""
    rows = _ratios(loops("aggregation"), [("r_bar", "measured_radius"), ("t_bar", "measured_time"),
                                          ("e_bound_15", "measured_max_error_final")])
    ratio = np.array([b["r_bar_over_final_radius"] for b in rows])
    assert ratio.min() > 2.0  # conservative: the real swarm is much smaller than r̄


@pytest.mark.slow  # closed loops from many random starts
def test_foraging_bounds_hold_over_random_starts(loops):
    """Plane: (6)-(7) unchanged; quadratic: r_1 (40) ≥ the final radius; 20 starts each."""
    _ratios(loops("foraging-plane"), [("r_bar", "measured_radius"), ("t_bar", "measured_time")])
    _ratios(loops("foraging-quadratic", (("simulation.t_final", 4.0),)), [("r1", "measured_radius")])


@pytest.mark.slow  # a long Chapter 2 run (~2.5 s)
def test_unbounded_repulsion_bound_22(loops):
    """(18)-(22): g_a = a, g_r = b/r² → e_rms ≤ sqrt(b/(2a)) at rest, over 20 starts.  With equality
    in (18)-(19) the proof's inequality (20) is an identity at rest: Σ_i x_iᵀ ẋ_i = -a Σ_pairs r² + b P = 0
    gives e_rms = sqrt(b(M-1)/(2aM)) exactly."""
    loop = loops("aggregation-unbounded")
    g = loop.scenario.interaction.parameters
    M = loop.scenario.M
    rows = _ratios(loop, [("e_rms_bound_22", "measured_e_rms")])
    exact = np.sqrt(g["b"] * (M - 1) / (2 * g["a"] * M))
    for b in rows:
        assert b["measured_e_rms"] == pytest.approx(exact, rel=1e-4)
        assert b["min_pair_distance"] > 0


def test_private_area_c1():
    """c1 > 0: no pair ever comes closer than c1, and (22) is not claimed (None)."""
    sc = scenario("aggregation-unbounded", {"interaction.c1": 0.3, "simulation.t_final": 2.0})
    r = K.simulate(sc)
    assert r.bounds["e_rms_bound_22"] is None and r.bounds["min_pair_distance"] > 0.3


def test_formation_distances_within_1pct_after_reaching_and_sliding(loops):
    """(32): the agents reach the boundary layer before the reaching-time bound; then on the
    sliding manifold (28) every pair distance converges to d_ij (34) within 1 %."""
    r = loops("formation").run()
    b = r.bounds
    assert b["measured_reaching_time"] <= b["t_reach_bound"]
    assert b["stays_in_layer_after_reaching"]
    assert b["measured_J_bar"] <= b["J_bar"] and b["measured_f_bar"] <= b["f_bar"] + 1e-12  # assumptions of (31)
    assert b["k"] > b["k_31"] and b["k"] > b["k_required"]
    assert b["measured_time_within_1pct"] <= b["measured_reaching_time"] + b["sliding_phase_s"] + 1e-9
    assert b["distance_error_rel_final"] < 0.01
    assert b["measured_time_within_1pct"] < r.t_final
    d, M = np.asarray(r.settings.formation.d), r.M
    by_pairs = [max(abs(np.linalg.norm(x[i] - x[j]) - d[i, j]) / d[i, j] for i in range(M) for j in range(i + 1, M))
                for x in r.x]  # (34), pair by pair
    np.testing.assert_allclose(r.distance_error, by_pairs, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(r.s_inf, np.abs(r.sliding.s_max).max(axis=1))  # ‖s_i‖_∞ rows are ≥ 0


@pytest.mark.slow  # closed loops from many random starts
def test_formation_reaching_bound_over_random_starts(loops):
    """(32) with the square-root form ≥ the measured reaching time over 20 random starts."""
    loop = loops("formation")
    for x0 in K.initial_conditions(loop.scenario, STARTS, SEED):
        b = loop.run(x0).bounds
        assert b["measured_J_bar"] <= b["J_bar"], b
        assert b["measured_reaching_time"] is not None and b["measured_reaching_time"] <= b["t_reach_bound"], b


def test_simulate_aggregation_summary_has_bounds(tmp_path, capsys):
    out = tmp_path / "agg"
    assert main(["simulate", "aggregation", "--out", str(out), "--quiet", "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    b = s["bounds"]
    assert {"r_bar", "measured_radius", "t_bar", "measured_time"} <= set(b)
    assert b["measured_radius"] <= b["r_bar"] and b["measured_time"] <= b["t_bar"]
    import pandas as pd

    agents = pd.read_csv(out / "agents.csv")
    assert list(agents.columns) == ["t", "agent", "x", "y"] and agents["agent"].max() == 10
    swarm = pd.read_csv(out / "swarm.csv")
    # the radius column is recomputed from agents.csv
    last = agents[agents.t == agents.t.max()][["x", "y"]].to_numpy()
    assert swarm["radius"].iloc[-1] == pytest.approx(np.linalg.norm(last - last.mean(axis=0), axis=1).max(), rel=1e-8)


BAD_TOML = {
    "b_le_a": ("aggregation", {"interaction.b": 0.5}, "interaction.b"),
    "c_le_0": ("aggregation", {"interaction.c": 0.0}, "interaction.c"),
    "unknown_profile": ("foraging-plane", {"profile.kind": "spiral"}, "profile.kind"),
    "unknown_family": ("aggregation", {"interaction.family": "cubic"}, "interaction.family"),
    "thin_layer": ("formation", {"formation.eps": 1e-4}, "formation.eps"),
}


@pytest.mark.parametrize("case", sorted(BAD_TOML))
def test_bad_input_exits_2_one_line(tmp_path, capsys, case):
    name, ov, key = BAD_TOML[case]
    args = ["simulate", name, "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]
    for k, v in ov.items():
        args += ["--set", f"{k}={v}"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"workbench simulate: error: {key}:") and "\n" not in err
    assert not (tmp_path / "o").exists()


def test_expression_profile_and_unknown_variable(tmp_path, capsys):
    """σ(y) as text in y1, y2 (parsed safely, never eval): the quadratic profile written as an
    expression gives the same run; an unknown name is an input error (exit 2, one line)."""
    from workbench.config.scenario import BUILTIN_DIR

    text = (BUILTIN_DIR / "foraging-quadratic.toml").read_text()
    head, _, rest = text.partition("[profile]")
    _, _, tail = rest.partition("[agents]")
    good = head + '[profile]\nkind = "expression"\nsigma = "0.5*((y1 - 6)**2 + (y2 - 4)**2)"\n\n[agents]' + tail
    path = tmp_path / "expr.toml"
    path.write_text(good)
    r_expr = K.simulate(scenario(str(path)))
    r_quad = K.simulate(scenario("foraging-quadratic"))
    np.testing.assert_allclose(r_expr.x, r_quad.x, atol=1e-12)
    bad = tmp_path / "bad.toml"
    bad.write_text(good.replace("(y2 - 4)", "(q - 4)"))
    assert main(["simulate", str(bad), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("workbench simulate: error: profile.sigma: unknown name 'q'") and "\n" not in err
    assert "y1, y2" in err
    assert not (tmp_path / "o").exists()


def test_settings_are_declared_once_with_kinds_as_enums():
    """The classic settings come from their declarations (``systems/classic/settings.py``): the kinds
    and families are enums spelled as in the files, the defaults are the declared ones (the
    formation's gain k derived from (31)), and the measurements are read by name."""
    from workbench.config.scenario import defaults_read, read_scenario
    from workbench.systems.classic import settings as KS

    agg = scenario("aggregation")
    assert agg.kind is K.ClassicKind.AGGREGATION and agg.interaction.family is K.ClassicFamily.GAUSSIAN
    assert scenario("aggregation-unbounded").interaction.family is K.ClassicFamily.LINEAR_UNBOUNDED
    raw, name = read_scenario("formation")
    defaults = defaults_read(raw, lambda tables: K.load(tables, name))
    form = K.load(raw, name)
    mass = form.formation.mass
    k_31 = Bd.sliding_gain_31(min(mass), max(mass), form.formation.f_bar, form.formation.J_bar, form.formation.eta)
    assert defaults["formation.k"] == form.formation.k == pytest.approx(1.05 * max(
        k_31, Bd.sliding_gain(max(mass), form.formation.f_bar, form.formation.J_bar, form.formation.eta)))
    assert defaults["simulation.steady_state_fraction"] == KS.SIMULATION["steady_state_fraction"].default
    assert KS.FORMATION["eps"].default == K.FormationSettings.__dataclass_fields__["eps"].default
    from workbench.errors import InputError

    with pytest.raises(InputError) as e:
        K.load({**raw, "formation": {**raw["formation"], "nonsense": 1}}, name)
    assert "formation.nonsense" in str(e.value) and "shape" in str(e.value)  # the declared keys
    assert K.build(form).outputs.name_out() == ["centre", "e", "s_max", "grad_J_dot", "f_u", "s_norm"]
