"""TOML reading on every supported Python: :mod:`tomllib` (3.11+) or its backport ``tomli`` (3.10).

Import ``tomllib`` from here, never directly: ``from workbench._toml import tomllib``.
"""

from __future__ import annotations

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10 (pyproject declares tomli there)
    import tomli as tomllib

__all__ = ["tomllib"]
