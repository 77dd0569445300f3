"""The actuated WMRs fed back from what they do (issue 23): the DFL's η̇ from the robot's speed,
the anti-windup on ξ, the compensator's restart at a re-synchronisation, the camera's speed, the
robots' initial speeds, per-robot disturbances, and the per-robot diagnostics of a run."""

import math

import casadi as ca
import numpy as np
import pytest

from workbench.config.scenario import read_scenario
from workbench.control.lowlevel import dfl_law, reachable_speed
from workbench.errors import InputError
from workbench.models import wmr as wmr_model
from workbench.systems import wmr_swarm as W

KP, KD = (4.0, 4.0), (4.0, 4.0)


def scenario(name="thesis-5.4", **overrides):
    return W.load(*read_scenario(name, overrides))


def _law(q, xi, v_robot, ref, ref_dot, ref_ddot, d=(0.0, 0.0), v_max=math.inf):
    out = dfl_law(ca.DM(q), ca.DM(xi), ca.DM(ref), ca.DM(ref_dot), ca.DM(ref_ddot), kp=KP, kd=KD,
                  v_robot=None if v_robot is None else ca.DM(v_robot), d=ca.DM(d), v_max=v_max)
    return [float(ca.evalf(o)) for o in out]


def test_dfl_feeds_back_the_robot_speed_not_xi():
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = [rng.normal(), rng.normal(), rng.uniform(-3, 3)]
        xi, v_rob = rng.uniform(0.5, 2.0), rng.uniform(-1.0, 1.0)  # the robot lags its command
        ref, ref_dot, ref_ddot, d = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        xi_dot, v, om = _law(q, xi, v_rob, ref, ref_dot, ref_ddot, d)
        c, s = math.cos(q[2]), math.sin(q[2])
        # (172) with η̇ = v_robot (cos θ, sin θ), then (173) dividing by the compensator's ξ
        u = ref_ddot + 4 * (ref - q[:2]) + 4 * (ref_dot - v_rob * np.array([c, s])) + d
        assert xi_dot == pytest.approx(u[0] * c + u[1] * s, rel=1e-12, abs=1e-12)
        assert v == pytest.approx(xi) and om == pytest.approx((u[1] * c - u[0] * s) / xi, rel=1e-12, abs=1e-12)
        # the unicycle (v_robot = None) is the thesis's law: the robot's speed is ξ
        assert _law(q, xi, None, ref, ref_dot, ref_ddot, d) == pytest.approx(_law(q, xi, xi, ref, ref_dot, ref_ddot, d))


def test_anti_windup_holds_xi_at_the_bound():
    q, ref, z2 = [0.0, 0.0, 0.0], [5.0, 0.0], [0.0, 0.0]  # a reference far ahead: ã > 0
    free = _law(q, 3.0, 1.0, ref, z2, z2)[0]
    assert free > 0
    xi_dot, v, _ = _law(q, 2.0, 1.0, ref, z2, z2, v_max=2.0)
    assert xi_dot == 0.0 and v == 2.0  # at the bound, pushed outwards: held
    assert _law(q, 3.0, 1.0, ref, z2, z2, v_max=2.0)[1] == 2.0  # beyond it: the command is clamped
    back = _law(q, 2.0, 1.0, [-5.0, 0.0], z2, z2, v_max=2.0)[0]
    assert back < 0 and back == pytest.approx(_law(q, 2.0, 1.0, [-5.0, 0.0], z2, z2)[0])  # inwards: free


def test_reachable_speed_is_where_157_settles():
    """v_max against (157), ω̇ = a1 U − a2 ω − a3 sgn ω, integrated (RK4) at U_max for 40 s (28 time
    constants), both wheels at once."""
    servo = W.TABLE_9
    a1, a2, a3 = (np.array([servo[f"{a}_R"], servo[f"{a}_L"]]) for a in ("a1", "a2", "a3"))
    f = lambda w: a1 * 2.5 - a2 * w - a3 * np.sign(w)  # noqa: E731
    w, h = np.array([1.0, 1.0]), 0.01
    for _ in range(4000):
        k1 = f(w)
        k2 = f(w + h / 2 * k1)
        k3 = f(w + h / 2 * k2)
        k4 = f(w + h * k3)
        w = w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    speeds = 0.033 * w
    vmax = reachable_speed([servo[k] for k in wmr_model.PARAMETERS], (0.033, 0.033), 2.5)
    assert vmax == pytest.approx(min(speeds), rel=1e-9)
    assert reachable_speed([servo[k] for k in wmr_model.PARAMETERS], (0.033, 0.033), math.inf) == math.inf
    assert scenario(**{"wmr.plant": "actuated"}).wmr.v_max == pytest.approx(vmax)
    assert scenario().wmr.v_max == math.inf  # the unicycle has no limit


