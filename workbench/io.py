"""File output shared by every verb: atomic files and the output-folder rules.

A result file is either complete or absent: it is written to a temporary file in the same folder
and renamed into place.  :class:`OutputFolder` applies the output-folder rules of every verb
(checked and locked before computing, never written when not empty without ``--force``, replaced
atomically, unique default names, sanitised names); :func:`staged_directory` is the report
folder of a study; :func:`check_output_file` checks a single result file (``generate-data``).

Never destroy what the run did not make (``docs/cli.md``, "Output locations, --force and
--resume"): a result replaces only a regular file or a run folder, never a device, FIFO, socket
or a link to one (:func:`_writable_file`, also in the atomic writer); every run folder's
``run.json`` lists what the run wrote (:data:`FILES_ENTRY`), and ``--force`` replaces a folder only
when nothing else is in it (anything else is named); ``keep`` (``--resume``) continues only a
folder a run wrote.  Path texts are checked first (:func:`check_location`).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import stat
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterator

from workbench.errors import InputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file + rename), with the usual
    permissions (0666 less the umask, not mkstemp's 0600)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically, like :func:`atomic_write_text` (a figure's PNG, PDF
    or SVG: :func:`workbench.plots.save_figure`)."""
    path = _writable_file(Path(path), str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False, default=_json_default) + "\n")


def atomic_write_csv(path: str | os.PathLike, frame) -> Path:
    """Write a :class:`pandas.DataFrame` as CSV (no index), atomically
    (:func:`workbench.csv_text.csv_text`)."""
    from workbench.csv_text import csv_text

    return atomic_write_text(path, csv_text(frame))


def _json_default(obj: Any):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# --------------------------------------------------------------------------- locations
#: longest name of one path component (bytes, Linux NAME_MAX) and of a whole path (PATH_MAX - 1)
NAME_MAX = 255
PATH_MAX = 4095


def check_location(path: str | os.PathLike, key: str, what: str = "folder") -> Path:
    """``path`` as a :class:`~pathlib.Path` if its text can name a location: not empty (``--out ''``
    would otherwise be the current folder), no NUL byte, no component longer than :data:`NAME_MAX`
    bytes and at most :data:`PATH_MAX` bytes in all; else an :class:`InputError` naming ``key``."""
    text = os.fspath(path)
    if isinstance(text, bytes):  # pragma: no cover - the CLI passes str
        text = os.fsdecode(text)
    if text == "":
        raise InputError(key, f"an empty path names no {what}")
    if "\0" in text:
        raise InputError(key, "a path cannot hold a NUL character")
    raw = os.fsencode(text)
    if len(raw) > PATH_MAX:
        raise InputError(key, f"path is {len(raw)} bytes long, at most {PATH_MAX}")
    for part in raw.split(b"/"):
        if len(part) > NAME_MAX:
            raise InputError(key, f"the name {_short(os.fsdecode(part))} is {len(part)} bytes long, at most {NAME_MAX}")
    return Path(text)


def _short(name: str, width: int = 40) -> str:
    return repr(name) if len(name) <= width else repr(name[:width - 4] + " ...")


def _stat(path: Path, key: str, follow: bool = True):
    """``os.stat``/``os.lstat`` of ``path``; None if it does not exist; other failures (a search
    permission, a loop of links) are an InputError naming ``key``."""
    try:
        return os.stat(path) if follow else os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as exc:
        raise InputError(key, f"cannot look at {path} ({exc.strerror or type(exc).__name__})") from None


def kind(mode: int) -> str:
    """What a ``st_mode`` names, for messages: a folder, a FIFO, a character device, ..."""
    from workbench.readers import file_kind

    return "a regular file" if stat.S_ISREG(mode) else file_kind(mode)


def _writable_file(path: Path, key: str) -> Path:
    """Where a result file for ``path`` goes: ``path`` itself (absent or a regular file) or, for a
    symbolic link to a regular file, the file it names (written like a shell's ``>``).  A folder,
    FIFO, device or socket, a link to one or a dangling link is refused by name: a result never
    replaces anything but a regular file."""
    st = _stat(path, key, follow=False)
    if st is None:
        return path
    if stat.S_ISLNK(st.st_mode):
        target = _stat(path, key)
        if target is None:
            raise InputError(key, f"{path} is a dangling symbolic link")
        if not stat.S_ISREG(target.st_mode):
            raise InputError(key, f"{path} is a symbolic link to {kind(target.st_mode)} "
                                  f"({os.path.realpath(path)}); a result replaces only a regular file")
        return Path(os.path.realpath(path))
    if not stat.S_ISREG(st.st_mode):
        raise InputError(key, f"{path} is {kind(st.st_mode)}; a result replaces only a regular file")
    return path


