"""Fuzz: the scenario loader (TOML files, type confusions in every key) never crashes."""

import datetime
import math

import pytest
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ
from workbench.config.scenario import BUILTIN_DIR, from_dict, load_scenario
from workbench.errors import InputError
from workbench._toml import tomllib

BASE = tomllib.loads((BUILTIN_DIR / "thesis-3.4.toml").read_text(encoding="utf-8"))
BASE["simulation"]["t_final"] = 0.5  # keep the accepted cases cheap


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


PATHS = sorted(_paths(BASE)) + [("simulation", "output_every"), ("allocation", "u_max"), ("safety", "threshold"),
                                ("allocation", "t_transient"), ("allocation", "u_max_transient"), ("nonsense",)]
SCALARS = st.one_of(
    st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(), st.sampled_from([0, 1, 2, 3, 6, -1, 0.5, 1e9, 1e-9]),
    st.text(max_size=30), st.sampled_from(["5*cos(t)", "1/0", "9**9**9", "(-1)**0.5", "pinv", "saturated", "sat",
                                           "rk4", "gaussian", "inverse-power", "ipopt", "t", "exp(1000*t)"]),
    st.datetimes(min_value=datetime.datetime(1970, 1, 1), max_value=datetime.datetime(2100, 1, 1)),
    st.dates(), st.times(),
)
VALUES = st.recursive(SCALARS, lambda c: st.one_of(st.lists(c, max_size=7), st.dictionaries(st.text(max_size=8), c,
                                                                                                 max_size=3)),
                      max_leaves=20)


def _set(raw, path, value):
    node = raw
    for p in path[:-1]:
        if not isinstance(node.get(p), dict):
            node[p] = {}
        node = node[p]
    node[path[-1]] = value


def _copy(d):
    return tomllib.loads(tomli_w.dumps(d))


@FUZZ
@given(st.lists(st.tuples(st.sampled_from(PATHS), VALUES), min_size=1, max_size=3))
def test_mutated_scenario_file(tmp_path_factory, mutations):
    raw = _copy(BASE)
    for path, value in mutations:
        _set(raw, path, value)
    try:
        text = tomli_w.dumps(raw)
    except (TypeError, ValueError):  # not representable in TOML (e.g. a bare list of tables)
        return
    path = tmp_path_factory.mktemp("s") / "s.toml"
    path.write_text(text, encoding="utf-8")
    try:
        s = load_scenario(path)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    assert s.simulation.n_steps >= 1 and math.isfinite(s.simulation.t_final)


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
@FUZZ
@given(st.dictionaries(st.text(max_size=12), VALUES, max_size=8))
def test_arbitrary_tables(raw):
    try:
        from_dict(raw)
    except InputError:
        pass


@FUZZ
@given(st.one_of(st.binary(max_size=400), st.text(max_size=400).map(lambda s: s.encode("utf-8", "surrogatepass"))))
def test_arbitrary_bytes(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("b") / "b.toml"
    path.write_bytes(data)
    try:
        load_scenario(path)
    except InputError:
        pass


# ----------------------------------------------------------------------------- issue 25
from workbench.config.scenario import read_scenario, scenario_kind  # noqa: E402
from workbench.systems import kind_module  # noqa: E402

HUGE_INTS = st.one_of(st.integers(min_value=2**64, max_value=10**400), st.integers(max_value=-(2**64),
                                                                                   min_value=-(10**400)))
#: where a string belongs, an array or a table (the issue's ``interaction.family = [nan, nan]``)
WRONG_FOR_STRINGS = st.one_of(st.lists(st.floats(), max_size=3), st.dictionaries(st.text(max_size=4), st.floats(),
                                                                                  max_size=2), HUGE_INTS)
ROUND2 = st.one_of(HUGE_INTS, WRONG_FOR_STRINGS, SCALARS)
OTHER_KINDS = ("aggregation", "aggregation-unbounded", "formation", "foraging-plane", "foraging-gaussian",
               "foraging-quadratic", "thesis-5.2")


def _kind_base(name):
    raw, _ = read_scenario(name)
    raw["simulation"]["t_final"] = 0.01
    raw["simulation"]["output_every"] = 1
    return raw


KIND_BASES = {name: _kind_base(name) for name in OTHER_KINDS}
KIND_PATHS = {name: sorted(_paths(raw)) + [("profile", "kind"), ("profile", "sigma"), ("wmr", "servo_params"),
                                            ("agents", "count"), ("agents", "seed"), ("dimension",), ("name",),
                                            ("interaction", "family")]
              for name, raw in KIND_BASES.items()}


@FUZZ
@given(st.sampled_from(OTHER_KINDS), st.data())
def test_other_kinds_mutated(name, data):
    """Chapter 2 and Chapter 5 scenarios with huge integers and arrays/tables where strings belong
    anywhere: accepted or an InputError naming a key, never TypeError/OverflowError."""
    raw = _copy(KIND_BASES[name])
    for path, value in data.draw(st.lists(st.tuples(st.sampled_from(KIND_PATHS[name]), ROUND2), min_size=1,
                                          max_size=3)):
        _set(raw, path, value)
    try:
        kind = scenario_kind(raw)
        kind_module(kind).load(raw, name) if kind != "energetic-swarm" else from_dict(raw)
    except InputError as exc:
        assert exc.key and "\n" not in exc.message


@FUZZ
@given(st.sampled_from(PATHS), st.one_of(HUGE_INTS, WRONG_FOR_STRINGS))
def test_huge_ints_and_wrong_types_in_toml(tmp_path_factory, path, value):
    """Through the file reader: a TOML file holding a huge integer anywhere is refused naming the key."""
    raw = _copy(BASE)
    _set(raw, path, value)
    try:
        text = tomli_w.dumps(raw)
    except (TypeError, ValueError):
        return
    f = tmp_path_factory.mktemp("r") / "s.toml"
    f.write_text(text, encoding="utf-8")
    try:
        load_scenario(f)
    except InputError as exc:
        assert "\n" not in str(exc)
        if isinstance(value, int) and not isinstance(value, bool) and len(path) > 0:
            assert exc.key == ".".join(path) or exc.key == str(f), exc
        return
    assert not (isinstance(value, int) and not isinstance(value, bool)), "a huge integer was accepted"
