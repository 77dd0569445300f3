"""The two-layer system of Chapter 5: scenarios, re-synchronisation (Section 5.3), the camera,
ideal servos (156) -> (165), and the CLI's outputs and bad-input errors."""

import json
import math

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.config.scenario import read_scenario
from workbench.models import wmr as wmr_model
from workbench.systems import wmr_swarm as W


def scenario(name="thesis-5.4", **overrides):
    raw, nm = read_scenario(name, overrides)
    return W.load(raw, nm)


def test_scenarios_hold_the_thesis_numbers():
    s2, s4 = scenario("thesis-5.2"), scenario("thesis-5.4")
    assert s2.swarm.interaction.parameters == {"A": 2.0, "B": 2.0}  # Table 11
    assert s2.swarm.allocation.u_max == 25.0 and s4.swarm.allocation.u_max == 50.0  # Tables 13, 15
    assert s4.swarm.sliding.eta_c == 5.0 and s4.swarm.sliding.eps_T == 0.6  # Table 14
    assert s4.swarm.targets.temperature(0.0) == 10.0  # (179)
    assert not s2.sync.enabled and s4.sync.T_swarm == 1.0
    assert s2.wmr.initial_pose == ((2.0, 3.0, 0.52),)  # (176)
    assert s4.wmr.disturbance[0](0.3) == pytest.approx(math.sin(0.6))


def _reset_at(built, z, t):
    return np.asarray(built.system.reset(z, t, built.system.parameters)).ravel()


def test_initial_state_and_resynchronisation():
    sc = scenario("thesis-5.4")
    b = W.build(sc)
    lay = b.layout
    z0 = b.z0
    # WMR 1 at (176); WMR 2 at member 2's x0 heading along v0 = (1, 1); ξ0 = |v0|
    assert z0[lay.start(0) : lay.start(0) + 4] == pytest.approx([2.0, 3.0, 0.52, math.sqrt(8)])
    assert z0[lay.start(1) : lay.start(1) + 4] == pytest.approx([5.0, 5.0, math.pi / 4, math.sqrt(2)])
    rng = np.random.default_rng(1)
    z = z0.copy()
    for i in range(sc.M):
        s = lay.start(i)
        z[s : s + 4] = [rng.normal(), rng.normal(), rng.uniform(-3, 3), rng.uniform(0.5, 2)]
    N = 2 * sc.M
    assert _reset_at(b, z, 0.0)[: 2 * N] == pytest.approx(z[: 2 * N])  # no sync at t = 0 (step 1)
    assert _reset_at(b, z, 0.5)[: 2 * N] == pytest.approx(z[: 2 * N])  # nor between syncs
    for t_sync in (1.0, 3.0):
        r = _reset_at(b, z, t_sync)  # steps 3-4: members := WMRs (positions, v (cos θ, sin θ))
        for i in range(sc.M):
            s = lay.start(i)
            x, y, th, xi = z[s : s + 4]
            assert r[2 * i : 2 * i + 2] == pytest.approx([x, y])
            assert r[N + 2 * i : N + 2 * i + 2] == pytest.approx([xi * math.cos(th), xi * math.sin(th)])
        assert r[N * 2 :] == pytest.approx(z[N * 2 :])  # the WMRs are not touched


def test_guard_178_in_the_reset_counts():
    b = W.build(scenario("thesis-5.2"))
    z = b.z0.copy()
    s = b.layout.start(2)
    z[s + 3] = -0.004
    r = _reset_at(b, z, 0.123)
    assert r[s + 3] == -0.01 and r[b.layout.counter(2)] == 1 and r[b.layout.counter(1)] == 0
    z[s + 3] = 0.0
    assert _reset_at(b, z, 0.123)[s + 3] == 0.01


@pytest.mark.slow  # two camera runs (~3 s)
def test_camera_noise_is_seeded_gaussian_and_held():
    sc = scenario("thesis-5.4", **{"camera.rate": 25.0, "camera.noise": 0.02, "camera.noise_heading": 0.05})
    b = W.build(sc)
    lay = b.layout
    m = lay.measured
    z = b.z0.copy()
    samples = []
    for f in range(2000):  # frames at k = 40 f
        z = _reset_at(b, z, 0.04 * f)
        s = lay.start(0)
        samples.append(z[s + m : s + m + 3] - z[s : s + 3])
        held = _reset_at(b, z, 0.04 * f + 0.013)  # between frames: held
        assert held[s + m : s + m + 3] == pytest.approx(z[s + m : s + m + 3])
    e = np.array(samples)
    assert (np.abs(e.mean(axis=0)) < 4 * np.array([0.02, 0.02, 0.05]) / math.sqrt(len(e))).all()
    assert e.std(axis=0) == pytest.approx([0.02, 0.02, 0.05], rel=0.06)
    assert abs(np.corrcoef(e[:-1, 0], e[1:, 0])[0, 1]) < 0.08  # no frame-to-frame correlation
    b2 = W.build(sc)
    assert _reset_at(b2, b2.z0, 0.0) == pytest.approx(_reset_at(b, b.z0, 0.0))  # seeded
    b3 = W.build(scenario("thesis-5.4", **{"camera.rate": 25.0, "camera.seed": 7}))
    assert not np.allclose(_reset_at(b3, b3.z0, 0.0)[lay.start(0) + m], _reset_at(b, b.z0, 0.0)[lay.start(0) + m])


