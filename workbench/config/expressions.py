"""Safe expressions of time (and, for callers that name them, of other variables).

Scenario files give signals such as ``x̄_des(t) = [5 cos t, 5 sin t]`` as text, e.g.
``"5*cos(t)"``.  The text is parsed with :mod:`ast` and walked against a whitelist (numbers, the
allowed variables, ``pi``, ``e``, ``+ - * / **``, and a fixed set of functions); it is never
passed to ``eval``.  The result is a CasADi expression, so the time derivatives the sliding
controllers need (``ẋ_des``, ``ẍ_des``, ``Ṫ_des``, ``J̇_des``, ``J̈_des``) are exact symbolic
derivatives.

Every problem is an :class:`~workbench.errors.InputError` naming the key:

- syntax outside the whitelist, an unknown name or function, a wrong argument count;
- text longer than :data:`MAX_LENGTH` characters or nested deeper than :data:`MAX_DEPTH`;
- a constant part that cannot be evaluated: division by zero (``1/0``), overflow (``9**9**9``),
  a complex or undefined result (``(-1)**0.5``, ``log(0)``, ``asin(2)``).  Constant sub-expressions
  are folded in Python floats with these checks, so they never reach CasADi as ``inf``/``nan``;
- with :meth:`Expression.check_finite`, a value that is not finite somewhere on a time horizon.

Variables: :class:`TimeExpression` allows ``t`` only.  A caller that needs an expression of other
variables (a profile σ(y) of the state, Chapter 2) builds an :class:`Expression` with
``variables=("y",)`` (any names) and passes the symbols to :meth:`Expression.symbolic`.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.errors import InputError

#: name -> (CasADi function, float function, number of arguments)
_FUNCTIONS = {
    "sin": (ca.sin, math.sin, 1),
    "cos": (ca.cos, math.cos, 1),
    "tan": (ca.tan, math.tan, 1),
    "asin": (ca.asin, math.asin, 1),
    "acos": (ca.acos, math.acos, 1),
    "atan": (ca.atan, math.atan, 1),
    "sinh": (ca.sinh, math.sinh, 1),
    "cosh": (ca.cosh, math.cosh, 1),
    "tanh": (ca.tanh, math.tanh, 1),
    "exp": (ca.exp, math.exp, 1),
    "log": (ca.log, math.log, 1),
    "sqrt": (ca.sqrt, math.sqrt, 1),
    "abs": (ca.fabs, abs, 1),
    "atan2": (ca.atan2, math.atan2, 2),
    "min": (ca.fmin, min, 2),
    "max": (ca.fmax, max, 2),
}
CONSTANTS = {"pi": math.pi, "e": math.e}
FUNCTIONS = tuple(_FUNCTIONS)
_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
#: longest accepted text
MAX_LENGTH = 2000
#: deepest accepted nesting of the syntax tree (operators, calls, unary signs)
MAX_DEPTH = 64


def _apply(op: str, a, b):
    if op == "+":
        return a + b
    if op == "-":
        return a - b
    if op == "*":
        return a * b
    if op == "/":
        return a / b
    return a**b


def _fold(what: str, fn, *args) -> float:
    """Evaluate a constant sub-expression in floats; anything but a finite real is an error."""
    try:
        value = fn(*args)
    except ZeroDivisionError:
        raise _Undefined(f"division by zero in {what}") from None
    except OverflowError:
        raise _Undefined(f"{what} overflows") from None
    except (ValueError, TypeError):
        raise _Undefined(f"{what} is undefined") from None
    if isinstance(value, complex):
        raise _Undefined(f"{what} is not real")
    value = float(value)
    if not math.isfinite(value):
        raise _Undefined(f"{what} is not finite")
    return value


class _Undefined(Exception):
    pass


def _depth(tree: ast.AST) -> int:
    """Nesting depth of ``tree``, computed without recursion."""
    deepest, stack = 0, [(tree, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > MAX_DEPTH:
            return deepest
        stack.extend((child, d + 1) for child in ast.iter_child_nodes(node))
    return deepest


def _number_literal(value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError
    return float(value)  # OverflowError for an int literal beyond float range


class _Builder:
    def __init__(self, expr: "Expression", symbols: dict):
        self.expr = expr
        self.symbols = symbols

    def error(self, message: str) -> InputError:
        return InputError(self.expr.key, f"{message} in expression {_short(self.expr.text)}")

    def build(self, node: ast.AST):
        if isinstance(node, ast.Expression):
            return self.build(node.body)
        if isinstance(node, ast.Constant):
            try:
                value = _number_literal(node.value)
            except TypeError:
                raise self.error(f"unsupported literal {node.value!r}") from None
            except OverflowError:
                raise self.error("number too large") from None
            if not math.isfinite(value):
                raise self.error("non-finite number")
            return value
        if isinstance(node, ast.Name):
            if node.id in self.symbols:
                return self.symbols[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            allowed = ", ".join([*self.expr.variables, *CONSTANTS])
            raise self.error(f"unknown name {node.id!r} (allowed: {allowed})")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = self.build(node.operand)
            return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            op = _BINARY[type(node.op)]
            a, b = self.build(node.left), self.build(node.right)
            if isinstance(a, float) and isinstance(b, float):
                return self.fold(f"{_num(a)} {op} {_num(b)}", _apply, op, a, b)
            if op == "/" and isinstance(b, float) and b == 0.0:
                raise self.error("division by zero")
            return _apply(op, a, b)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            name = node.func.id
            if name not in _FUNCTIONS:
                raise self.error(f"unknown function {name!r} (allowed: {', '.join(FUNCTIONS)})")
            symbolic, numeric, nargs = _FUNCTIONS[name]
            if len(node.args) != nargs or any(isinstance(a, ast.Starred) for a in node.args):
                raise self.error(f"{name} takes {nargs} argument(s)")
            args = [self.build(a) for a in node.args]
            if all(isinstance(a, float) for a in args):
                return self.fold(f"{name}({', '.join(f'{a:g}' for a in args)})", numeric, *args)
            return symbolic(*args)
        raise self.error("unsupported syntax")

    def fold(self, what: str, fn, *args) -> float:
        try:
            return _fold(what, fn, *args)
        except _Undefined as exc:
            raise self.error(str(exc)) from None


@dataclass(frozen=True)
class Expression:
    """A scalar expression of named variables, parsed safely from text.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"5*cos(t)"``.  Numbers are accepted too.
    key : str
        The scenario key it came from, used in error messages.
    variables : tuple of str
        The variable names the text may use (``("t",)`` for signals of time).
    """

    text: str
    key: str = "expression"
    variables: tuple[str, ...] = ("t",)

    def __post_init__(self):
        if not isinstance(self.text, str) or not self.text.strip():
            raise InputError(self.key, f"expected a number or an expression of {', '.join(self.variables)}")
        if len(self.text) > MAX_LENGTH:
            raise InputError(self.key, f"expression longer than {MAX_LENGTH} characters")
        if (self.text, self.variables) in _VALID:  # the same text again (e.g. one row per agent)
            return
        clash = [v for v in self.variables if v in CONSTANTS or v in _FUNCTIONS or not v.isidentifier()]
        if clash:
            raise InputError(self.key, f"{clash[0]!r} cannot be a variable name")
        self.symbolic(**{v: ca.SX.sym(v) for v in self.variables})  # errors surface at load time
        if len(_VALID) < 100_000:
            _VALID.add((self.text, self.variables))

    @classmethod
    def of(cls, value, key: str, variables: tuple[str, ...] = ("t",)) -> "Expression":
        """Accept a number or a string from a scenario file."""
        what = f"a number or an expression of {', '.join(variables)}"
        if isinstance(value, bool):
            raise InputError(key, f"expected {what}, got {value!r}")
        if isinstance(value, (int, float)):
            if not math.isfinite(value):
                raise InputError(key, f"must be finite, got {value!r}")
            return cls(repr(float(value)), key, variables)
        if isinstance(value, str):
            return cls(value, key, variables)
        raise InputError(key, f"expected {what}, got {_short(value)}")

    def _tree(self) -> ast.AST:
        try:
            tree = ast.parse(self.text.strip(), mode="eval")
        except (SyntaxError, ValueError):  # ValueError: null bytes, huge int literals
            raise InputError(self.key, f"expression {_short(self.text)} does not parse") from None
        except (RecursionError, MemoryError):
            raise InputError(self.key, f"expression nested deeper than {MAX_DEPTH} levels") from None
        if _depth(tree) > MAX_DEPTH:
            raise InputError(self.key, f"expression nested deeper than {MAX_DEPTH} levels")
        return tree

    def symbolic(self, *args, **symbols):
        """The expression as a CasADi SX of the given symbols.

        Symbols are passed by name (``symbolic(t=t)``, ``symbolic(y=y)``), or, for a single
        variable, positionally (``symbolic(t)``).
        """
        if args:
            if len(args) != 1 or len(self.variables) != 1 or symbols:
                raise TypeError("pass one positional symbol only for a single-variable expression")
            symbols = {self.variables[0]: args[0]}
        missing = [v for v in self.variables if v not in symbols]
        if missing:
            raise TypeError(f"no symbol given for {', '.join(missing)}")
        return ca.SX(_Builder(self, symbols).build(self._tree()))

    def depends_on_variables(self) -> bool:
        symbols = {v: ca.SX.sym(v) for v in self.variables}
        expr = self.symbolic(**symbols)
        return any(ca.depends_on(expr, s) for s in symbols.values())

    def constant_value(self) -> float | None:
        """The value if the expression does not depend on its variables, else ``None``."""
        if self.depends_on_variables():
            return None
        return float(ca.evalf(self.symbolic(**{v: ca.SX.sym(v) for v in self.variables})))

    def values(self, **samples) -> np.ndarray:
        """Evaluate at arrays of equal length (one per variable); returns a float array."""
        symbols = {v: ca.SX.sym(v) for v in self.variables}
        fn = ca.Function("f", list(symbols.values()), [self.symbolic(**symbols)])
        arrays = [np.atleast_1d(np.asarray(samples[v], float)).ravel() for v in self.variables]
        n = len(arrays[0])
        out = fn.map(n)(*[a.reshape(1, -1) for a in arrays])
        return np.asarray(out, float).ravel()

    def check_finite(self, **samples) -> None:
        """InputError naming the key and the first sample where the value is not finite."""
        vals = self.values(**samples)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            where = ", ".join(f"{v} = {np.ravel(samples[v])[bad[0]]:.6g}" for v in self.variables)
            raise InputError(self.key, f"{_short(self.text)} is not finite at {where}")


@dataclass(frozen=True)
class TimeExpression(Expression):
    """A scalar signal of time ``t`` (targets, disturbances)."""

    variables: tuple[str, ...] = ("t",)

    @classmethod
    def of(cls, value, key: str, variables: tuple[str, ...] = ("t",)) -> "TimeExpression":
        return super().of.__func__(cls, value, key, ("t",))

    def __call__(self, time: float) -> float:
        return float(self.values(t=[time])[0])

    def on_horizon(self, t_final: float, samples: int = 2001) -> np.ndarray:
        """Values at ``samples`` equally spaced times of [0, t_final]."""
        return self.values(t=np.linspace(0.0, t_final, samples))


#: texts already parsed without error, per variable names
_VALID: set[tuple[str, tuple[str, ...]]] = set()


def _num(x: float) -> str:
    return f"({x:g})" if x < 0 else f"{x:g}"


def _short(value, width: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 5] + "...'"


def parse_expression(text, variables: dict, key: str = "expression"):
    """A scalar CasADi expression of caller-given variables, parsed safely (never ``eval``).

    ``variables`` maps each allowed name to its symbol, e.g. ``{"y1": y[0], "y2": y[1]}`` for a
    foraging profile σ(y) (35).  The same parser as :class:`Expression` (whitelist, constants
    folded with checks, depth bound); a number is accepted too.  Errors are :class:`InputError`
    naming ``key``.
    """
    return Expression.of(text, key, tuple(variables)).symbolic(**variables)
