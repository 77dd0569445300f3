"""Helpers shared by the figure modules: figures without pyplot, and one way to save them.

Every plot function of :mod:`workbench.plots` draws into the axes (``ax=``) or, for a figure of
several panels, the figure (``fig=``) it is given, or into a new
:class:`matplotlib.figure.Figure` made without pyplot (no global state: nothing to close, nothing
shown, and the backend is never touched: importing :mod:`workbench.plots` leaves
``matplotlib.get_backend()`` as it was), and returns the Figure.  Saving is separate:
:func:`save_figure` writes one file per format.

Units (ERRATA, Conventions: SI units, angles in radians) on every axis, in brackets.  Chapter 3:
positions x, x̄, ρ in m, time t in s, the temperature T (97) = (E_k − E_b)/M with the weights ω̃_i
of (98) taken as pure numbers (the thesis gives them no unit), so in m²/s²; the potential
J (101) = ½ Σ α_i ‖x_i − x̄‖² with pure-number weights α_i, so in m²; the inputs u of (88),
m_i v̇_i = h_i u_i − b_i v_i + d_i, with m_i in kg and a pure-number control coefficient h_i, so in
N.  The residual ‖Bu − ν‖ stacks the virtual inputs of (142), whose rows have different units
(m/s², m²/s³, m²/s²): its axis says "mixed units".  A pure number is marked ``[-]``.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

from workbench.errors import InputError

#: the file formats :func:`save_figure` writes (``--format``)
FORMATS = ("png", "pdf", "svg")
#: dots per inch of a PNG (``--dpi``); PDF and SVG are vector formats (their images, none here, use it)
DEFAULT_DPI = 200.0
#: the largest ``--dpi``: a 10-inch figure is then 12 000 pixels wide
MAX_DPI = 1200.0

T_LABEL = "T [m²/s²]"
J_LABEL = "J [m²]"
U_LABEL = "u^ext [N]"
RESIDUAL_LABEL = "‖Bu − ν‖ [mixed units, (142)]"
TIME_LABEL = "t [s]"


def check_formats(formats, key: str = "formats") -> tuple[str, ...]:
    """``formats`` (names from :data:`FORMATS`, any case) as a tuple without repeats, in order;
    an empty or unknown one is an :class:`~workbench.errors.InputError` naming ``key``."""
    if isinstance(formats, str):
        formats = (formats,)
    out: list[str] = []
    for f in formats:
        name = str(getattr(f, "value", f)).strip().lower()
        if name not in FORMATS:
            raise InputError(key, f"unknown figure format {str(f)!r} (known: {', '.join(FORMATS)})")
        if name not in out:
            out.append(name)
    if not out:
        raise InputError(key, f"give at least one figure format ({', '.join(FORMATS)})")
    return tuple(out)


def check_dpi(dpi, key: str = "dpi") -> float:
    """``dpi`` as a float: finite, > 0 and at most :data:`MAX_DPI`, else an InputError naming ``key``."""
    try:
        value = float(dpi)
    except (TypeError, ValueError):
        raise InputError(key, f"must be a number of dots per inch, got {dpi!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(key, f"must be a finite number > 0, got {value:g}")
    if value > MAX_DPI:
        raise InputError(key, f"{value:g} is above the largest resolution {MAX_DPI:g} dpi")
    return value


def headless_backend() -> str:
    """For a script (the studies): matplotlib's non-interactive Agg backend, unless ``MPLBACKEND``
    names one; returns the backend in use.  Never called on import: a notebook's backend stays
    as it is.  (The figures here are made without pyplot and need no backend; this is for any
    pyplot a script adds.)"""
    import os

    import matplotlib

    if "MPLBACKEND" not in os.environ:
        matplotlib.use("Agg")
    return matplotlib.get_backend()


def new_figure(figsize: tuple[float, float]):
    """A :class:`~matplotlib.figure.Figure` of ``figsize`` inches, made without pyplot, with the
    constrained layout (legends placed outside the axes are kept inside the figure)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def axes_for(ax, figsize: tuple[float, float], **subplot):
    """``(figure, axes)``: ``ax`` and its figure, or a new figure of ``figsize`` with one axes."""
    if ax is not None:
        return root_figure(ax), ax
    fig = new_figure(figsize)
    return fig, fig.add_subplot(**subplot)


def root_figure(artist):
    """The :class:`~matplotlib.figure.Figure` an axes (or a subfigure) is drawn in."""
    fig = artist.figure
    return getattr(fig, "figure", None) or fig


def figure_for(fig, figsize: tuple[float, float]):
    """``fig`` cleared (a figure of several panels draws into all of it), or a new figure."""
    if fig is None:
        return new_figure(figsize)
    fig.clear()
    return fig


def legend_outside(ax, **kw):
    """The legend of ``ax`` right of its data (upper left corner at the axes' right edge)."""
    kw.setdefault("fontsize", 8)
    return ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kw)


def save_figure(fig, path, *, formats=("png",), dpi: float = DEFAULT_DPI) -> list[Path]:
    """Write ``fig`` once per format, as ``path`` with the format's suffix (a suffix of
    :data:`FORMATS` on ``path`` is replaced, any other kept: ``fit_run1.5`` gives
    ``fit_run1.5.png``), each file atomically
    (:func:`workbench.io.atomic_write_bytes`: complete or absent; a result replaces only a regular
    file); returns the paths written, in the order of ``formats``.

    ``formats``: names from :data:`FORMATS` (default PNG only); ``dpi`` the PNG's resolution
    (default :data:`DEFAULT_DPI`).  PDF and SVG carry no creation date, so the same figure gives
    the same file (SVG ids are salted, not random).  The figure is left open (a figure made
    without pyplot needs no closing).
    """
    import matplotlib

    from workbench.io import atomic_write_bytes

    formats = check_formats(formats)
    dpi = check_dpi(dpi)
    path = Path(path)
    if path.suffix.lower().lstrip(".") in FORMATS:
        path = path.with_suffix("")
    metadata = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}
    written = []
    for fmt in formats:
        buffer = io.BytesIO()
        with matplotlib.rc_context({"svg.hashsalt": "workbench"}):  # SVG ids from the figure, not random
            fig.savefig(buffer, format=fmt, dpi=dpi, metadata=metadata.get(fmt))
        written.append(atomic_write_bytes(path.with_name(f"{path.name}.{fmt}"), buffer.getvalue()))
    return written


def save_all(figures, folder, *, formats=("png",), dpi: float = DEFAULT_DPI) -> list[Path]:
    """:func:`save_figure` of each ``(name, figure)`` into ``folder``; every path written."""
    folder = Path(folder)
    out: list[Path] = []
    for name, fig in figures:
        out += save_figure(fig, folder / name, formats=formats, dpi=dpi)
    return out


__all__ = ["DEFAULT_DPI", "FORMATS", "MAX_DPI", "axes_for", "check_dpi", "check_formats", "figure_for",
           "headless_backend", "legend_outside", "new_figure", "root_figure", "save_all", "save_figure"]
