"""Fuzz: ``--set KEY=VALUE`` (parse_set_options and the overrides it makes) never crashes."""

from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ
from workbench.config.scenario import ALIASES, load_scenario, parse_set_options
from workbench.errors import InputError

KEYS = st.one_of(st.sampled_from(sorted(ALIASES) + sorted(ALIASES.values()) + [
    "agents.m", "agents.x0", "agents.disturbance", "agents.beta", "allocation.weights", "interaction",
    "interaction.family", "sliding.lambda_c", "dimension", "name", "simulation", "targets.centre", "safety.threshold",
    "allocation.t_transient", "simulation.integrator", "a..b", ".", "", "agents.m.x"]), st.text(max_size=15))
VALUES = st.one_of(
    st.text(max_size=40),
    st.sampled_from(["1/0", "9**9**9", "(-1)**0.5", "-" * 1998 + "5", "nan", "inf", "-inf", "[1, 2]", "[[0,0]]",
                     "{a = 1}", "1979-05-27", "true", '"pinv"', "pinv", "saturated", "1e9", "0", "-1", "2.7", "3",
                     "5*cos(t)", "[1,1,1,1,1,0]", '["2*sin(t)", "0"]', "1e-9", "0.3", "1e400", "\\x00", "'''"]),
    st.floats().map(repr), st.integers().map(str),
)
SETS = st.lists(st.one_of(st.tuples(KEYS, VALUES).map(lambda kv: f"{kv[0]}={kv[1]}"), st.text(max_size=20)),
                max_size=3)


@FUZZ
@given(SETS)
def test_set_options_accept_or_err(items):
    items = items + ["t_final=0.5"] if not any(i.startswith("t_final") for i in items) else items
    try:
        overrides = parse_set_options(items)
        load_scenario("thesis-3.4", overrides)
    except InputError as exc:
        assert "\n" not in exc.message


# ----------------------------------------------------------------------------- issue 25
HUGE_INTS = st.one_of(st.integers(min_value=2**64, max_value=10**400), st.integers(max_value=-(2**64),
                                                                                   min_value=-(10**400)))
ROUND2_VALUES = st.one_of(
    HUGE_INTS.map(str),
    HUGE_INTS.map(lambda i: f"[1, {i}]"),
    HUGE_INTS.map(lambda i: f"{i}*t + 1"),
    st.sampled_from(["[nan, nan]", "{a = 1}", "[[1, 2]]", "[]", "{}", "true", '""', "[\"a\"]",
                     "max(log(t-30), 1)", "min(acos(t+5), 5) + 6", "sqrt(t)+1", "max(1, sqrt(0.3 - t))",
                     "0*log(t-30) + 5", "cos(t)", "-1", "0", "5", "1e7", "inf", "nan"]),
)
ROUND2_KEYS = st.sampled_from(["T_des", "J_des", "u_max", "u_min", "allocation", "interaction.family", "name",
                               "sliding.switching", "targets.centre", "agents.disturbance", "dt", "A", "agents.m",
                               "simulation.integrator", "allocation.weights", "dimension", "safety.threshold"])


@FUZZ
@given(st.lists(st.tuples(ROUND2_KEYS, ROUND2_VALUES).map(lambda kv: f"{kv[0]}={kv[1]}"), min_size=1, max_size=3))
def test_set_huge_ints_wrong_types_and_domains(items):
    """Huge integer literals, arrays/tables where strings belong and sub-expressions undefined on
    part of the run: refused (InputError naming a key), or accepted with targets finite and > 0."""
    import numpy as np

    try:
        s = load_scenario("thesis-3.4", parse_set_options(items + ["t_final=0.5"]))
    except InputError as exc:
        assert exc.key and "\n" not in exc.message
        return
    t = np.arange(s.simulation.n_steps + 1) * s.simulation.dt
    for e in (s.targets.temperature, s.targets.potential):
        v = e.values(t=t)
        assert np.isfinite(v).all() and (v > 0).all()


DOMAIN = st.sampled_from([("log", "t - {c}"), ("sqrt", "t - {c}"), ("acos", "t + 1 + {c}"), ("asin", "-t - 1 - {c}"),
                          ("log", "-{c} - t")])
WRAP = st.sampled_from(["max({x}, 1)", "max(1, {x})", "min({x}, 5) + 6", "min(5, {x}) + 6", "0*{x} + 5",
                        "max(min({x}, 2), 1)", "abs(max({x}, 1))", "max({x}, 1) - max({x}, 1) + 3"])


@FUZZ
@given(DOMAIN, WRAP, st.floats(min_value=0.01, max_value=100), st.sampled_from(["T_des", "J_des"]))
def test_domain_error_inside_min_max_is_refused(fn_arg, wrap, c, key):
    """A sub-expression undefined at t = 0 is an error naming the key and t = 0, however it is
    wrapped (min/max would pick the other argument; CasADi simplifies 0*x and x - x away)."""
    fn, arg = fn_arg
    text = wrap.format(x=f"{fn}({arg.format(c=repr(c))})")
    try:
        load_scenario("thesis-3.4", {key: text, "t_final": 0.01})
    except InputError as exc:
        assert exc.key == f"targets.{key}" and "t = 0" in exc.message, exc.message
        return
    raise AssertionError(f"{text} accepted")
