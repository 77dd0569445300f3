"""Issue 25 (hardening, round 2): scenario settings, ``--set``, expressions, the options of
``workbench simulate`` per scenario kind, and the memory estimate for large M.

Every refused case must exit 2 with one line naming the key or option, no traceback, and write
nothing: no ``--out`` folder and no ``runs/`` in the working directory (each test runs in its own
empty working directory).  Only the few accepted cases run a closed loop, over 2 ms.
"""

import math

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.config import limits
from workbench.config.expressions import TimeExpression
from workbench.config.scenario import BUILTIN_DIR, load_scenario, parse_set_options, read_scenario
from workbench.errors import InputError
from workbench.systems import SIMULATE_OPTIONS, kind_module

BIG = "1" * 300  # a 300-digit integer (1.1e299: within float range, far outside 64 bits)
HUGE = "9" * 400  # beyond float range
CH2 = ("aggregation", "formation", "foraging-plane")
WMR = ("thesis-5.2", "thesis-5.4")


@pytest.fixture
def refused(tmp_path, monkeypatch, capsys):
    """``refused(*argv, key=...)``: simulate ARGV exits 2 with one line naming ``key``, writes nothing."""
    monkeypatch.chdir(tmp_path)

    def check(*argv, key, words=()):
        out = tmp_path / "out"
        try:
            code = main(["simulate", *argv, "--out", str(out), "--quiet", "--no-plots"])
        except SystemExit as exc:  # argparse
            code = exc.code
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert code == 2, captured.err
        assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
        assert f": {key}: " in lines[0] or lines[0].split("error: ", 1)[-1].startswith(f"{key}:"), lines[0]
        for w in words:
            assert w in lines[0], lines[0]
        assert not out.exists(), "an output folder was written"
        assert sorted(p.name for p in tmp_path.iterdir()) == [], "something was written in the working folder"
        return lines[0]

    return check


def _file(tmp_path, name, text):
    path = tmp_path.parent / f"{tmp_path.name}-{name}"  # outside the working folder, which must stay empty
    path.write_text(text, encoding="utf-8")
    return str(path)


def _builtin_text(name):
    return (BUILTIN_DIR / f"{name}.toml").read_text(encoding="utf-8")


# ----------------------------------------------------------------------------- 1. huge integers
@pytest.mark.parametrize("item, key", [
    (f"T_des={BIG}", "targets.T_des"),
    (f"T_des={HUGE}", "targets.T_des"),
    (f"J_des=-{BIG}", "targets.J_des"),
    (f"dt={BIG}", "simulation.dt"),
    (f"agents.m=[1, 1, 1, 1, 1, {BIG}]", "agents.m[6]"),
    (f"allocation.weights=[[{BIG}]]", "allocation.weights[1][1]"),
    (f"interaction.A={BIG}", "interaction.A"),
    ("T_des=" + "9" * 5000, "targets.T_des"),  # past Python's int-string limit: kept as text, an expression
    (f"T_des={BIG}*t+1", "targets.T_des"),  # in an expression
])
def test_huge_integer_in_set(refused, item, key):
    refused("--set", item, "--set", "t_final=0.01", key=key)


def test_huge_integer_in_set_of_other_kinds(refused):
    refused("aggregation", "--set", f"interaction.a={BIG}", key="interaction.a")
    refused("thesis-5.2", "--set", f"wmr.axle_length={BIG}", key="wmr.axle_length")
    refused("thesis-5.2", "--set", f"camera.seed={2**64}", key="camera.seed")


@pytest.mark.parametrize("old, new, key", [
    ("A = 0.2", f"A = {BIG}", "interaction.A"),
    ("t_final = 20.0", f"t_final = {BIG}", "simulation.t_final"),
    ("A = 0.2", "A = " + "9" * 5000, None),  # the reader refuses it: the file is named
])
def test_huge_integer_in_toml(refused, tmp_path, old, new, key):
    text = _builtin_text("thesis-3.4")
    assert old in text
    path = _file(tmp_path, "s.toml", text.replace(old, new, 1))
    refused(path, key=key or path)


def test_huge_integer_library_paths():
    """The library paths refuse them too (InputError, never OverflowError)."""
    with pytest.raises(InputError) as e:
        TimeExpression.of(10**400, "targets.T_des")
    assert e.value.key == "targets.T_des"
    with pytest.raises(InputError) as e:
        parse_set_options([f"T_des={HUGE}"])
    assert e.value.key == "targets.T_des"
    raw, _ = read_scenario("aggregation")
    raw["interaction"]["a"] = 10**300
    with pytest.raises(InputError) as e:
        kind_module("aggregation").load(raw, "x")
    assert e.value.key == "interaction.a"
    # the largest accepted: a seed of 2**64 - 1
    assert load_scenario("swarm-1000", {"agents.seed": 2**64 - 1, "agents.count": 50, "t_final": 0.01}).M == 50


