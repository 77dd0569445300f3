"""Safe expressions of t: parsing without eval, exact symbolic derivatives, clear errors."""

import casadi as ca
import math
import pytest

from workbench.config.expressions import TimeExpression
from workbench.errors import InputError


def test_value_and_exact_derivatives():
    e = TimeExpression("5*cos(t) + 0.5*t**2 - exp(-t)/2", "k")
    t = ca.SX.sym("t")
    f = ca.Function("f", [t], [e.symbolic(t), ca.jacobian(e.symbolic(t), t), ca.hessian(e.symbolic(t), t)[0]])
    val, d1, d2 = (float(v) for v in f(0.7))
    assert val == pytest.approx(5 * math.cos(0.7) + 0.5 * 0.49 - math.exp(-0.7) / 2, rel=1e-14)
    assert d1 == pytest.approx(-5 * math.sin(0.7) + 0.7 + math.exp(-0.7) / 2, rel=1e-14)
    assert d2 == pytest.approx(-5 * math.cos(0.7) + 1 - math.exp(-0.7) / 2, rel=1e-14)


def test_constants_and_numbers():
    assert TimeExpression.of(5, "k").constant_value() == 5.0
    assert TimeExpression("2*pi", "k").constant_value() == pytest.approx(2 * math.pi)
    assert TimeExpression("sin(t)", "k").constant_value() is None


@pytest.mark.parametrize("text", [
    "__import__('os').system('true')", "t.real", "open('x')", "[t]", "t if t else 1", "lambda: 1",
    "foo(t)", "x + 1", "sin(t, t)", "5*", "", "1e999", "t == 1",
])
def test_rejects_everything_else(text):
    with pytest.raises(InputError) as exc:
        TimeExpression(text, "targets.T_des")
    assert exc.value.key == "targets.T_des"


def test_booleans_and_lists_are_rejected():
    for bad in (True, [1, 2], None):
        with pytest.raises(InputError):
            TimeExpression.of(bad, "k")


@pytest.mark.parametrize("text, words", [
    ("1/0", "division by zero"), ("9**9**9", "overflows"), ("(-1)**0.5", "not real"), ("log(0)", "undefined"),
    ("asin(2)", "undefined"), ("t/0", "division by zero"), ("-" * 1998 + "5", "nested deeper"),
    ("sin(" * 70 + "t" + ")" * 70, "nested deeper"), ("10**400", "overflows"), ("1" * 400, "too large"),
])
def test_constants_are_evaluated_safely(text, words):
    """Issue 11 case 4: these raised ZeroDivisionError, OverflowError, complex results, RecursionError."""
    with pytest.raises(InputError) as exc:
        TimeExpression(text, "targets.T_des")
    assert exc.value.key == "targets.T_des" and words in exc.value.message


def test_finite_over_a_horizon():
    import numpy as np

    e = TimeExpression("1/(t - 1)", "targets.J_des")
    e.check_finite(t=np.linspace(0, 0.5, 11))  # fine before t = 1
    with pytest.raises(InputError, match="not finite at t = 1"):
        e.check_finite(t=np.linspace(0, 2, 21))


def test_named_variables():
    """A caller names the variables (Chapter 2: a profile sigma(y) of the state)."""
    import numpy as np

    from workbench.config.expressions import Expression

    sigma = Expression("exp(-y**2/2) + 0*x", "profile", ("y", "x"))
    y, x = ca.SX.sym("y"), ca.SX.sym("x")
    f = ca.Function("f", [y, x], [sigma.symbolic(y=y, x=x)])
    assert float(f(1.0, 3.0)) == pytest.approx(math.exp(-0.5), rel=1e-15)
    assert np.allclose(sigma.values(y=[0.0, 2.0], x=[0.0, 0.0]), [1.0, math.exp(-2)])
    with pytest.raises(InputError) as exc:
        Expression("sigma(t)", "profile", ("y",))
    assert "unknown function" in exc.value.message
    with pytest.raises(InputError) as exc:
        Expression("t + 1", "profile", ("y",))
    assert exc.value.key == "profile" and "'t'" in exc.value.message and "allowed: y, pi, e" in exc.value.message
    with pytest.raises(InputError):
        Expression("1", "profile", ("pi",))  # a constant's name cannot be a variable