def _zdot(b, z, t=0.0):
    return np.asarray(b.system.dynamics(z, np.zeros(12), t, b.system.parameters)).ravel()


def test_actuated_system_feeds_back_the_wheels():
    """ξ̇ = u·(cos θ, sin θ) and u depends on the fed-back speed only through −k_d v (cos θ, sin θ):
    so ξ̇ does not move with ξ, and moves by −k_d Δv when the wheels' speed r (ω_R + ω_L)/2 moves by Δv."""
    sc = scenario(**{"wmr.plant": "actuated"})
    b = W.build(sc)
    lay = b.layout
    z = b.z0.copy()
    s = lay.start(1)
    z[s + 3] = 1.0
    z[s + lay.wheels : s + lay.wheels + 2] = [20.0, 24.0]  # robot speed 0.033 * 22 = 0.726 m/s
    base = _zdot(b, z)[s + 3]
    z2 = z.copy()
    z2[s + 3] = 1.6  # another command, the same robot
    assert _zdot(b, z2)[s + 3] == pytest.approx(base, rel=1e-12)
    z3 = z.copy()
    z3[s + lay.wheels : s + lay.wheels + 2] += 10.0  # the robot 0.33 m/s faster
    assert _zdot(b, z3)[s + 3] - base == pytest.approx(-4.0 * 0.033 * 10.0, rel=1e-9)
    # the kinematic plant: the robot's speed is ξ itself
    bk = W.build(scenario())
    zk = bk.z0.copy()
    sk = bk.layout.start(1)
    zk[sk + 3] = 1.0
    zk2 = zk.copy()
    zk2[sk + 3] = 1.33
    assert _zdot(bk, zk2)[sk + 3] - _zdot(bk, zk)[sk + 3] == pytest.approx(-4.0 * 0.33, rel=1e-9)


def _reset(b, z, t):
    return np.asarray(b.system.reset(z, t, b.system.parameters)).ravel()


def test_resync_restarts_the_compensator_from_the_robot():
    sc = scenario(**{"wmr.plant": "actuated"})
    b = W.build(sc)
    lay, N = b.layout, 2 * sc.M
    z = b.z0.copy()
    for i in range(sc.M):
        s = lay.start(i)
        z[s + 2] = 0.3 * i
        z[s + 3] = 9.0 if i % 2 else 2.0  # wound up (above v_max) or not
        z[s + lay.wheels : s + lay.wheels + 2] = [10.0 + i, 14.0 + i]
    between = _reset(b, z, 0.5)
    for i in range(sc.M):  # every step: ξ clamped to ±v_max (the anti-windup), nothing else
        s = lay.start(i)
        assert between[s + 3] == pytest.approx(min(z[s + 3], b.v_max))
    at = _reset(b, z, 1.0)
    for i in range(sc.M):
        s = lay.start(i)
        speed = 0.033 * (z[s + lay.wheels] + z[s + lay.wheels + 1]) / 2
        assert at[s + 3] == pytest.approx(speed)  # the compensator restarts from the robot's speed
        th = z[s + 2]
        assert at[N + 2 * i : N + 2 * i + 2] == pytest.approx([speed * math.cos(th), speed * math.sin(th)])


def test_camera_speed_is_the_difference_of_two_frames():
    sc = scenario(**{"wmr.plant": "actuated", "camera.rate": 25.0, "camera.noise": 0.0, "camera.noise_heading": 0.0})
    b = W.build(sc)
    lay = b.layout
    s, f = lay.start(0), lay.start(0) + lay.frame
    z0 = b.z0
    speed0 = W.initial_speed(sc, 0)
    r0 = _reset(b, z0, 0.0)  # the first frame sees the robot's initial speed
    assert r0[f + 2] == pytest.approx(speed0, rel=1e-12)
    z = r0.copy()
    th = 0.7
    z[s : s + 3] = [z[f] + 0.02, z[f + 1] + 0.01, th]  # moved since the last frame
    r = _reset(b, z, 0.04)
    assert r[f + 2] == pytest.approx((0.02 * math.cos(th) + 0.01 * math.sin(th)) * 25.0)
    assert r[f : f + 2] == pytest.approx(z[s : s + 2])
    held = _reset(b, r, 0.05)  # between frames: held
    assert held[f + 2] == r[f + 2]
    # the controller feeds back v̂, not the wheels: ξ̇ moves by −k_d Δv̂
    z4 = held.copy()
    z4[f + 2] += 0.1
    assert _zdot(b, z4)[s + 3] - _zdot(b, held)[s + 3] == pytest.approx(-0.4, rel=1e-9)


