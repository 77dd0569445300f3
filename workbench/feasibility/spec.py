"""Grid specifications: ``--T SPEC`` and ``--J SPEC``.

A SPEC is either ``start:stop:count`` (``count`` equally spaced values from ``start`` to
``stop`` inclusive, like ``numpy.linspace``; ``count = 1`` gives ``start`` alone) or a comma
list ``5,10,20``.  Every value must be a finite number > 0 (T_des and J_des of (147)-(148));
duplicates are refused.  Bad input raises :class:`~workbench.errors.InputError`.

Numbers are read strictly (:func:`number_text`, :func:`whole_number_text`): ASCII decimal
notation only (``10``, ``12.5``, ``1e-3``); Python's ``float``/``int`` would also take ``1_0``,
`` 5 ``, ``infinity`` or other scripts' digits, which are refused here.
"""

from __future__ import annotations

import math
import re

import numpy as np

from workbench.errors import InputError


#: most values one SPEC may give (the grid's size is checked again as a whole)
MAX_COUNT = 1_000_000


#: a number in ASCII decimal notation (what ``repr`` of a float writes, and what a user types)
DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,6})?")
_WHOLE = re.compile(r"[+-]?[0-9]{1,18}")


def number_text(text: str, key: str, what: str = "value") -> float:
    """A finite number written in decimal notation (``12.5``, ``1e-3``); else an InputError
    naming ``key``.  ``inf``, ``nan``, ``1_0``, blanks inside and numbers that overflow are refused."""
    t = text.strip() if isinstance(text, str) else text
    if not isinstance(t, str) or not DECIMAL.fullmatch(t):
        if isinstance(t, str) and t.lstrip("+-").lower() in ("inf", "infinity", "nan"):
            raise InputError(key, f"{what} must be finite, got {t!r}")
        raise InputError(key, f"{what} {text!r} is not a number (decimal notation, e.g. 12.5 or 1e-3)")
    value = float(t)
    if not math.isfinite(value):
        raise InputError(key, f"{what} must be finite, got {t!r}")
    return value


def whole_number_text(text: str, key: str, what: str = "value") -> int:
    """A whole number in decimal digits (at most 18 of them); else an InputError naming ``key``."""
    t = text.strip() if isinstance(text, str) else text
    if not isinstance(t, str) or not _WHOLE.fullmatch(t):
        raise InputError(key, f"{what} {text!r} is not a whole number")
    return int(t)


def _number(text: str, option: str, what: str) -> float:
    return number_text(text, option, what)


def parse_spec(text: str, option: str = "SPEC", quantity: str = "value") -> tuple[float, ...]:
    """Parse a SPEC into a tuple of floats.

    Parameters
    ----------
    text : str
        ``start:stop:count`` or ``v1,v2,...``.
    option : str
        The option name for error messages (``--T``).
    quantity : str
        What the values are (``T``), for error messages.
    """
    if not isinstance(text, str) or not text.strip():
        raise InputError(option, "empty SPEC; expected start:stop:count or a comma list")
    s = text.strip()
    if ":" in s:
        parts = s.split(":")
        if len(parts) != 3:
            raise InputError(option, f"{s!r}: expected start:stop:count")
        start = _number(parts[0], option, "start")
        stop = _number(parts[1], option, "stop")
        count = whole_number_text(parts[2], option, "count")
        if count < 1:
            raise InputError(option, f"count must be >= 1, got {count}")
        if count > MAX_COUNT:
            raise InputError(option, f"count must be <= {MAX_COUNT}, got {count}")
        if count == 1:
            values = (start,)
        else:
            if start == stop:
                raise InputError(option, f"start = stop = {start:g} with count {count} repeats one value")
            values = tuple(float(v) for v in np.linspace(start, stop, count))
    else:
        items = s.split(",")
        if len(items) > MAX_COUNT:
            raise InputError(option, f"more than {MAX_COUNT} values")
        if any(not it.strip() for it in items):
            raise InputError(option, f"{s!r}: empty item in the comma list")
        values = tuple(_number(it, option, "value") for it in items)
        if len(set(values)) != len(values):
            raise InputError(option, f"{s!r}: a value is repeated")
    bad = [v for v in values if v <= 0]
    if bad:
        raise InputError(option, f"{quantity} must be > 0, got {bad[0]:g}")
    return values