# --------------------------------------------------------------------------- output folders
#: the provenance file every run folder gets; its presence marks a folder a run wrote
RUN_RECORD = "run.json"
_LOCK_HINT = "another run is writing it"


def safe_name(name: str, fallback: str = "run", max_length: int = 80) -> str:
    """``name`` made safe as one path component: letters, digits and ``_ . + -`` only, no leading
    dot or dash, at most ``max_length`` characters (``../../x`` becomes ``x``)."""
    text = re.sub(r"[^A-Za-z0-9_.+-]+", "_", str(name))
    text = re.sub(r"\.{2,}", "_", text).lstrip(".-_")[:max_length].rstrip("._")
    return text or fallback


def run_record(argv: list[str] | None = None, **extra) -> dict:
    """The content of ``run.json``: the command line, working folder, versions and time.

    ``argv``: the arguments of a ``workbench`` verb; without it, the command of this process."""
    import platform
    import shlex
    import time

    from workbench import __version__

    if argv is not None:  # a verb's arguments (cli/main.py passes them)
        args, command = list(argv), shlex.join(["workbench", *argv])
    elif Path(sys.argv[0]).name in ("workbench", "__main__.py"):
        args, command = sys.argv[1:], shlex.join(["workbench", *sys.argv[1:]])
    else:  # a script, e.g. a study: python studies/section_3_4.py --short
        args, command = sys.argv[1:], shlex.join(["python", *sys.argv])
    return {"command": command, "argv": args, "cwd": os.getcwd(),
            "workbench_version": __version__, "python": platform.python_version(),
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **extra}


def _created_parents(path: Path, key: str) -> list[Path]:
    """Create the missing ancestors of ``path``; returns those created (deepest last)."""
    missing = []
    anc = path.parent
    while (st := _stat(anc, key)) is None:
        if _stat(anc, key, follow=False) is not None:
            raise InputError(key, f"{anc} is a dangling symbolic link")
        missing.append(anc)
        if anc == anc.parent:
            break
        anc = anc.parent
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise InputError(key, f"{anc} is {kind(st.st_mode)}, not a folder")
    created = []
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            if not d.is_dir():
                _remove_empty(created)
                raise InputError(key, f"{d} is a file, not a folder") from None
            continue
        except OSError as exc:
            _remove_empty(created)
            raise InputError(key, f"cannot create {d} ({exc.strerror or type(exc).__name__})") from None
        created.append(d)
    return created


def _remove_empty(folders) -> None:
    for d in reversed(list(folders)):
        with contextlib.suppress(OSError):
            d.rmdir()


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


#: the entry of run.json listing what the run wrote: relative paths, or patterns (``points/*.csv``)
#: for a run that writes in place
FILES_ENTRY = "files"


def _own_leftover(name: str) -> bool:
    """A hidden temporary of this module (an atomic write or a probe cut short by a crash)."""
    return name.startswith(".") and (name.endswith(".tmp") or ".probe" in name)


