"""Parsing of the ``--fix NAME=VALUE`` and ``--bounds NAME=LO:HI`` option values.

Each option may be repeated and may hold several comma-separated items.  In bounds either side
may be empty (``a2=0:`` is ``a2 >= 0``).  Unknown names and malformed items raise
:class:`~workbench.errors.InputError` naming the item.
"""

from __future__ import annotations

import math

from workbench.errors import InputError


def _items(values):
    for v in values or ():
        for item in str(v).split(","):
            if item.strip():
                yield item.strip()


def _number(option: str, item: str, text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise InputError(option, f"malformed {item!r}: {text!r} is not a number") from None
    if math.isnan(x):
        raise InputError(option, f"malformed {item!r}: NaN is not allowed")
    return x


def _split(option: str, item: str, names, form: str):
    name, eq, value = item.partition("=")
    name = name.strip()
    if not eq or not name or not value.strip():
        raise InputError(option, f"malformed {item!r}; expected {form}")
    if names is not None and name not in names:
        raise InputError(name, f"unknown parameter in {option}; expected one of {', '.join(names)}")
    return name, value.strip()


def parse_assignments(option: str, values, names=None) -> dict:
    """``["a3=0", "a1=300,a2=12"]`` -> ``{"a3": 0.0, "a1": 300.0, "a2": 12.0}``."""
    out = {}
    for item in _items(values):
        name, value = _split(option, item, names, "NAME=VALUE, e.g. a3=0")
        x = _number(option, item, value)
        if not math.isfinite(x):
            raise InputError(option, f"malformed {item!r}: the value must be finite")
        if name in out and out[name] != x:
            raise InputError(name, f"given twice in {option} with different values ({out[name]:g} and {x:g})")
        out[name] = x
    return out


def parse_bounds(values, names=None) -> dict:
    """``["a2=0:100", "a3=:5"]`` -> ``{"a2": (0.0, 100.0), "a3": (-inf, 5.0)}``."""
    out = {}
    for item in _items(values):
        name, value = _split("--bounds", item, names, "NAME=LO:HI, e.g. a2=0:100")
        lo_s, colon, hi_s = value.partition(":")
        if not colon:
            raise InputError("--bounds", f"malformed {item!r}; expected NAME=LO:HI, e.g. a2=0:100")
        lo = _number("--bounds", item, lo_s) if lo_s.strip() else -math.inf
        hi = _number("--bounds", item, hi_s) if hi_s.strip() else math.inf
        if not lo < hi:
            raise InputError("--bounds", f"malformed {item!r}: the lower bound must be below the upper bound")
        if name in out and out[name] != (lo, hi):
            raise InputError(name, f"given twice in --bounds with different ranges")
        out[name] = (lo, hi)
    return out
