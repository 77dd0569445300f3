"""Figures. Plots read results and compute nothing; the library never imports this package.

Every plot function draws into the ``ax=`` (or ``fig=``) it is given, or into a new
:class:`matplotlib.figure.Figure` made without pyplot, and returns the Figure; :func:`save_figure`
writes it (``formats=("png", "pdf", "svg")``, ``dpi=``).  Importing this package imports no
matplotlib and never changes its backend (``docs/python-api.md``, "Figures").
"""

from workbench.plots._common import (DEFAULT_DPI, FORMATS, MAX_DPI, check_dpi, check_formats, headless_backend,
                                     new_figure, save_all, save_figure)

__all__ = ["DEFAULT_DPI", "FORMATS", "MAX_DPI", "check_dpi", "check_formats", "headless_backend", "new_figure",
           "save_all", "save_figure"]
