"""Helpers shared by the CLI verbs: output folders and progress, one mechanism each.

Both live in the library (:class:`workbench.io.OutputFolder`, :class:`workbench.progress.Progress`);
these helpers only add the options and fill in the command line.
"""

from __future__ import annotations

from workbench.io import OutputFolder, run_record
from workbench.progress import Progress


def add_force_argument(parser) -> None:
    parser.add_argument("--force", action="store_true",
                        help="replace the output if it exists (only a folder a run wrote; replaced atomically)")


def output_folder(args, path, *, default=None, keep: bool = False, **kw) -> OutputFolder:
    """The verb's output folder, checked, created and locked now (before computing)."""
    return OutputFolder(path, force=getattr(args, "force", False), keep=keep, default=default,
                        record=run_record(getattr(args, "_argv", None), verb=getattr(args, "verb", None)), **kw)


def progress(args, total: float, label: str, **kw) -> Progress:
    """A progress bar on stderr, off with ``--quiet``."""
    return Progress(total, label, enabled=not getattr(args, "quiet", False), **kw)


__all__ = ["add_force_argument", "output_folder", "progress", "Progress"]