def test_reported_error_is_of_the_true_pose():
    b = W.build(scenario("thesis-5.4", **{"camera.rate": 25.0}))
    lay = b.layout
    z = b.z0.copy()
    s = lay.start(0)
    z[s + lay.measured : s + lay.measured + 2] += [0.3, -0.4]  # the camera is off by 0.5 m
    out = b.wmr_outputs(z=z, u=np.zeros(12), t=0.0, p=b.system.parameters)
    ref = np.asarray(out["ref"])[:, 0]
    assert float(np.asarray(out["error"])[0, 0]) == pytest.approx(np.linalg.norm(ref - z[s : s + 2]))


def _final_poses(sc, t_final):
    loop = W.WmrSwarmLoop(sc)
    r = loop.run(t_final=t_final)
    assert r.completed
    return r.wmr.pose[-1]


@pytest.mark.slow  # two WMR runs (~2 s)
def test_ideal_servos_reduce_to_the_kinematic_model():
    base = {"allocation.method": "pinv", "simulation.dt": 2e-4, "simulation.t_final": 0.3}
    kin = _final_poses(scenario("thesis-5.2", **base), 0.3)
    errs = []
    for k_w in (400.0, 4000.0):
        act = scenario("thesis-5.2", **base, **{"wmr.plant": "actuated", "wmr.speed_gain": k_w,
                                               "wmr.voltage_limit": math.inf})
        errs.append(np.abs(_final_poses(act, 0.3) - kin).max())
    # the wheel loop's lag is 1/(a2 + k_w): the gap shrinks in proportion
    assert errs[1] < errs[0] / 5 and errs[1] < 2e-3


def _cli(args, capsys):
    code = main(["simulate", *args, "--quiet"])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_cli_writes_wmr_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = _cli(["thesis-5.4", "--out", str(out), "--set", "t_final=0.4", "--set", "allocation.method=pinv",
                              "--set", "allocation.u_max=inf",  # (145) applies no bound: the file's ±25 must go
                              "--plant", "actuated", "--no-plots"], capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["wmr"]["rms_error"]) == 6 and len(summary["wmr"]["max_error"]) == 6
    assert summary["wmr"]["singularity_resets"] >= 0 and summary["wmr"]["plant"] == "actuated"
    head = (out / "wmr.csv").read_text().splitlines()[0].split(",")
    assert head == ["t", "agent", "x", "y", "theta", "v", "omega", "x_ref", "y_ref", "error", "omega_R", "omega_L",
                    "U_R", "U_L", "xi", "v_feedback", "guard_activations", "time_at_voltage_limit"]
    assert (out / "swarm.csv").is_file() and (out / "agents.csv").is_file()


@pytest.mark.parametrize("args, key", [
    (["--set", "T_swarm=0"], "sync.T_swarm"),
    (["--set", "T_swarm=-1"], "sync.T_swarm"),
    (["--set", "T_swarm=0.0015"], "sync.T_swarm"),
    (["--set", "wmr.wheel_radius_right=0"], "wmr.wheel_radius_right"),
    (["--set", "wmr.wheel_radius_left=-0.03"], "wmr.wheel_radius_left"),
    (["--set", "wmr.axle_length=0"], "wmr.axle_length"),
    (["--camera", "25"], "--camera"),
    (["--camera", "7,0.01"], "camera.rate"),  # 1/7 s is not a multiple of dt
    (["--low-level", "pid"], None),  # argparse
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, key):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) if key is None else _nothing():
        code, _, err = _cli(["thesis-5.4", "--out", str(out), *args], capsys)
        assert code == 2 and err.count("\n") == 1 and err.startswith("workbench simulate: error: " + key)
    assert not out.exists()


def test_servo_params_file_errors(tmp_path, capsys):
    out = tmp_path / "never"
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    servo = tmp_path / "servo.json"
    servo.write_text(json.dumps({"model": "servo", "parameters": {"a1": {"value": 20.0}, "a2": {"value": 1.0},
                                                                   "a3": {"value": 0.1}}}))
    for f, words in ((bad, "not valid JSON"), (servo, "a WMR model"), (tmp_path / "missing.json", "no such file")):
        code, _, err = _cli(["thesis-5.4", "--out", str(out), "--servo-params", str(f), "--plant", "actuated"], capsys)
        assert code == 2 and err.count("\n") == 1 and words in err, err
    assert not out.exists()


def test_servo_params_from_identify_json(tmp_path):
    doc = {"model": "wmr", "parameters": {k: {"value": v * 1.1} for k, v in W.TABLE_9.items()}}
    f = tmp_path / "wmr.json"
    f.write_text(json.dumps(doc))
    sc = scenario("thesis-5.4", **{"wmr.servo_params": str(f), "wmr.plant": "actuated"})
    assert sc.wmr.servo == pytest.approx(tuple(1.1 * W.TABLE_9[k] for k in wmr_model.PARAMETERS))


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_energetic_swarm_refuses_wmr_options(tmp_path, capsys):
    code, _, err = _cli(["thesis-3.4", "--out", str(tmp_path / "x"), "--plant", "actuated"], capsys)
    assert code == 2 and "only for wmr-swarm" in err