def _recorded_files(path: Path, key: str) -> list[str] | None:
    """The ``files`` entry of ``path/run.json`` (None if it has none: an older run, or not a run)."""
    from workbench.readers import read_json

    try:
        record = read_json(path / RUN_RECORD, key=f"{path / RUN_RECORD}")
    except InputError:
        return None
    files = record.get(FILES_ENTRY) if isinstance(record, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return files


def foreign_entries(path: Path, patterns: list[str]) -> list[str]:
    """Entries under ``path`` (relative, ``/``-separated) that no pattern of ``patterns`` names:
    what a run did not write.  A folder is descended into when some pattern lies inside it; links,
    FIFOs and devices are always foreign."""
    import fnmatch

    out: list[str] = []
    stack = [(path, "")]
    while stack:
        folder, prefix = stack.pop()
        for e in sorted(folder.iterdir(), key=lambda p: p.name):
            rel = prefix + e.name
            if not prefix and e.name == RUN_RECORD and e.is_file() and not e.is_symlink():
                continue
            if e.is_symlink():
                out.append(rel)
            elif e.is_dir():
                if any(p.startswith(rel + "/") for p in patterns):
                    stack.append((e, rel + "/"))
                else:
                    out.append(rel + "/")
            elif not e.is_file():
                out.append(rel)
            elif not (_own_leftover(e.name) or any(fnmatch.fnmatchcase(rel, p) for p in patterns)):
                out.append(rel)
    return sorted(out)


def _replaceable(path: Path, key: str, require_record: bool = True) -> None:
    """``--force`` replaces only a folder a run wrote holding only what that run wrote.

    With ``require_record`` (every verb): the folder's ``run.json`` must list the run's files
    (:data:`FILES_ENTRY`); anything else in it (a user's ``notes.txt``, a folder, a link) is named
    and the folder is left alone, whole.  Without it (a study's report folder, kept under version
    control): any folder holding only regular files and the subfolders runs write.
    """
    entries = list(path.iterdir())
    if not entries:
        return
    if require_record:
        if not (path / RUN_RECORD).is_file() or (path / RUN_RECORD).is_symlink():
            raise InputError(key, f"{path} is not empty and was not written by workbench (no {RUN_RECORD}); "
                                  f"--force replaces only run folders: remove it yourself or choose another {key}")
        files = _recorded_files(path, key)
        if files is None:
            raise InputError(key, f"{path}/{RUN_RECORD} does not list the files of the run (an older workbench wrote "
                                  f"it): --force cannot tell them from yours; remove the folder yourself or choose "
                                  f"another {key}")
        foreign = foreign_entries(path, files)
        if foreign:
            shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
            raise InputError(key, f"{path} holds what no run wrote ({shown}); --force will not delete it: "
                                  f"move it away or choose another {key}")
        return
    for e in entries:
        if e.name in RUN_SUBFOLDERS and e.is_dir() and not e.is_symlink():  # a run's own subfolder
            _replaceable(e, key, require_record=False)
        elif e.is_symlink() or not e.is_file():
            raise InputError(key, f"{path} holds {e.name!r}, which is not a file a run wrote; "
                                  f"--force will not delete it: remove it yourself or choose another {key}")


#: subfolders a study's report folder may hold (replaced with it): the feasibility scan's certificates
RUN_SUBFOLDERS = frozenset({"points"})


class OutputFolder:
    """An output folder checked, created (or reserved) and locked before anything is computed.

    Rules (every verb): the location is created first, so an unwritable ``--out`` (``/proc/x``, a
    dangling symbolic link, a path under a file) is an :class:`InputError` before computing; a
    non-empty folder is never written without ``force``; with ``force`` it is replaced at once
    (atomically) and only if everything in it is what a run wrote (its run.json lists it); with
    ``keep`` a non-empty folder must have run.json; the folder is locked (``fcntl.flock``) while this
    object is open, so a second writer gets an InputError.  Two modes:

    - :meth:`staged` builds the results in a hidden sibling ``.NAME.*.partial`` and moves it into
      place on success (a complete folder or none; the sibling is removed on failure);
    - :meth:`open_in_place` (durable, appending runs such as a feasibility grid) writes straight
      into the folder; with ``keep=True`` (``--resume``) an existing folder is continued.

    Use as a context manager: on exit, the lock is released and, if nothing was committed, what
    this object created (the reserved folder, missing parents) is removed again.
    """

    def __init__(self, path: str | os.PathLike | None = None, *, force: bool = False, keep: bool = False,
                 key: str = "--out", default: tuple[str | os.PathLike, str] | None = None,
                 record: dict | None = None, require_record: bool = True,
                 hint: str | None = None):
        self.key = key
        hint = hint or f"pass --force to replace it or choose another {key}"
        self.force = force
        self.record = record if record is not None else run_record()
        self.require_record = require_record
        self.committed = False
        self._created: list[Path] = []
        self._reserved = False
        self._fd = None
        if path is None:
            if default is None:
                raise ValueError("give a path or a default (parent, name)")
            path = self._unique(Path(default[0]), safe_name(default[1]))
        else:
            path = check_location(path, key)
            st = _stat(path, key)
            if st is None and _stat(path, key, follow=False) is not None:
                raise InputError(key, f"{path} is a dangling symbolic link")
            if st is not None and not stat.S_ISDIR(st.st_mode):
                raise InputError(key, f"{path} exists and is {kind(st.st_mode)}, not a folder")
            if path.is_symlink():  # a link to a folder: the results go into the folder it names
                path = path.resolve()
            self._created = _created_parents(path, key)
            self._reserved = self._new_dir(path)
        self.path = path
        try:
            self._lock()
            self.nonempty = any(True for _ in path.iterdir())
            if self.nonempty and not keep:
                if not force:
                    if require_record and not (path / RUN_RECORD).is_file():
                        raise InputError(key, f"{path} is not empty and no run wrote it (no {RUN_RECORD}): "
                                              f"choose another {key}")
                    raise InputError(key, f"{path} is not empty; {hint}")
                _replaceable(path, key, require_record)
            if self.nonempty and keep and not ((path / RUN_RECORD).is_file() and not (path / RUN_RECORD).is_symlink()):
                raise InputError(key, f"{path} is not empty and no run wrote it (no {RUN_RECORD}): only a folder a "
                                      f"run wrote can be continued; choose another {key}")
            self._probe()
        except BaseException:
            self.close()
            raise

    def _new_dir(self, path: Path) -> bool:
        """Create ``path``; False if it exists already (InputError if it cannot be created)."""
        try:
            path.mkdir()
        except FileExistsError:
            return False
        except OSError as exc:
            self.close()
            raise InputError(self.key, f"cannot create {path} ({exc.strerror or type(exc).__name__})") from None
        return True

    def _lock(self) -> None:
        import fcntl

        self._fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(self.key, f"{self.path} is locked: {_LOCK_HINT}") from None

    def _unique(self, parent: Path, stem: str) -> Path:
        import time

        self._created = _created_parents(parent / stem, self.key)  # parent and its missing ancestors
        base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
        for k in range(1, 1000):
            cand = parent / (base if k == 1 else f"{base}-{k}")
            if self._new_dir(cand):  # mkdir is the atomic reservation of the name
                self._reserved = True
                return cand
        raise InputError(self.key, f"no free name {base}-N in {parent}")  # pragma: no cover

    def _probe(self) -> None:
        """Prove that files can be created where the results go."""
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".probe", dir=self.path.parent)
            os.close(fd)
            os.unlink(tmp)
            fd, tmp = tempfile.mkstemp(prefix=".probe.", dir=self.path)
            os.close(fd)
            os.unlink(tmp)
        except OSError as exc:
            raise InputError(self.key, f"cannot write in {self.path} ({exc.strerror or type(exc).__name__})") from None

    # ------------------------------------------------------------------ writing
    @contextlib.contextmanager
    def staged(self) -> Iterator[Path]:
        """A hidden sibling folder to fill; moved into place (atomically) when the body succeeds."""
        stage = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent))
        os.chmod(stage, 0o777 & ~_umask())
        try:
            yield stage
            files = sorted(p.relative_to(stage).as_posix() + ("/" if p.is_dir() else "") for p in stage.rglob("*")
                           if not p.is_symlink() and (p.is_dir() or (p.is_file() and p.name != RUN_RECORD)))
            atomic_write_json(stage / RUN_RECORD, {**self.record, FILES_ENTRY: files})
            if self.nonempty:
                if not _exchange(stage, self.path):
                    old = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent))
                    os.replace(self.path, old / "old")
                    os.replace(stage, self.path)
                    stage = old
            else:
                os.replace(stage, self.path)  # replaces the empty (reserved) folder
            self.committed = True
        finally:
            shutil.rmtree(stage, ignore_errors=True)

    def open_in_place(self, files: tuple[str, ...] | list[str] = ()) -> Path:
        """The folder itself, emptied first if ``force`` replaced it; run.json is written now.

        ``files``: what the run will write in it, as relative paths or ``fnmatch`` patterns
        (``points/*.csv``), recorded in run.json (:data:`FILES_ENTRY`, with those of the runs it
        continues) so that a later ``--force`` can tell them from files the run did not write."""
        if self.nonempty and self.force:
            fresh = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent))
            os.chmod(fresh, 0o777 & ~_umask())
            try:
                if not _exchange(fresh, self.path):
                    for e in self.path.iterdir():
                        shutil.rmtree(e) if e.is_dir() and not e.is_symlink() else e.unlink()
                    fresh.rmdir()
                    fresh = None
            finally:
                if fresh is not None:
                    shutil.rmtree(fresh, ignore_errors=True)
            self.nonempty = False
            os.close(self._fd)  # the lock was on the old folder: lock the new one
            self._fd = None
            self._lock()
        previous = None
        if (self.path / RUN_RECORD).is_file():
            from workbench.readers import read_json

            with contextlib.suppress(InputError):
                previous = read_json(self.path / RUN_RECORD)
        record = dict(self.record)
        recorded = set(files)
        if previous is not None:
            record["previous"] = previous
            old = previous.get(FILES_ENTRY) if isinstance(previous, dict) else None
            if isinstance(old, list):
                recorded |= {f for f in old if isinstance(f, str)}
        record[FILES_ENTRY] = sorted(recorded)
        atomic_write_json(self.path / RUN_RECORD, record)
        self.committed = True
        return self.path

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # releases the lock
            self._fd = None
        if not self.committed:
            if self._reserved:
                with contextlib.suppress(OSError):
                    self.path.rmdir()
                self._reserved = False
            _remove_empty(self._created)
            self._created = []

    def __del__(self):  # a folder never closed (an error on the way) releases what it reserved
        with contextlib.suppress(Exception):
            self.close()

    def __enter__(self) -> "OutputFolder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def check_output_file(path: str | os.PathLike, *, force: bool = False, key: str = "--out") -> Path:
    """Check, before computing, that a result file can be written at ``path`` (the parents are
    created); an InputError naming ``key`` otherwise.  Refused with or without ``force``: an empty
    or over-long name, a folder, a FIFO, a device, a socket, a link to one of them, a dangling
    link (a result replaces only a regular file: ``--out /dev/null --force`` never touches the
    device).  An existing regular file (or a link to one) is replaced only with ``force``.
    Returns where the file goes (for a link, the file it names)."""
    path = check_location(path, key, what="file")
    st = _stat(path, key)
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(key, f"{path} is a folder, not a file")
    target = _writable_file(path, key)
    if st is not None and not force:
        raise InputError(key, f"{path} exists; pass --force to replace it")
    path = target
    created = _created_parents(path, key)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        _remove_empty(created)
        raise InputError(key, f"cannot write {path} in {path.parent} ({exc.strerror or type(exc).__name__})") from None
    return path