# ----------------------------------------------------------------------------- 2. wrong-typed strings
@pytest.mark.parametrize("scenario, old, new, key", [
    ("thesis-3.4", 'family = "inverse-power"', "family = [nan, nan]", "interaction.family"),
    ("thesis-3.4", 'family = "inverse-power"', "family = {a = 1}", "interaction.family"),
    ("thesis-3.4", 'switching = "sat"', "switching = [1]", "sliding.switching"),
    ("thesis-3.4", 'name = "thesis-3.4"', "name = [1, 2]", "name"),
    ("aggregation", 'family = "gaussian"', "family = [nan, nan]", "interaction.family"),
    ("aggregation", 'name = "aggregation"', "name = {x = 1}", "name"),
    ("aggregation", 'kind = "aggregation"', "kind = [1]", "kind"),
    ("foraging-plane", 'kind = "plane"', "kind = [nan]", "profile.kind"),
    ("thesis-5.2", 'plant = "kinematic"', "plant = [1]", "wmr.plant"),
    ("thesis-5.2", 'servo_params = ""', "servo_params = [1]", "wmr.servo_params"),
    ("thesis-5.2", 'controller = "dfl"', "controller = {a = 1}", "lowlevel.controller"),
    ("thesis-5.2", 'gains = "direct"', "gains = [nan]", "lowlevel.gains"),
])
def test_array_or_table_where_a_string_belongs(refused, tmp_path, scenario, old, new, key):
    text = _builtin_text(scenario)
    assert old in text, old
    path = _file(tmp_path, "s.toml", text.replace(old, new, 1))
    refused(path, "--set", "t_final=0.01", key=key)


def test_wrong_typed_strings_through_set(refused):
    refused("--set", "interaction.family=[nan, nan]", key="interaction.family")
    refused("aggregation", "--set", "interaction.family={a = 1}", key="interaction.family")
    refused("thesis-5.2", "--set", "wmr.servo_params=[1]", key="wmr.servo_params")


# ----------------------------------------------------------------------------- 3. expressions
@pytest.mark.parametrize("item, key, words", [
    ("T_des=max(log(t-30), 1)", "targets.T_des", ("log(t - 30)", "t = 0")),
    ("T_des=min(acos(t+5), 5) + 6", "targets.T_des", ("acos(t + 5)", "t = 0")),
    ("T_des=max(sqrt(0.005 - t), 1)", "targets.T_des", ("sqrt(0.005 - t)", "t = 0.006")),  # the first step time
    ("T_des=0*log(t-30) + 5", "targets.T_des", ("log(t - 30)",)),  # CasADi would simplify 0*x away
    ("J_des=max(1, log(t - 1)) + 4", "targets.J_des", ("log(t - 1)",)),
    ("T_des=sqrt(t)+1", "targets.T_des", ("derivative", "t = 0")),  # T_des' infinite at t = 0
    ("J_des=5 + (t - 0.003)**1.5", "targets.J_des", ("t = 0",)),  # (negative)**1.5 before t = 0.003
    ("J_des=5 + abs(t - 0.004)", "targets.J_des", ()),  # J'' of |.| is finite (0) a.e.; accepted below instead
])
def test_domain_errors_inside_min_max_are_errors(refused, item, key, words):
    if item == "J_des=5 + abs(t - 0.004)":
        load_scenario("thesis-3.4", parse_set_options([item, "t_final=0.01"]))  # defined everywhere: accepted
        return
    refused("--set", item, "--set", "t_final=0.01", key=key, words=words)


def test_centre_and_disturbance_subexpressions(refused):
    refused("--set", 'targets.centre=["max(log(t-30), 1)", "0"]', "--set", "t_final=0.01",
            key="targets.centre[1]", words=("log(t - 30)",))
    refused("--set", 'targets.centre=["sqrt(t)", "0"]', "--set", "t_final=0.01", key="targets.centre[1]",
            words=("derivative",))
    refused("--set", 'agents.disturbance=["min(acos(t+5), 1)", "0"]', "--set", "t_final=0.01",
            key="agents.disturbance[1][1]", words=("acos(t + 5)",))
    refused("thesis-5.2", "--set", "T_des=max(log(t-30), 1)", "--set", "t_final=0.01", key="targets.T_des")