def test_initial_speeds_are_the_robots():
    sc = scenario(**{"wmr.plant": "actuated"})
    b = W.build(sc)
    lay = b.layout
    v0 = np.linalg.norm(np.asarray(sc.swarm.agents.v0, float), axis=1)  # 2.83 ... 11.3 m/s
    for i in range(sc.M):
        s = lay.start(i)
        speed = min(v0[i], b.v_max)
        assert b.z0[s + lay.wheels : s + lay.wheels + 2] == pytest.approx([speed / 0.033] * 2)
        assert b.z0[s + 3] == pytest.approx(speed)
    on = W.starts_on_reference(sc, b.z0, lay)
    assert on == (False, True, False, True, False, False)  # WMR 1 at (176); 3, 5, 6 too fast for the servos
    rest = W.build(scenario(**{"wmr.plant": "actuated", "wmr.initial_speed": "rest"}))
    for i in range(sc.M):
        s = lay.start(i)
        assert rest.z0[s + lay.wheels : s + lay.wheels + 2] == pytest.approx([0.0, 0.0])
        assert rest.z0[s + 3] == sc.lowlevel.xi_min
    kin = W.build(scenario())
    assert W.starts_on_reference(scenario(), kin.z0, kin.layout) == (False, True, True, True, True, True)


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_per_robot_disturbances():
    pairs = [[f"{0.5 + i}*sin(2*t + {i})", "0"] for i in range(6)]
    sc = scenario(**{"wmr.disturbance": pairs})
    assert sc.wmr.disturbance_of(3)[0](0.25) == pytest.approx(3.5 * math.sin(0.5 + 3))
    assert sc.wmr.disturbance_of(3)[1](0.25) == 0.0
    assert scenario().wmr.disturbance_of(4)[0](0.25) == pytest.approx(math.sin(0.5))  # common
    for bad in (pairs[:5], [p + ["0"] for p in pairs]):
        with pytest.raises(InputError) as exc:
            scenario(**{"wmr.disturbance": bad})
        assert exc.value.key == "wmr.disturbance"
    # they act: robot 4's ξ̇ differs from a common-disturbance system's by its own d·(cos θ, sin θ)
    b, b0 = W.build(sc), W.build(scenario(**{"wmr.disturbance": ["0", "0"]}))
    s = b.layout.start(3)
    th = b.z0[s + 2]
    diff = _zdot(b, b.z0, 0.25)[s + 3] - _zdot(b0, b0.z0, 0.25)[s + 3]
    assert diff == pytest.approx(3.5 * math.sin(3.5) * math.cos(th), rel=1e-9)


def test_summary_names_windows_and_per_robot_diagnostics():
    sc = scenario("thesis-5.2", **{"wmr.plant": "actuated", "t_final": 0.4, "allocation.method": "pinv",
                                   "allocation.u_max": math.inf})
    r = W.simulate(sc)
    w = r.summary()["wmr"]
    assert w["error_window"] == "steady: t >= 0.1 s"
    tr = w["tracking"]
    assert (tr["whole_run"]["t_from"], tr["steady"]["t_from"]) == (0.0, pytest.approx(0.1))
    err = r.wmr.error
    assert tr["whole_run"]["rms_error"] == pytest.approx(np.sqrt(np.mean(err**2, axis=0)).tolist(), rel=1e-12)
    assert w["rms_error"] == tr["steady"]["rms_error"]
    keys = {"wmr", "starts_on_reference", "voltage_limit_share", "guard_activations", "max_xi_speed_gap",
            "rms_error_whole_run", "rms_error_steady", "max_error_whole_run", "closest_approach", "closest_to",
            "t_closest"}
    diag = w["diagnostics"]
    assert [d["wmr"] for d in diag] == [1, 2, 3, 4, 5, 6] and all(set(d) == keys for d in diag)
    assert all(0.0 <= d["voltage_limit_share"] <= 1.0 for d in diag)
    gap = np.abs(r.wmr.xi - r.wmr.v).max(axis=0)
    assert [d["max_xi_speed_gap"] for d in diag] == pytest.approx(gap.tolist())
    # the robots' own closest approach: each robot's is at least the run's, and the run's is some robot's
    overall = w["safety"]["min_distance"]
    assert min(d["closest_approach"] for d in diag) == pytest.approx(overall)
    assert all(d["closest_approach"] >= overall - 1e-12 for d in diag)
    assert sum(d["guard_activations"] for d in diag) == w["singularity_resets"]
    frame = r.wmr.frame()
    assert {"xi", "v_feedback", "guard_activations", "time_at_voltage_limit"} <= set(frame.columns)
    last = frame[frame["t"] == frame["t"].max()]
    assert np.minimum(1.0, last["time_at_voltage_limit"].to_numpy() / 0.4) == pytest.approx(
        [d["voltage_limit_share"] for d in diag], rel=1e-12)
