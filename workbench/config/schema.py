"""Settings declared once (issue 22): a setting's TOML key, type, default, unit and validator in one place.

A setting is a field of a frozen settings dataclass made by :func:`setting` (its annotation is
the type, its default the field's default), or a :class:`Setting` of its own for a key that fills
no field (``agents.count``, ``allocation.u_min``).  A :class:`Table` gathers the settings of one
TOML table (:meth:`Table.of` reads them off a dataclass), and everything else derives from it:

- the keys the table accepts: :meth:`Table.check_keys` (the ``unknown key (allowed: ...)`` error);
- the keys an override may add to a file that leaves them out: :meth:`Table.optional_keys`
  (``--set``, :func:`workbench.config.scenario.apply_overrides`), and the tables it may add
  (:meth:`Table.optional_tables`);
- the defaults the loader falls back on: :meth:`Table.value` reads ``raw.get(key, default)``,
  which is what ``workbench scenarios show`` prints (:func:`workbench.config.scenario.defaults_read`
  records those reads);
- the typed, validated values: each setting's ``check(value, key, got)``, given the dotted key
  for its errors and ``got``, the loader's context (``M``, ``n``, ...) and the values of the
  settings read before it in the table (so a check may compare ``dt`` with ``t_final``).

A table that validates keys jointly (the box ``u_min``/``u_max`` of (146)) declares those keys
without a ``check`` and reads them with :meth:`Table.raw` in its loader.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum
from typing import Any, Callable, Mapping

from workbench.config import validate as V
from workbench.errors import InputError

__all__ = ["REQUIRED", "Derived", "Setting", "setting", "Table", "number", "whole", "choice", "text", "flag",
           "vector", "matrix"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: the default of a setting the file must give (its absence is the error ``KEY: missing``)
REQUIRED = _Required()
#: the metadata key of a :func:`setting` field
_METADATA = "workbench.setting"

#: ``check(value, dotted key, got) -> typed value``
Check = Callable[[Any, str, Mapping[str, Any]], Any]


@dataclass(frozen=True)
class Derived:
    """A default computed when the file leaves the key out, from ``got`` (the context and the
    settings read before it): ``formation.k`` from (31), ``dimension`` from ``agents.x0``."""

    compute: Callable[[Mapping[str, Any]], Any]
    doc: str = ""


@dataclass(frozen=True)
class Setting:
    """One key of a scenario table.

    ``default``: :data:`REQUIRED`, ``None`` (optional, no value: the loader decides), a
    :class:`Derived`, or the value itself (an enum member stands for its TOML spelling, its
    ``value``).  ``check`` turns the TOML value into the typed one (``None``: kept as given, or
    validated by the table's loader with other keys).  ``attribute``: the dataclass field it fills
    (``None`` for a key with no field of its own)."""

    key: str
    default: Any = REQUIRED
    check: Check | None = None
    unit: str = ""
    doc: str = ""
    attribute: str | None = None

    @property
    def optional(self) -> bool:
        """Whether a file may leave the key out."""
        return self.default is not REQUIRED

    def fallback(self, got: Mapping[str, Any]) -> Any:
        """The TOML value the loader uses when the file leaves the key out."""
        if isinstance(self.default, Derived):
            return self.default.compute(got)
        if isinstance(self.default, Enum):
            return self.default.value
        return self.default


def setting(default: Any = REQUIRED, *, check: Check | None = None, unit: str = "", doc: str = "",
            key: str | None = None, bare: bool = False) -> Any:
    """A dataclass field declaring a setting (key: the field's name unless ``key``).

    The field's default is ``default`` (none for :data:`REQUIRED` and :class:`Derived`).  ``bare``:
    the field takes no Python default and is keyword-only, for a TOML default that needs the
    context to become a value (``allocation.weights = 1.0``: M ones)."""
    meta = {_METADATA: Setting(key or "", default, check, unit, doc)}
    if bare or isinstance(default, Derived):
        return dataclasses.field(kw_only=True, metadata=meta)
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True)
class Table:
    """The settings of one TOML table (``name`` its dotted path, ``""`` for the file's top level),
    its sub-tables, and whether a file may leave it out."""

    name: str
    settings: tuple[Setting, ...]
    tables: tuple["Table", ...] = ()
    optional: bool = False

    @classmethod
    def of(cls, name: str, settings_class, *extra: Setting, tables: tuple["Table", ...] = (),
           optional: bool = False) -> "Table":
        """The table of the :func:`setting` fields of ``settings_class`` (in field order), then
        ``extra``."""
        found = []
        for f in dataclasses.fields(settings_class):
            s = f.metadata.get(_METADATA)
            if s is not None:
                found.append(dataclasses.replace(s, key=s.key or f.name, attribute=f.name))
        return cls(name, (*found, *extra), tables, optional)

    def with_settings(self, *extra: Setting, after: str | None = None) -> "Table":
        """This table with more settings, at the end or right after the setting ``after`` (the
        parameters of the family a file names follow its ``family``)."""
        at = len(self.settings) if after is None else [s.key for s in self.settings].index(after) + 1
        return dataclasses.replace(self, settings=(*self.settings[:at], *extra, *self.settings[at:]))

    def without(self, *keys: str) -> "Table":
        return dataclasses.replace(self, settings=tuple(s for s in self.settings if s.key not in keys))

    # ----------------------------------------------------------------- derived
    def keys(self) -> set[str]:
        """Every key the table accepts: its settings and its sub-tables."""
        return {s.key for s in self.settings} | {t.name.rpartition(".")[2] for t in self.tables}

    def __getitem__(self, key: str) -> Setting:
        for s in self.settings:
            if s.key == key:
                return s
        raise KeyError(f"{self.name or 'the top level'} declares no setting {key!r}")

    def dotted(self, key: str) -> str:
        return f"{self.name}.{key}" if self.name else key

    def optional_keys(self) -> set[str]:
        """The dotted keys of this table and its sub-tables that a file may leave out."""
        out = {self.dotted(s.key) for s in self.settings if s.optional}
        for t in self.tables:
            out |= t.optional_keys()
        return out

    def optional_tables(self) -> set[str]:
        """The dotted names of the sub-tables a file may leave out."""
        out = set()
        for t in self.tables:
            out |= {t.name} if t.optional else set()
            out |= t.optional_tables()
        return out

    # ----------------------------------------------------------------- reading
    def check_keys(self, raw: dict) -> None:
        """An :class:`InputError` naming the first key the table does not declare."""
        V.no_unknown_keys(raw, self.keys(), self.name)

    def require(self, raw: dict, keys=None) -> None:
        """``KEY: missing`` for the first required setting (of ``keys``, default all) not in ``raw``."""
        for s in self.settings:
            if not s.optional and (keys is None or s.key in keys) and s.key not in raw:
                raise InputError(self.dotted(s.key), "missing")

    def raw(self, raw: dict, key: str, got: Mapping[str, Any] | None = None) -> Any:
        """The file's value of ``key``, else its declared default (read with ``raw.get``)."""
        s = self[key]
        if s.key in raw:
            return raw[s.key]
        if not s.optional:
            raise InputError(self.dotted(key), "missing")
        return raw.get(s.key, s.fallback(got or {}))

    def value(self, raw: dict, key: str, got: Mapping[str, Any] | None = None) -> Any:
        """The validated value of ``key`` (``None`` for an optional key without a value)."""
        s = self[key]
        value = self.raw(raw, key, got)
        if s.check is None or (value is None and s.default is None):
            return value
        return s.check(value, self.dotted(key), got or {})

    def read(self, raw: dict, **context) -> dict[str, Any]:
        """Every setting of the table, validated, by key: unknown keys first, then missing ones,
        then each value in declaration order (each check sees ``context`` and the values before it)."""
        clash = set(context) & {s.key for s in self.settings}
        if clash:
            raise TypeError(f"context names {sorted(clash)} are settings of [{self.name}]")  # a loader's mistake
        self.check_keys(raw)
        self.require(raw)
        got = dict(context)
        out = {}
        for s in self.settings:
            out[s.key] = got[s.key] = self.value(raw, s.key, got)
        return out

    def make(self, settings_class, read: Mapping[str, Any], **more):
        """``settings_class`` from the values :meth:`read` returned (the settings with a field)."""
        return settings_class(**{s.attribute: read[s.key] for s in self.settings if s.attribute}, **more)


# ----------------------------------------------------------------------------- checks
def number(**kw) -> Check:
    """A finite real number (:func:`workbench.config.validate.number` with ``kw``)."""
    return lambda value, key, got: V.number(value, key, **kw)


def whole(**kw) -> Check:
    """A whole number (:func:`workbench.config.validate.integer` with ``kw``)."""
    return lambda value, key, got: V.integer(value, key, **kw)


def choice(enum_type) -> Check:
    """A member of ``enum_type`` given by its value (its TOML spelling)."""
    return lambda value, key, got: V.choice(value, key, enum_type)


def text() -> Check:
    """A string."""
    return lambda value, key, got: V.string(value, key)


def flag() -> Check:
    """``true`` or ``false``."""
    def check(value, key, got):
        if not isinstance(value, bool):
            raise InputError(key, f"must be true or false, got {value!r}")
        return value

    return check


def vector(length: str, **kw) -> Check:
    """``got[length]`` numbers, or one broadcast (:func:`workbench.config.validate.vector`)."""
    return lambda value, key, got: V.vector(value, key, got[length], **kw)


def matrix(rows: str, cols: str) -> Check:
    """A ``got[rows]`` × ``got[cols]`` nested list of numbers."""
    return lambda value, key, got: V.matrix(value, key, got[rows], got[cols])
