"""The one way the library reads a file a user points at: bounded, and refused with an
:class:`~workbench.errors.InputError` naming the file before anything is read.

Every reader of user input (scenario TOML, identification CSVs, the WMR geometry TOML, servo
parameter and prior JSON, input schedules, resume files) goes through :func:`read_bytes` /
:func:`read_text`, and the structured formats through :func:`read_json` and :func:`read_toml`:

- the path must name an existing **regular file** (a symlink to one is fine): folders, FIFOs,
  character and block devices (``/dev/zero``, ``/dev/urandom``) and sockets are refused by
  ``stat`` alone, so nothing blocks and nothing is streamed into memory;
- the file must be at most :func:`max_file_bytes` long (default :data:`MAX_FILE_BYTES`, 256 MiB;
  the environment variable ``WORKBENCH_MAX_INPUT_BYTES`` overrides it), checked before reading and
  again on the bytes read (a file that grows while it is read);
- text must be UTF-8;
- JSON and TOML documents may nest at most :data:`MAX_DEPTH` (64) arrays or tables deep; a deeper
  document is refused without a ``RecursionError``.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path
from typing import Any

from workbench._toml import tomllib
from workbench.errors import InputError

#: default size cap of a file a user points at (bytes)
MAX_FILE_BYTES = 256 << 20
#: environment variable overriding :data:`MAX_FILE_BYTES` (a positive integer number of bytes)
MAX_BYTES_ENV = "WORKBENCH_MAX_INPUT_BYTES"
#: deepest nesting of arrays/objects (JSON) or arrays/tables (TOML) accepted
MAX_DEPTH = 64


def max_file_bytes() -> int:
    """The size cap in force: ``WORKBENCH_MAX_INPUT_BYTES`` if set (an integer ≥ 1), else
    :data:`MAX_FILE_BYTES`."""
    text = os.environ.get(MAX_BYTES_ENV)
    if text is None or not text.strip():
        return MAX_FILE_BYTES
    try:
        value = int(text.strip())
    except ValueError:
        raise InputError(MAX_BYTES_ENV, f"expected a number of bytes, got {text!r}") from None
    if value < 1:
        raise InputError(MAX_BYTES_ENV, f"expected a number of bytes >= 1, got {text!r}")
    return value


def file_kind(mode: int) -> str:
    """What a non-regular ``st_mode`` is, in words ("a FIFO (named pipe)", "a character device", ...)."""
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def regular_file(path: str | os.PathLike, key: str | None = None, *, what: str = "file",
                 max_bytes: int | None = None) -> Path:
    """``path`` as a :class:`~pathlib.Path` if it names an existing regular file within the size
    cap (``max_bytes``, a reader's own smaller cap, else :func:`max_file_bytes`); else an
    :class:`InputError` naming ``key`` (default: the path).  Reads nothing."""
    p = Path(path)
    label = str(path) if key is None else key
    if str(path) == "":
        raise InputError(label or "path", f"an empty path is not a {what}")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputError(label, f"{what} not found: {str(path)!r}") from None
    except NotADirectoryError:
        raise InputError(label, f"{what} not found (a parent is not a folder): {str(path)!r}") from None
    except OSError as exc:
        raise InputError(label, f"cannot be read ({exc.strerror or type(exc).__name__})") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(label, f"is {file_kind(st.st_mode)}, not a {what}")
    cap = _cap(max_bytes)
    if st.st_size > cap:
        raise InputError(label, f"is {st.st_size} bytes, over the {cap}-byte cap for a {what} "
                                f"(set {MAX_BYTES_ENV} to raise it)")
    return p


def _cap(max_bytes: int | None) -> int:
    cap = max_file_bytes()
    return cap if max_bytes is None else min(int(max_bytes), cap)


def read_bytes(path: str | os.PathLike, key: str | None = None, *, what: str = "file",
               max_bytes: int | None = None) -> bytes:
    """The bytes of a regular file within the size cap (see :func:`regular_file`)."""
    p = regular_file(path, key, what=what, max_bytes=max_bytes)
    label = str(path) if key is None else key
    cap = _cap(max_bytes)
    try:
        with open(p, "rb") as fh:
            data = fh.read(cap + 1)
    except OSError as exc:
        raise InputError(label, f"cannot be read ({exc.strerror or type(exc).__name__})") from None
    if len(data) > cap:
        raise InputError(label, f"grew past the {cap}-byte cap for a {what} while it was read")
    return data


def read_text(path: str | os.PathLike, key: str | None = None, *, what: str = "file",
              max_bytes: int | None = None) -> str:
    """The UTF-8 text of a regular file within the size cap (a leading BOM is dropped)."""
    data = read_bytes(path, key, what=what, max_bytes=max_bytes)
    label = str(path) if key is None else key
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(label, f"not UTF-8 text (byte {exc.start})") from None
    return text[1:] if text.startswith("\ufeff") else text


def check_depth(obj: Any, key: str, max_depth: int = MAX_DEPTH) -> None:
    """Refuse ``obj`` (parsed JSON/TOML) nested deeper than ``max_depth`` containers (iterative:
    no recursion, whatever the depth)."""
    stack = [(obj, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        if depth > max_depth:
            raise InputError(key, f"nested more than {max_depth} levels deep")
        stack.extend((c, depth + 1) for c in children)


_BRACKETS = re.compile(r"[^\[\]{}]+")


def _text_depth(text: str) -> int:
    """An upper bound of the bracket nesting of JSON/TOML ``text`` (strings are not skipped, so
    brackets inside strings count too: only ever an over-estimate, used to refuse before parsing
    what the parser could not take; the exact check is :func:`check_depth` afterwards)."""
    depth = best = 0
    for ch in _BRACKETS.sub("", text):
        if ch in "[{":
            depth += 1
            if depth > best:
                best = depth
        elif ch in "]}":
            depth = max(depth - 1, 0)
    return best


#: bracket nesting refused before parsing (far below CPython's recursion limit, far above any
#: real document's nesting: string contents also count towards it)
_PARSE_DEPTH = 512


def parse_json(text: str, key: str) -> Any:
    """JSON ``text`` parsed, with :data:`MAX_DEPTH` enforced; errors name ``key``.  ``NaN`` and
    ``Infinity`` literals are refused (they are not JSON)."""
    if _text_depth(text) > _PARSE_DEPTH:
        raise InputError(key, f"not valid JSON: nested more than {MAX_DEPTH} levels deep")

    def no_constant(name):
        raise ValueError(f"{name} is not a JSON value")

    try:
        doc = json.loads(text, parse_constant=no_constant)
    except RecursionError:
        raise InputError(key, f"not valid JSON: nested more than {MAX_DEPTH} levels deep") from None
    except (ValueError, MemoryError) as exc:
        raise InputError(key, f"not valid JSON ({exc})") from None
    check_depth(doc, key)
    return doc


def parse_toml(text: str, key: str) -> dict:
    """TOML ``text`` parsed, with :data:`MAX_DEPTH` enforced; errors name ``key``."""
    if _text_depth(text) > _PARSE_DEPTH:
        raise InputError(key, f"not valid TOML: nested more than {MAX_DEPTH} levels deep")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(key, f"not valid TOML: {exc}") from None
    except (RecursionError, MemoryError):
        raise InputError(key, f"not valid TOML: nested more than {MAX_DEPTH} levels deep") from None
    except ValueError as exc:  # e.g. an integer literal past Python's int-string limit
        raise InputError(key, f"not valid TOML: {exc}") from None
    check_depth(doc, key)
    return doc


def read_json(path: str | os.PathLike, key: str | None = None, *, what: str = "JSON file",
              max_bytes: int | None = None) -> Any:
    """A JSON file a user points at, bounded (see the module docstring)."""
    return parse_json(read_text(path, key, what=what, max_bytes=max_bytes), str(path) if key is None else key)


def read_toml(path: str | os.PathLike, key: str | None = None, *, what: str = "TOML file",
              max_bytes: int | None = None) -> dict:
    """A TOML file a user points at, bounded (see the module docstring)."""
    return parse_toml(read_text(path, key, what=what, max_bytes=max_bytes), str(path) if key is None else key)


__all__ = ["file_kind", "MAX_FILE_BYTES", "MAX_BYTES_ENV", "MAX_DEPTH", "max_file_bytes", "regular_file", "read_bytes",
           "read_text", "read_json", "read_toml", "parse_json", "parse_toml", "check_depth"]
