"""Fuzz: the safe expression parser (workbench.config.expressions) never crashes."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ
from workbench.config.expressions import FUNCTIONS, Expression, TimeExpression
from workbench.errors import InputError

ATOMS = st.one_of(
    st.sampled_from(["t", "pi", "e", "y", "x", "0", "1", "-1", "2.5", "1e308", "1e-308", "9", "0.0", "nan", "inf",
                     "True", "None", "'s'", "1j", "10**400", "__import__"]),
    st.integers(-10**6, 10**6).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
)


def _expr(children):
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**", "%", "//", "==", "and", "@", "<<"]),
                  children).map(lambda p: f"({p[0]}) {p[1]} ({p[2]})"),
        st.tuples(st.sampled_from(["-", "+", "~", "not "]), children).map(lambda p: f"{p[0]}{p[1]}"),
        st.tuples(st.sampled_from([*FUNCTIONS, "foo", "eval", "open"]), st.lists(children, max_size=3))
        .map(lambda p: f"{p[0]}({', '.join(p[1])})"),
        children.map(lambda c: f"[{c}]"),
        children.map(lambda c: f"{c}.real"),
    )


GRAMMAR = st.recursive(ATOMS, _expr, max_leaves=25)
TEXT = st.one_of(GRAMMAR, st.text(max_size=80),
                 st.text(alphabet="t()+-*/.0123456789e sincoexp", max_size=120),
                 st.integers(0, 3000).map(lambda n: "-" * n + "5"),
                 st.integers(0, 300).map(lambda n: "(" * n + "t" + ")" * n))
T = np.linspace(0.0, 20.0, 201)


@FUZZ
@given(TEXT)
def test_time_expression_accepts_or_errs(text):
    try:
        e = TimeExpression(text, "targets.T_des")
    except InputError as exc:
        assert exc.key == "targets.T_des" and "\n" not in exc.message
        return
    try:
        e.check_finite(t=T)
    except InputError as exc:
        assert exc.key == "targets.T_des"
        return
    assert np.isfinite(e.values(t=T)).all()


@FUZZ
@given(TEXT, st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.lists(st.integers(), max_size=2)))
def test_expression_of_named_variables(text, value):
    for candidate in (text, value):
        try:
            e = Expression.of(candidate, "sigma", variables=("y",))
        except InputError as exc:
            assert exc.key == "sigma"
            continue
        try:
            e.check_finite(y=np.linspace(-3, 3, 31))
        except InputError as exc:
            assert exc.key == "sigma"
