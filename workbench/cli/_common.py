"""Helpers shared by the CLI verbs: output folders and progress, one mechanism each.

Both live in the library (:class:`workbench.io.OutputFolder`, :class:`workbench.progress.Progress`);
these helpers only add the options and fill in the command line.
"""

from __future__ import annotations

from workbench.io import OutputFolder, run_record
from workbench.progress import Progress


def add_force_argument(parser) -> None:
    parser.add_argument("--force", action="store_true",
                        help="replace the output if it exists: only a regular file, or a folder holding only what a "
                             "run wrote (anything else is named and kept; devices and FIFOs never); replaced atomically")


def output_folder(args, path, *, default=None, keep: bool = False, **kw) -> OutputFolder:
    """The verb's output folder, checked, created and locked now (before computing): see
    :class:`workbench.io.OutputFolder` and ``docs/cli.md`` (Output locations, --force and --resume)."""
    return OutputFolder(path, force=getattr(args, "force", False), keep=keep, default=default,
                        record=run_record(getattr(args, "_argv", None), verb=getattr(args, "verb", None)), **kw)


def add_strict_argument(parser) -> None:
    """``--strict``: any warning of the run turns into exit code 3 (every verb has it)."""
    parser.add_argument("--strict", action="store_true",
                        help="exit with code 3 if the run printed any warning (see docs/cli.md)")


def finish(args, warnings=(), code: int = 0) -> int:
    """Print each :class:`~workbench.run_warnings.RunWarning` as one line on stderr and return the
    verb's exit code: ``code`` (0 for a run that finished), or 3 under ``--strict`` when there was
    a warning and the run was otherwise a success."""
    import sys

    verb = getattr(args, "verb", None) or "workbench"
    warnings = list(warnings)
    for w in warnings:
        print(w.line(verb), file=sys.stderr)
    if code == 0 and warnings and getattr(args, "strict", False):
        return 3
    return code


def progress(args, total: float, label: str, **kw) -> Progress:
    """A progress bar on stderr, off with ``--quiet``."""
    return Progress(total, label, enabled=not getattr(args, "quiet", False), **kw)


__all__ = ["add_force_argument", "add_strict_argument", "finish", "output_folder", "progress", "Progress"]