@contextlib.contextmanager
def staged_directory(final: str | os.PathLike, record: dict | None = None) -> Iterator[Path]:
    """Build a report folder in a hidden sibling and move it into place on success, replacing
    ``final`` (studies regenerate their ``reports/<name>/``).  If the body raises, ``final`` is left
    as it was.  A folder holding anything but files is never replaced."""
    with OutputFolder(final, force=True, key=str(final), record=record, require_record=False) as out:
        with out.staged() as stage:
            yield stage


def study_output(final: str | os.PathLike | None, name: str, *, force: bool = False, key: str = "--out",
                 record: dict | None = None) -> OutputFolder:
    """The report folder of a study built in one piece (:meth:`OutputFolder.staged`): ``final``, or
    a new ``runs/study-<name>-<timestamp>`` when None.  An existing non-empty ``final`` is an
    :class:`InputError` naming ``key`` unless ``force``; with ``force`` it is replaced atomically,
    and only if it holds nothing but regular files (and the subfolders runs write), as
    :func:`staged_directory` replaces a study's ``reports/<name>/``."""
    return OutputFolder(final, force=force, key=key, default=("runs", f"study-{name}"), record=record,
                        require_record=False)


def study_folder(final: str | os.PathLike | None, name: str, *, force: bool = False, key: str = "--out") -> Path:
    """The folder a study writes in place (its runs in subfolders, or a map it resumes): ``final``,
    or a new ``runs/study-<name>-<timestamp>`` when None.  An existing non-empty ``final`` is an
    :class:`InputError` naming ``key`` unless ``force``; with ``force`` the study overwrites its own
    files in it and deletes nothing."""
    if final is None:
        folder = OutputFolder(None, key=key, default=("runs", f"study-{name}"), require_record=False)
        try:
            return folder.open_in_place()
        finally:
            folder.close()
    path = check_location(final, key)
    st = _stat(path, key)
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise InputError(key, f"{path} exists and is {kind(st.st_mode)}, not a folder")
    if st is not None and any(True for _ in path.iterdir()) and not force:
        raise InputError(key, f"{path} is not empty; pass --force to write over it (the study overwrites its own "
                              f"files and deletes nothing) or choose another {key}")
    path.mkdir(parents=True, exist_ok=True)
    return path
