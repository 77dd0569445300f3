"""Helpers shared by the CLI verbs: output folders and progress, one mechanism each.

Both live in the library (:class:`workbench.io.OutputFolder`, :class:`workbench.progress.Progress`);
these helpers only add the options and fill in the command line.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Iterator

from workbench.config.settings import JIT_PAYS_STEPS
from workbench.simulation.jit_policy import KERNEL_PAYS_WORK
from workbench.errors import InputError
from workbench.io import OutputFolder, run_record
from workbench.plots import DEFAULT_DPI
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


def add_jit_arguments(parser, what: str = "the closed-loop step") -> None:
    """``--jit`` / ``--no-jit`` (one or the other): force compiling ``what``, or the interpreter.
    Without either the scenario's ``simulation.compile`` applies (default ``auto``: compiled where
    it pays, :class:`~workbench.config.settings.Compile`)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--jit", action="store_true",
                   help=f"compile {what} with the C compiler even where it does not pay (cached on disk)")
    g.add_argument("--no-jit", action="store_true",
                   help="run interpreted (CasADi's virtual machine), even where compiling would pay")


def compile_requested(args):
    """The :class:`~workbench.config.settings.Compile` that ``--jit`` / ``--no-jit`` ask for, or
    None (neither: the scenario's ``simulation.compile``)."""
    from workbench.config.settings import Compile

    return Compile.JIT if getattr(args, "jit", False) else Compile.NONE if getattr(args, "no_jit", False) else None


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


def add_json_argument(parser, what: str = "the result") -> None:
    """``--json``: the machine-readable document on stdout instead of the short summary (every verb)."""
    parser.add_argument("--json", action="store_true", help=f"print one JSON document ({what}) instead of the summary")


def add_quiet_argument(parser) -> None:
    """``--quiet``: nothing on stderr but warnings and errors (every verb)."""
    parser.add_argument("--quiet", action="store_true",
                        help="no progress and no notes on stderr (warnings and errors are still printed)")


#: the ``--help`` epilog of every verb that may compile with the C compiler (docs/cli.md, "JIT cache")
JIT_EPILOG = ("JIT: by default (simulation.compile = auto) a feasibility map, a study's sweep and a run of at "
              f"least {JIT_PAYS_STEPS} steps compile the step; a shorter run uses the compiled step if the cache holds it; a "
              f"large swarm's interaction kernels compile from {KERNEL_PAYS_WORK} agent-steps on. "
              "A compiled library is built once per machine and kept in the cache folder $WORKBENCH_CACHE "
              "(default $XDG_CACHE_HOME/workbench/jit, i.e. ~/.cache/workbench/jit); before a build that is not "
              "cached yet one line on stderr says what is compiled and about how long it takes (not with --quiet).")


@contextlib.contextmanager
def jit_notices(args) -> Iterator[None]:
    """Within the block, one stderr line before each JIT build that is not cached yet
    (:func:`workbench.codegen.compile.build_notices`); none with ``--quiet``."""
    from workbench.progress import write_line
    from workbench.codegen.compile import build_notices

    verb = getattr(args, "verb", None) or "workbench"
    quiet = getattr(args, "quiet", False)

    def tell(notice) -> None:
        if not quiet:
            write_line(f"workbench {verb}: {notice.line()}")

    with build_notices(tell):
        yield



# --------------------------------------------------------------------------- figures
@dataclass(frozen=True)
class FigureOptions:
    """``--format`` and ``--dpi`` of a verb that writes figures: the formats and the PNG
    resolution passed to :func:`workbench.plots.save_figure`."""

    formats: tuple[str, ...] = ("png",)
    dpi: float = DEFAULT_DPI


@dataclass(frozen=True)
class AnimationOptions:
    """``--fps`` and ``--frames`` of ``simulate --animate``."""

    fps: float = 20.0
    frames: int = 400


#: the fastest GIF: its frame delays are in 1/100 s, and viewers slow anything under 0.02 s
MAX_FPS = 50.0
#: the most frames a GIF may have (each is held in memory, one byte a pixel, until it is written)
MAX_FRAMES = 5000