def test_functions_outside_the_whitelist():
    """fmin, fmax and if_else are not expression functions (min and max are): unknown, named."""
    for text in ("fmin(t, 1)", "fmax(log(t-30), 1)", "if_else(t, 1, log(t - 30))"):
        with pytest.raises(InputError) as e:
            TimeExpression(text, "targets.T_des")
        assert e.value.key == "targets.T_des" and "unknown function" in e.value.message


def test_subexpression_check_names_the_first_step_time():
    t = np.arange(0, 11) * 1e-3
    e = TimeExpression("max(1, sqrt(0.0042 - t))", "k")
    with pytest.raises(InputError, match=r"sqrt\(0.0042 - t\).*t = 0.005"):
        e.check_finite(t=t)
    TimeExpression("max(1, sqrt(0.02 - t))", "k").check_finite(t=t)  # defined on every step: accepted
    with pytest.raises(InputError, match=r"second derivative.*t = 0\b"):
        TimeExpression("t**1.5", "k").check_derivatives(2, t=t)
    TimeExpression("t**1.5", "k").check_derivatives(1, t=t)  # 1.5 t^0.5 is finite at 0


# ----------------------------------------------------------------------------- 4. options per kind
def test_every_kind_declares_its_options():
    from workbench.cli.simulate import KIND_OPTIONS, TWINS
    from workbench.systems import KINDS

    assert set(SIMULATE_OPTIONS) == {"energetic-swarm", *KINDS}
    for options in SIMULATE_OPTIONS.values():
        assert set(options) <= set(KIND_OPTIONS)
    assert set(TWINS) - {"--jit", "--no-jit"} <= set(KIND_OPTIONS)  # how the step runs: every kind


@pytest.mark.parametrize("scenario", CH2)
@pytest.mark.parametrize("option", [("--u-max", "5"), ("--allocation", "saturated"), ("--allocation", "pinv"),
                                    ("--u-max-transient", "5"), ("--plant", "kinematic"), ("--low-level", "io"),
                                    ("--camera", "25,0.1"), ("--animate",)])
def test_chapter2_kinds_refuse_options_that_do_not_apply(refused, scenario, option):
    refused(scenario, *option, "--set", "t_final=0.01", key=option[0], words=("does not apply",))


def test_servo_params_refused_where_there_are_no_servos(refused, tmp_path):
    f = _file(tmp_path, "servo.json", '{"model": "wmr", "parameters": {}}')
    refused("aggregation", "--servo-params", f, key="--servo-params", words=("does not apply",))
    refused("thesis-3.4", "--servo-params", f, key="--servo-params", words=("only for wmr-swarm",))
    for scenario in WMR:  # both built-ins are kinematic
        refused(scenario, "--plant", "kinematic", "--servo-params", f, key="--servo-params", words=("kinematic",))
        refused(scenario, "--servo-params", f, key="--servo-params", words=("kinematic",))
        refused(scenario, "--set", f"wmr.servo_params={f}", key="wmr.servo_params", words=("kinematic",))


@pytest.mark.parametrize("scenario", CH2)
@pytest.mark.parametrize("value", ["2.5", "0", "-1", "1e9", "nan", '"2"', "true"])
def test_chapter2_dimension_is_a_small_whole_number(refused, scenario, value):
    refused(scenario, "--set", f"dimension={value}", "--set", "t_final=0.01", key="dimension")


@pytest.mark.parametrize("scenario", ("thesis-3.4", *WMR))
@pytest.mark.parametrize("option, value, words", [
    ("--u-max", "-5", ("> 0",)), ("--u-max", "0", ("> 0",)), ("--u-max", "nan", ("nan",)),
    ("--u-max", "inf", ("finite", "--allocation pinv")), ("--u-max", "1e400", ("finite",)),
    ("--u-max", "1e7", ("cap",)), ("--u-max-transient", "-1", ("> 0",)), ("--u-max-transient", "inf", ("finite",)),
])
def test_bounds(refused, scenario, option, value, words):
    refused(scenario, option, value, "--set", "t_final=0.01", key=option, words=words)


@pytest.mark.parametrize("scenario", ("thesis-3.4", *WMR))
@pytest.mark.parametrize("item, key", [("u_max=-5", "allocation.u_max"), ("u_max=1e7", "allocation.u_max"),
                                       ("allocation.u_max_transient=1e9", "allocation.u_max_transient")])
def test_bounds_through_set(refused, scenario, item, key):
    refused(scenario, "--set", item, "--set", "allocation=saturated", "--set", "allocation.t_transient=0.005",
            "--set", "t_final=0.01", key=key)


