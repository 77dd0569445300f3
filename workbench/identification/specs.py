"""Parsing of the ``--fix NAME=VALUE`` and ``--bounds NAME=LO:HI`` option values.

Each option may be repeated and may hold several comma-separated items.  In bounds either side
may be empty (``a2=0:`` is ``a2 >= 0``).  Unknown names and malformed items raise
:class:`~workbench.errors.InputError` naming the item.

:class:`ServoLimits` and :func:`check_servo_parameters` hold the physical limits of the servo
parameters of (157), the one check of every servo value a user gives (``generate-data --set``,
``identify --initial``/``--fix``, the WMR swarm's ``--servo-params`` file).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


# --- physical limits of the servo parameters (157) ------------------------------------------------

@dataclass(frozen=True)
class ServoLimits:
    """Documented physical limits of the parameters of (157), ``domega/dt = a1 U - a2 omega -
    a3 sgn(omega)``, for a value a user gives (``generate-data --set``, ``identify --initial`` /
    ``--fix``, the WMR swarm's ``--servo-params`` file):

    * every value finite;
    * ``0 < a1 <= a1_max`` (rad/s^2/V): a1 = 0 is a motor without gain, a1 < 0 one wired backwards;
    * ``0 <= a2 <= a2_max`` (1/s): a2 < 0 is an unstable motor; a2 = a2_max is a 1 ms time
      constant, far below any camera's sample period (and within the RK4 step of the synthetic
      data, 0.5 ms);
    * ``|a3| <= a3_max`` (rad/s^2).  The sign of a3 is **not** restricted: a Coulomb term
      ``a3 >= 0`` opposes the motion, but Tables 4 and 9, the defaults of ``generate-data`` and of
      the WMR swarm, print negative a3 (ERRATA 11: an identifiability artefact, not physics), and
      refusing a value the defaults carry would contradict them.

    Table 4 (a1 = 329, a2 = 12, a3 = -1.7) and Table 9 (a1 = 23-30, a2 = 0.7-0.9) lie far inside.
    """

    a1_max: float = 1e4
    a2_max: float = 1e3
    a3_max: float = 1e3


SERVO_LIMITS = ServoLimits()


def finite_number(value, key: str, what: str) -> float:
    """``value`` (a JSON/TOML number, never a bool or a string) as a finite float; else an
    :class:`InputError` naming ``key`` that says which ``what`` was wrong."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(key, f"{what} must be a number, got {value!r}"[:300])
    try:
        x = float(value)
    except OverflowError:
        raise InputError(key, f"{what} is too large (not a finite float)") from None
    if not math.isfinite(x):
        raise InputError(key, f"{what} must be finite, got {value!r}")
    return x


def check_servo_parameter(name: str, value, key: str, *, limits: ServoLimits = SERVO_LIMITS) -> float:
    """``value`` of servo parameter ``name`` (``a1``, ``a2``, ``a3``, or a WMR wheel's ``a1_R``
    ...) as a float within :class:`ServoLimits`; else an :class:`InputError` naming ``key``."""
    x = finite_number(value, key, name)
    base = name.split("_")[0]
    if base == "a1" and not 0 < x <= limits.a1_max:
        why = "a motor without gain" if x == 0 else ("a motor wired backwards" if x < 0 else "beyond the cap")
        raise InputError(key, f"{name} = {x:g} ({why}): the input gain must satisfy 0 < {name} <= "
                              f"{limits.a1_max:g} rad/s^2/V")
    if base == "a2" and not 0 <= x <= limits.a2_max:
        why = "an unstable motor" if x < 0 else "beyond the cap"
        raise InputError(key, f"{name} = {x:g} ({why}): the damping must satisfy 0 <= {name} <= "
                              f"{limits.a2_max:g} 1/s")
    if base == "a3" and not abs(x) <= limits.a3_max:
        raise InputError(key, f"{name} = {x:g}: the Coulomb term must satisfy |{name}| <= {limits.a3_max:g} rad/s^2")
    return x


def check_servo_parameters(values: dict, key_of=None, *, limits: ServoLimits = SERVO_LIMITS) -> dict:
    """Every entry of ``{name: value}`` checked by :func:`check_servo_parameter`; ``key_of(name)``
    names the key of an error (default: the name)."""
    return {n: check_servo_parameter(n, v, key_of(n) if key_of else n, limits=limits) for n, v in values.items()}
