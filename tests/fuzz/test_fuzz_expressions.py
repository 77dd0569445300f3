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


# ----------------------------------------------------------------------------- issue 25
#: domain-restricted pieces: each undefined on part of [0, 20]
RESTRICTED = st.sampled_from(["log(t-30)", "log(5-t)", "sqrt(t-3)", "sqrt(10-t)", "acos(t+5)", "asin(t/10)",
                              "acos(t-1)", "1/(t-2)", "(t-4)**0.5", "log(t)", "t**-1", "tan(t)", "atan2(t-1, 0)"])
SAFE = st.sampled_from(["t", "1", "5", "cos(t)", "t/3", "exp(-t)", "2.5"])


def _wrapped(children):
    return st.one_of(
        st.tuples(st.sampled_from(["min", "max"]), children, children).map(lambda p: f"{p[0]}({p[1]}, {p[2]})"),
        st.tuples(children, st.sampled_from(["+", "-", "*", "/"]), children).map(lambda p: f"({p[0]}) {p[1]} ({p[2]})"),
        children.map(lambda c: f"0*({c})"),
        children.map(lambda c: f"({c}) - ({c})"),
        st.tuples(st.sampled_from(["abs", "sin", "exp", "atan"]), children).map(lambda p: f"{p[0]}({p[1]})"),
    )


ROUND2_TEXT = st.recursive(st.one_of(RESTRICTED, SAFE), _wrapped, max_leaves=8)
_ORACLE = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
           "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "log": np.log, "sqrt": np.sqrt,
           "abs": np.abs, "atan2": np.arctan2, "min": np.minimum, "max": np.maximum, "pi": np.pi, "e": np.e}


def _oracle(text, t):
    """The text evaluated element-wise with NumPy, whose minimum/maximum propagate NaN and which
    never simplifies 0*x: an independent reference.  Only for texts the parser accepted (names
    from its whitelist), so the restricted eval below runs nothing but those functions."""
    with np.errstate(all="ignore"):
        return np.broadcast_to(np.asarray(eval(text, {"__builtins__": {}}, {**_ORACLE, "t": t}), float), t.shape)


@FUZZ
@given(ROUND2_TEXT)
def test_accepted_expressions_are_defined_everywhere(text):
    """If check_finite accepts an expression, NumPy finds every value finite at the samples --
    including the arguments min and max would have swallowed."""
    try:
        e = TimeExpression(text, "targets.T_des")
        e.check_finite(t=T)
    except InputError as exc:
        assert exc.key == "targets.T_des" and "\n" not in exc.message
        return
    try:
        ref = _oracle(text, T)
    except (OverflowError, ZeroDivisionError, ValueError):
        return
    assert np.isfinite(ref).all(), f"{text} accepted but undefined at t = {T[~np.isfinite(ref)][0]}"


@FUZZ
@given(ROUND2_TEXT)
def test_derivative_check_never_crashes(text):
    try:
        e = TimeExpression(text, "targets.J_des")
        e.check_finite(t=T)
        e.check_derivatives(2, t=T)
    except InputError as exc:
        assert exc.key == "targets.J_des" and "\n" not in exc.message