def test_box_needs_u_min_below_u_max(refused):
    refused("--set", "allocation=saturated", "--set", "u_max=2", "--set", "u_min=2", "--set", "t_final=0.01",
            key="allocation.u_min", words=("u_min < u_max",))
    refused("--set", "allocation=saturated", "--set", "u_max=2", "--set", "u_min=-1e7", "--set", "t_final=0.01",
            key="allocation.u_min", words=("cap",))


@pytest.mark.parametrize("scenario, argv, option", [
    ("thesis-3.4", ("--u-max", "5", "--set", "u_max=10"), "--u-max"),
    ("thesis-5.2", ("--u-max", "5", "--set", "allocation.u_max=10"), "--u-max"),
    ("thesis-3.4", ("--allocation", "saturated", "--set", "allocation=pinv"), "--allocation"),
    ("thesis-3.4", ("--u-max-transient", "50", "--set", "allocation.u_max_transient=60", "--u-max", "5"),
     "--u-max-transient"),
    ("thesis-3.4", ("--u-max-transient", "50", "--t-transient", "0.004", "--set", "allocation.t_transient=0.005",
                    "--u-max", "5"), "--t-transient"),
    ("thesis-3.4", ("--jit", "--set", "simulation.compile=none"), "--jit"),
    ("thesis-5.2", ("--plant", "actuated", "--set", "wmr.plant=kinematic"), "--plant"),
    ("thesis-5.4", ("--low-level", "io", "--set", "lowlevel.controller=dfl"), "--low-level"),
    ("thesis-5.2", ("--camera", "25,0.1", "--set", "camera.rate=10"), "--camera"),
])
def test_option_and_set_twin_contradict(refused, scenario, argv, option):
    refused(scenario, *argv, "--set", "t_final=0.01", key=option, words=("contradicts",))


def test_a_later_error_on_an_option_value_names_the_option(refused):
    refused("--u-max", "5", "--u-max-transient", "50", "--t-transient", "100", "--set", "t_final=0.01",
            key="--t-transient", words=("after t_final",))
    refused("thesis-5.2", "--u-max", "5", "--set", "allocation=pinv", "--set", "t_final=0.01", key="--u-max",
            words=("pseudo-inverse",))