def add_figure_arguments(parser) -> None:
    """``--format`` and ``--dpi`` (every verb that writes figures), read by :func:`figure_options`."""
    from workbench.plots import FORMATS, MAX_DPI

    g = parser.add_argument_group("figures")
    g.add_argument("--format", dest="figure_format", metavar="FORMATS",
                   help=f"figure files, comma-separated formats of {', '.join(FORMATS)} (default png; e.g. png,pdf)")
    g.add_argument("--dpi", dest="figure_dpi", metavar="DPI",
                   help=f"resolution of the PNG figures, dots per inch (default {DEFAULT_DPI:g}, at most {MAX_DPI:g})")


def figure_options(args, *, off: str | None = None) -> FigureOptions:
    """``--format`` and ``--dpi`` read strictly: an unknown or empty format is an InputError naming
    ``--format``; a DPI that is no finite number in (0, MAX_DPI] one naming ``--dpi``.  ``off``:
    why the verb writes no figure this time (``"with --no-plots"``); giving either flag then is an
    error, since it would have no effect."""
    from workbench.plots import check_dpi, check_formats

    text, dpi_text = getattr(args, "figure_format", None), getattr(args, "figure_dpi", None)
    if off is not None:
        for flag, value in (("--format", text), ("--dpi", dpi_text)):
            if value is not None:
                raise InputError(flag, f"has no effect {off} (no figure is written)")
    formats = ("png",) if text is None else check_formats(text.split(","), "--format")
    dpi = DEFAULT_DPI
    if dpi_text is not None:
        from workbench.feasibility.spec import number_text

        dpi = check_dpi(number_text(dpi_text, "--dpi", "a resolution"), "--dpi")
    return FigureOptions(formats=formats, dpi=dpi)


def add_animation_arguments(parser) -> None:
    """``--fps`` and ``--frames`` of an animation, read by :func:`animation_options`."""
    parser.add_argument("--fps", metavar="FPS",
                        help=f"frames per second of animation.gif, at most {MAX_FPS:g} (default 20: one frame every "
                             "1/FPS s of simulated time, real time)")
    parser.add_argument("--frames", metavar="N", help=f"at most N frames in animation.gif (default 400, at most "
                                                      f"{MAX_FRAMES})")


def animation_options(args, *, off: str | None = None) -> AnimationOptions:
    """``--fps`` (a finite number in (0, MAX_FPS]) and ``--frames`` (a whole number in
    [1, MAX_FRAMES]) read strictly, each error naming its flag; ``off``: why no animation is
    written (``"without --animate"``), giving either flag then is an error."""
    fps_text, frames_text = getattr(args, "fps", None), getattr(args, "frames", None)
    if off is not None:
        for flag, value in (("--fps", fps_text), ("--frames", frames_text)):
            if value is not None:
                raise InputError(flag, f"has no effect {off} (no animation is written)")
    options = AnimationOptions()
    fps, frames = options.fps, options.frames
    if fps_text is not None or frames_text is not None:
        from workbench.feasibility.spec import number_text, whole_number_text

        if fps_text is not None:
            fps = number_text(fps_text, "--fps", "a frame rate")
            if not 0 < fps <= MAX_FPS:
                raise InputError("--fps", f"must be > 0 and at most {MAX_FPS:g} frames per second, got {fps_text!r}")
        if frames_text is not None:
            frames = whole_number_text(frames_text, "--frames", "a number of frames")
            if not 1 <= frames <= MAX_FRAMES:
                raise InputError("--frames", f"must be from 1 to {MAX_FRAMES}, got {frames_text!r}")
    return AnimationOptions(fps=fps, frames=frames)


__all__ = ["AnimationOptions", "FigureOptions", "JIT_EPILOG", "add_animation_arguments", "add_figure_arguments",
           "animation_options", "figure_options", "add_force_argument", "add_json_argument", "add_quiet_argument",
           "add_strict_argument", "add_jit_arguments", "compile_requested", "finish", "jit_notices", "output_folder", "progress", "Progress"]
