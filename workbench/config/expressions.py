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
- with :meth:`Expression.check_finite`, a value that is not finite somewhere on a time horizon --
  of the whole expression *or of any sub-expression*: ``min``/``max`` (CasADi's ``fmin``/``fmax``)
  return the other argument when one is NaN, and CasADi simplifies ``0*x``, ``x/x``, ``x - x``,
  so ``max(log(t-30), 1)`` would read as 1 for t < 30.  Every operation and function call of the
  syntax tree is evaluated at the samples with NumPy (no simplification; ``minimum``/``maximum``
  propagate NaN), and the first one undefined there is named, with the first sample time;
- with :meth:`Expression.check_derivatives`, a time derivative (which the sliding controllers
  differentiate exactly) that is not finite at a sample: ``sqrt(t)`` at t = 0.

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

#: functions of one argument whose CasADi and ``math`` names are the same
_SAME_NAME = ("sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log", "sqrt")
#: name -> (CasADi function, float function, number of arguments)
_FUNCTIONS = {
    **{name: (getattr(ca, name), getattr(math, name), 1) for name in _SAME_NAME},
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


#: the largest integer literal in an expression (as in scenario files: 2**64 - 1)
MAX_INTEGER = 2**64 - 1


def _number_literal(value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError
    if isinstance(value, int) and abs(value) > MAX_INTEGER:
        raise OverflowError
    return float(value)  # OverflowError for an int literal beyond float range


#: name -> NumPy function, for :func:`_node_values` (``minimum``/``maximum`` propagate NaN, as
#: the check needs; CasADi's ``fmin``/``fmax`` would not)
_NUMPY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
          "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "log": np.log, "sqrt": np.sqrt,
          "abs": np.abs, "atan2": np.arctan2, "min": np.minimum, "max": np.maximum}
_NUMPY_BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
                 ast.Pow: np.power}


def _first_undefined(tree: ast.AST, env: dict[str, np.ndarray]) -> tuple[int, ast.AST] | None:
    """Evaluate every operation and call of a syntax tree that :class:`_Builder` accepted
    element-wise over the samples ``env`` with NumPy, and return (first sample index, node) of the
    first sample at which one of them is not finite -- at that sample the innermost such node
    (post-order) -- or None.  No simplification happens here, unlike in CasADi (``0*x`` -> 0,
    ``x/x`` -> 1, ``x - x`` -> 0), so an argument undefined at a sample shows as NaN or inf
    whatever surrounds it.  Only the arrays on the current path are alive (depth <= MAX_DEPTH)."""
    first: list = [None]  # (sample index, post-order position, node)
    order = [0]

    def value(node):
        if isinstance(node, ast.Expression):
            return value(node.body)
        if isinstance(node, ast.Constant):
            return np.float64(node.value)
        if isinstance(node, ast.Name):
            return env[node.id] if node.id in env else np.float64(CONSTANTS[node.id])
        if isinstance(node, ast.UnaryOp):
            v = value(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            result = _NUMPY_BINARY[type(node.op)](value(node.left), value(node.right))
        else:  # ast.Call (the builder allowed nothing else)
            result = _NUMPY[node.func.id](*[value(a) for a in node.args])
        bad = ~np.isfinite(np.atleast_1d(result))
        if bad.any():
            index = int(np.argmax(bad))
            if first[0] is None or index < first[0][0]:  # ties: the earlier (innermost) node stays
                first[0] = (index, order[0], node)
        order[0] += 1
        return result

    with np.errstate(all="ignore"):
        value(tree)
    return None if first[0] is None else (first[0][0], first[0][2])


class _Builder:
    """Builds the CasADi expression of a syntax tree (whitelist, constants folded with checks)."""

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
                raise self.error(f"number too large (an integer literal is at most 2**64 - 1 = {MAX_INTEGER})") from None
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
            try:
                number = float(value)
            except OverflowError:  # an integer beyond float range (a 400-digit literal)
                raise InputError(key, "number too large") from None
            if not math.isfinite(number):
                raise InputError(key, f"must be finite, got {value!r}")
            return cls(repr(number), key, variables)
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

    def _first_bad(self, exprs: list, samples: dict) -> tuple[int, int] | None:
        """(sample index, expression index) of the first sample at which one of ``exprs`` (SX of
        the symbols ``_SYMBOLS``) is not finite -- the first expression at that sample -- or None."""
        symbols = [self._symbol(v) for v in self.variables]
        stacked = ca.vertcat(*exprs)
        arrays = [np.atleast_1d(np.asarray(samples[v], float)).ravel() for v in self.variables]
        n = len(arrays[0])
        if not any(ca.depends_on(stacked, s) for s in symbols):  # constant: one evaluation serves every sample
            out = np.repeat(np.asarray(ca.evalf(stacked), float).reshape(-1, 1), n, axis=1)
        else:
            fn = ca.Function("parts", symbols, [stacked])
            out = np.asarray(fn.map(n)(*[a.reshape(1, -1) for a in arrays]), float).reshape(len(exprs), n)
        bad = ~np.isfinite(out)
        columns = np.flatnonzero(bad.any(axis=0))
        if not columns.size:
            return None
        col = int(columns[0])
        return col, int(np.flatnonzero(bad[:, col])[0])

    def _symbol(self, name: str):
        return _SYMBOLS.setdefault(name, ca.SX.sym(name))

    def _where(self, samples: dict, index: int) -> str:
        return ", ".join(f"{v} = {np.ravel(samples[v])[index]:.6g}" for v in self.variables)

    def check_finite(self, **samples) -> None:
        """InputError naming the key and the first sample where the value -- or any
        sub-expression that depends on a variable (a function argument, an operand) -- is not
        finite.  ``min``, ``max`` and CasADi's simplifications would otherwise hide a domain
        error (``max(log(t-30), 1)`` reading as 1 for t < 30)."""
        env = {v: np.atleast_1d(np.asarray(samples[v], float)).ravel() for v in self.variables}
        tree = self._tree()
        found = _first_undefined(tree, env)
        whole = self.values(**samples)  # as CasADi computes it, which is what a run uses
        bad_whole = np.flatnonzero(~np.isfinite(whole))
        if found is None or (bad_whole.size and bad_whole[0] < found[0]):
            if bad_whole.size:
                raise InputError(self.key, f"{_short(self.text)} is not finite at {self._where(samples, bad_whole[0])}")
            return
        index, node = found
        where = self._where(samples, index)
        if node is tree.body:
            raise InputError(self.key, f"{_short(self.text)} is not finite at {where}")
        raise InputError(self.key, f"{_short(ast.unparse(node))} is undefined (not finite) at {where}, in "
                                   f"{_short(self.text)}")

    def check_derivatives(self, order: int, variable: str = "t", what: str = "", **samples) -> None:
        """InputError naming the key and the first sample where one of the first ``order``
        derivatives with respect to ``variable`` is not finite (``sqrt(t)`` at t = 0: the sliding
        controllers of Section 3.2 use the exact derivatives of the targets).  ``what`` says who
        needs them, for the message."""
        symbols = {v: self._symbol(v) for v in self.variables}
        expr = self.symbolic(**symbols)
        derivatives = []
        for _ in range(order):
            expr = ca.jacobian(expr, symbols[variable])
            derivatives.append(expr)
        if not derivatives:
            return
        found = self._first_bad(derivatives, samples)
        if found is None:
            return
        index, which = found
        ordinal = ("first", "second", "third")[which] if which < 3 else f"order-{which + 1}"
        need = f" ({what} needs it)" if what else ""
        raise InputError(self.key, f"the {ordinal} derivative of {_short(self.text)} with respect to {variable} is not "
                                   f"finite at {self._where(samples, index)}{need}")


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
#: one SX symbol per variable name, shared by the checks
_SYMBOLS: dict[str, ca.SX] = {}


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
