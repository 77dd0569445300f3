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
