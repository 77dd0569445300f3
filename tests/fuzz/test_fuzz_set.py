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
