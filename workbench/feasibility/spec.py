"""Grid specifications: ``--T SPEC`` and ``--J SPEC``.

A SPEC is either ``start:stop:count`` (``count`` equally spaced values from ``start`` to
``stop`` inclusive, like ``numpy.linspace``; ``count = 1`` gives ``start`` alone) or a comma
list ``5,10,20``.  Every value must be a finite number > 0 (T_des and J_des of (147)-(148));
duplicates are refused.  Bad input raises :class:`~workbench.errors.InputError`.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.errors import InputError


#: most values one SPEC may give (the grid's size is checked again as a whole)
MAX_COUNT = 1_000_000


def _number(text: str, option: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(option, f"{what} {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(option, f"{what} must be finite, got {text.strip()!r}")
    return value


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
        c = parts[2].strip()
        try:
            count = int(c)
        except ValueError:
            raise InputError(option, f"count {c!r} is not a whole number") from None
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
