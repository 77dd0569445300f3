"""Small validators that name the offending key in every error."""

from __future__ import annotations

import math
from typing import Any

from workbench.errors import InputError


#: the largest magnitude of an integer literal accepted anywhere in a scenario (TOML or ``--set``):
#: 2**64 - 1, the largest seed (TOML itself promises 64-bit integers; Python's reader accepts any)
MAX_INTEGER = 2**64 - 1


def check_integers(value: Any, key: str) -> None:
    """InputError naming the dotted key of the first integer whose magnitude exceeds
    :data:`MAX_INTEGER` (a 300-digit literal would overflow float conversions later).  Walks
    nested tables and arrays without recursion."""
    stack = [(value, key)]
    while stack:
        node, where = stack.pop()
        if isinstance(node, bool):
            continue
        if isinstance(node, int):
            if abs(node) > MAX_INTEGER:
                raise InputError(where or "scenario", f"integer literal of about {int(node.bit_length() * 0.30103) + 1} digits "
                                                      "is out of range "
                                                      f"(at most 2**64 - 1 = {MAX_INTEGER} in magnitude)")
        elif isinstance(node, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in node.items())
        elif isinstance(node, (list, tuple)):
            stack.extend((v, f"{where}[{i + 1}]") for i, v in enumerate(node))


def number(value: Any, key: str, *, minimum: float | None = None, strict: bool = False,
           allow_inf: bool = False, nonzero: bool = False) -> float:
    """A finite real number, optionally bounded below (strictly if ``strict``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(key, f"expected a number, got {_short(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise InputError(key, "number too large") from None
    if math.isnan(value):
        raise InputError(key, "must be a number, got nan")
    if math.isinf(value) and not allow_inf:
        raise InputError(key, f"must be finite, got {value}")
    if minimum is not None:
        if strict and not value > minimum:
            raise InputError(key, f"must be > {minimum:g}, got {value:g}")
        if not strict and not value >= minimum:
            raise InputError(key, f"must be >= {minimum:g}, got {value:g}")
    if nonzero and value == 0:
        raise InputError(key, "must be nonzero")
    return value


def integer(value: Any, key: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """A whole number (an integral float such as ``1e3`` is accepted; ``2.7`` is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(key, f"expected a whole number, got {_short(value)}")
    if isinstance(value, float):
        if not math.isfinite(value) or not value.is_integer():
            raise InputError(key, f"must be a whole number, got {value!r}")
        value = int(value)
    if minimum is not None and value < minimum:
        raise InputError(key, f"must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise InputError(key, f"must be <= {maximum}, got {value}")
    return value


def string(value: Any, key: str, *, allowed=None) -> str:
    """A string (``allowed``: one of these names); an array, a table or a number is an error
    naming ``key`` (never a ``TypeError: unhashable type`` further on)."""
    if not isinstance(value, str):
        raise InputError(key, f"expected a string, got {_short(value)}")
    if allowed is not None and value not in allowed:
        raise InputError(key, f"must be one of {', '.join(allowed)}, got {_short(value)}")
    return value


def _short(value: Any, width: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 4] + " ..."


def vector(value: Any, key: str, length: int, **kw) -> tuple[float, ...]:
    """A list of ``length`` numbers, or one number broadcast to that length."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * length
    if not isinstance(value, (list, tuple)):
        raise InputError(key, f"expected a number or a list of {length} numbers, got {_short(value)}")
    if len(value) != length:
        raise InputError(key, f"expected {length} values, got {len(value)}")
    return tuple(number(v, f"{key}[{i + 1}]", **kw) for i, v in enumerate(value))


def per_input(value: Any, key: str, M: int, n: int, **kw) -> tuple[float, ...]:
    """Input values of a swarm of M agents in n dimensions (N = n·M inputs, agent-major: agent 1's
    n axes first): 1 number (every input), M (one per agent, broadcast to its n axes -- the
    per-agent broadcast of the other per-agent values) or N (one per input)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, (list, tuple)):
        raise InputError(key, f"expected a number or a list of {M} (per agent) or {n * M} (per input) numbers, "
                              f"got {_short(value)}")
    if len(value) not in (1, M, n * M):
        raise InputError(key, f"expected 1, {M} (per agent) or {n * M} (per input) values, got {len(value)}")
    vals = [number(v, key if len(value) == 1 else f"{key}[{i + 1}]", **kw) for i, v in enumerate(value)]
    if len(vals) == 1:
        return tuple(vals * (n * M))
    if len(vals) == M and M != n * M:
        return tuple(v for v in vals for _ in range(n))
    return tuple(vals)


def matrix(value: Any, key: str, rows: int, cols: int) -> tuple[tuple[float, ...], ...]:
    """A ``rows`` × ``cols`` nested list of finite numbers."""
    if not isinstance(value, (list, tuple)) or len(value) != rows:
        raise InputError(key, f"expected {rows} rows of {cols} numbers")
    return tuple(vector(r, f"{key}[{i + 1}]", cols) if isinstance(r, (list, tuple))
                 else _row_error(key, i, cols) for i, r in enumerate(value))


def _row_error(key: str, i: int, cols: int):
    raise InputError(f"{key}[{i + 1}]", f"expected a list of {cols} numbers")


def choice(value: Any, key: str, enum_type):
    """One member of ``enum_type``, given by its value string."""
    allowed = ", ".join(m.value for m in enum_type)
    if not isinstance(value, str):
        raise InputError(key, f"must be one of {allowed}, got {_short(value)}")
    try:
        return enum_type(value)
    except ValueError:
        raise InputError(key, f"must be one of {allowed}, got {_short(value)}") from None


def table(raw: dict, key: str) -> dict:
    if not isinstance(raw, dict):
        raise InputError(key, f"expected a table, got {_short(raw)}")
    return raw


def no_unknown_keys(raw: dict, allowed: set[str], prefix: str) -> None:
    for k in raw:
        if k not in allowed:
            name = f"{prefix}.{k}" if prefix else k
            raise InputError(name, f"unknown key (allowed: {', '.join(sorted(allowed))})")