def test_agreeing_twins_run(tmp_path, monkeypatch, capsys):
    """An option and its --set twin with the same value do not contradict each other."""
    monkeypatch.chdir(tmp_path)
    code = main(["simulate", "--u-max", "30", "--set", "u_max=30", "--set", "t_final=0.002", "--set",
                 "output_every=1", "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    capsys.readouterr()
    assert code == 0 and (tmp_path / "o" / "summary.json").is_file()


@pytest.mark.parametrize("scenario, item, key", [
    ("swarm-1000", "J_des=cos(t)", "targets.J_des"),  # cos < 0 from t = pi/2 on
    ("thesis-3.4", "J_des=cos(t)", "targets.J_des"),
    ("thesis-5.2", "J_des=cos(t)", "targets.J_des"),
    ("thesis-5.4", "T_des=cos(t)", "targets.T_des"),
    ("swarm-1000", "T_des=0", "targets.T_des"),
    ("thesis-3.4", "T_des=-1", "targets.T_des"),
])
def test_targets_positive_at_every_step(refused, scenario, item, key):
    line = refused(scenario, "--set", item, "--set", "t_final=2", key=key, words=("> 0",))
    if "cos" in item:
        assert "t = 1.571" in line  # the first step time with cos(t) <= 0 (dt = 1e-3)


def test_swarm_1000_j_des_cos_t_over_its_own_horizon_is_positive():
    """The issue's case ran because swarm-1000 runs 1 s and cos(t) > 0 on [0, 1]: a valid target."""
    s = load_scenario("swarm-1000", {"J_des": "cos(t)", "agents.count": 50})
    assert s.simulation.t_final == 1.0 and math.cos(1.0) > 0


# ----------------------------------------------------------------------------- 5. large M
def test_large_swarm_refused_before_building(refused):
    """The issue's command: 20 000 agents in swarm-1000's disc (20 times its density) have up to
    about 480 others within r_c = 3, more than the lists' capacity K = 128: refused from the initial
    state's counts, before anything is built (the command takes a few seconds and about 0.1 GB)."""
    line = refused("swarm-1000", "--set", "agents.count=20000", "--set", "t_final=0.01",
                   key="interaction.max_neighbours", words=("more than 128",))
    assert int(line.split(" has ")[1].split()[0]) > 96


def _same_density(M):
    """swarm-1000's density (1000 agents in a disc of radius 15) at M agents, J_des = M R² / 4."""
    radius = 15.0 * math.sqrt(M / 1000)
    return {"agents.count": M, "agents.x0.disc.radius": radius, "J_des": M * radius**2 / 4, "t_final": 0.01}


def test_large_swarm_at_its_density_is_within_the_budget():
    """At swarm-1000's density the memory is linear in M (neighbour lists, the diagonal W):
    20 000 agents are accepted by the estimate under the 4 GiB budget (measured: 1.55 GB peak,
    89 s for t_final = 0.01 on this machine; benchmarks/ and the issue note), and the estimate is
    linear in M: the neighbour part at 2M is twice that at M."""
    scenario = load_scenario("swarm-1000", _same_density(20000))
    assert scenario.M == 20000
    parts = [limits.swarm_memory_parts(M, 2, all_pairs=False, neighbours=96, reference_qp=False, full_weights=False)
             for M in (10000, 20000)]
    assert all(len(p) == 1 for p in parts)
    (small,), (large,) = (p.values() for p in parts)
    assert large == 2 * small


@pytest.mark.slow
def test_large_swarm_peak_memory_is_under_its_estimate(tmp_path):
    """A real run at M = 2000 (neighbour lists, pinv) in a subprocess: its peak RSS is under the
    estimate that admits it (so the estimate refuses only what would not fit)."""
    import subprocess
    import sys

    M = 2000
    overrides = _same_density(M) | {"output_every": 10}
    sets = [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]
    code = ("import resource, sys; from workbench.cli.main import main; "
            f"c = main(['simulate', 'swarm-1000', *{sets!r}, '--no-plots', '--quiet', '--out', {str(tmp_path / 'run')!r}]); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024); sys.exit(c)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    peak = int(out.stdout.strip().splitlines()[-1])
    parts = limits.swarm_memory_parts(M, 2, all_pairs=False, neighbours=96, reference_qp=False, full_weights=False)
    sim = load_scenario("swarm-1000", overrides).simulation
    estimate = limits._BASELINE_BYTES + sum(parts.values()) + limits.run_memory_bytes(sim.n_steps, 10, M, 2)
    assert peak <= estimate, (peak, estimate)


def test_large_all_pairs_swarm_refused(refused, tmp_path):
    text = "\n".join(line for line in _builtin_text("swarm-1000").splitlines()
                     if not line.startswith(("cutoff", "max_neighbours")))
    path = _file(tmp_path, "allpairs.toml", text)
    refused(path, "--set", "agents.count=20000", "--set", "t_final=0.01", key="agents.count", words=("all-pairs",))
    refused(path, "--set", "agents.count=5000", "--set", "t_final=0.01", key="agents.count")


def test_memory_budget_env(monkeypatch):
    monkeypatch.setenv(limits.MEMORY_ENV, "64G")
    assert limits.memory_limit() == 64 * 1024**3
    assert load_scenario("swarm-1000", {"agents.count": 20000, "t_final": 0.01}).M == 20000
    for bad in ("lots", "-5", "0", "1e3"):
        monkeypatch.setenv(limits.MEMORY_ENV, bad)
        with pytest.raises(InputError) as e:
            limits.memory_limit()
        assert e.value.key == limits.MEMORY_ENV
    monkeypatch.delenv(limits.MEMORY_ENV)
    assert limits.memory_limit() == limits.MEMORY_LIMIT_BYTES == 4 * 1024**3


def test_memory_estimate_parts():
    """The estimate covers the peaks measured when it was calibrated (2-D: 0.47 GB all pairs at
    M = 1000; with neighbour lists 0.85 GB at M = 10 000 and 1.55 GB at M = 20 000, limits.py), the
    reference solvers add their dense N x N QP (5 · 8 N² bytes with W), and the swarms the thesis
    runs stay far under the budget."""
    qp = limits.swarm_memory_parts(1000, 2, all_pairs=False, neighbours=96, reference_qp=True, full_weights=False)
    assert qp["the dense QP of (146) and W (qpOASES/IPOPT), N x N"] == 5 * 8 * 2000**2
    measured = {(1000, True): 0.47e9, (10000, False): 0.85e9, (20000, False): 1.55e9}
    for (M, all_pairs), peak in measured.items():
        p = limits.swarm_memory_parts(M, 2, all_pairs=all_pairs, neighbours=None if all_pairs else 96,
                                      reference_qp=False, full_weights=False)
        assert peak <= sum(p.values()) + limits._BASELINE_BYTES <= 1.5 * peak
    for name in ("thesis-3.4", "swarm-1000"):
        load_scenario(name, {"t_final": 0.01})  # accepted
