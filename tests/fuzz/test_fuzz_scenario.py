"""Fuzz: the scenario loader (TOML files, type confusions in every key) never crashes."""

import datetime
import math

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
