"""Safe expressions of time for desired signals and disturbances.

Scenario files give signals such as ``x̄_des(t) = [5 cos t, 5 sin t]`` as text, e.g.
``"5*cos(t)"``.  The text is parsed with :mod:`ast` and walked against a whitelist (numbers, ``t``,
``pi``, ``e``, ``+ - * / **``, and a fixed set of functions); it is never passed to ``eval``.  The
result is a CasADi expression, so the time derivatives the sliding controllers need
(``ẋ_des``, ``ẍ_des``, ``Ṫ_des``, ``J̇_des``, ``J̈_des``) are exact symbolic derivatives.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass

import casadi as ca

from workbench.errors import InputError

_FUNCTIONS = {
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "asin": ca.asin,
    "acos": ca.acos,
    "atan": ca.atan,
    "sinh": ca.sinh,
    "cosh": ca.cosh,
    "tanh": ca.tanh,
    "exp": ca.exp,
    "log": ca.log,
    "sqrt": ca.sqrt,
    "abs": ca.fabs,
    "atan2": ca.atan2,
    "min": ca.fmin,
    "max": ca.fmax,
}
_CONSTANTS = {"pi": math.pi, "e": math.e}
_BINARY = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}
_MAX_LENGTH = 2000


def _build(node: ast.AST, t, key: str, text: str):
    if isinstance(node, ast.Expression):
        return _build(node.body, t, key, text)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        if not math.isfinite(node.value):
            raise InputError(key, f"non-finite number in expression {text!r}")
        return float(node.value)
    if isinstance(node, ast.Name):
        if isinstance(t, dict):  # caller-given variables (see parse_expression)
            if node.id in t:
                return t[node.id]
        elif node.id == "t":
            return t
        if node.id in _CONSTANTS:
            return _CONSTANTS[node.id]
        allowed = ", ".join([*(t if isinstance(t, dict) else ["t"]), *_CONSTANTS])
        raise InputError(key, f"unknown name {node.id!r} in expression {text!r} (allowed: {allowed})")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = _build(node.operand, t, key, text)
        return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        return _BINARY[type(node.op)](_build(node.left, t, key, text), _build(node.right, t, key, text))
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
        fn = _FUNCTIONS.get(node.func.id)
        if fn is None:
            raise InputError(key, f"unknown function {node.func.id!r} in expression {text!r}")
        args = [_build(a, t, key, text) for a in node.args]
        expected = 2 if node.func.id in ("atan2", "min", "max") else 1
        if len(args) != expected:
            raise InputError(key, f"{node.func.id} takes {expected} argument(s) in expression {text!r}")
        return fn(*args)
    raise InputError(key, f"unsupported syntax in expression {text!r}")


@dataclass(frozen=True)
class TimeExpression:
    """A scalar signal of time, parsed safely from text.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"5*cos(t)"`` or ``"2*sin(t)"``.  Numbers are accepted too.
    key : str
        The scenario key it came from, used in error messages.
    """

    text: str
    key: str = "expression"

    def __post_init__(self):
        if not isinstance(self.text, str) or not self.text.strip():
            raise InputError(self.key, "expected a number or an expression of t")
        if len(self.text) > _MAX_LENGTH:
            raise InputError(self.key, f"expression longer than {_MAX_LENGTH} characters")
        self.symbolic(ca.SX.sym("t"))  # parse now, so errors surface at load time

    @classmethod
    def of(cls, value, key: str) -> "TimeExpression":
        """Accept a number or a string from a scenario file."""
        if isinstance(value, bool):
            raise InputError(key, f"expected a number or an expression of t, got {value!r}")
        if isinstance(value, (int, float)):
            if not math.isfinite(value):
                raise InputError(key, f"must be finite, got {value!r}")
            return cls(repr(float(value)), key)
        if isinstance(value, str):
            return cls(value, key)
        raise InputError(key, f"expected a number or an expression of t, got {value!r}")

    def symbolic(self, t):
        """The expression as a CasADi expression of the symbol ``t``."""
        try:
            tree = ast.parse(self.text.strip(), mode="eval")
        except SyntaxError:
            raise InputError(self.key, f"expression {self.text!r} does not parse") from None
        return ca.SX(_build(tree, t, self.key, self.text))

    def constant_value(self) -> float | None:
        """The value if the expression does not depend on t, else ``None``."""
        t = ca.SX.sym("t")
        expr = self.symbolic(t)
        if ca.depends_on(expr, t):
            return None
        return float(ca.evalf(expr))

    def __call__(self, time: float) -> float:
        t = ca.SX.sym("t")
        return float(ca.Function("f", [t], [self.symbolic(t)])(time))


def parse_expression(text, variables: dict, key: str = "expression"):
    """A scalar CasADi expression of caller-given variables, parsed safely (never ``eval``).

    ``variables`` maps each allowed name to its symbol, e.g. ``{"y1": y[0], "y2": y[1]}`` for a
    foraging profile σ(y) (35); the whitelist of functions and constants is the one of
    :class:`TimeExpression`.  A number is accepted too.  Errors are :class:`InputError` naming ``key``.
    """
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise InputError(key, f"expected a number or an expression of {', '.join(variables)}, got {text!r}")
    if not isinstance(text, str):
        text = repr(float(text))
    if not text.strip():
        raise InputError(key, f"expected a number or an expression of {', '.join(variables)}")
    if len(text) > _MAX_LENGTH:
        raise InputError(key, f"expression longer than {_MAX_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError:
        raise InputError(key, f"expression {text!r} does not parse") from None
    return ca.SX(_build(tree, dict(variables), key, text))
