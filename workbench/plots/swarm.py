"""Figures of one energetic-swarm run, like thesis Figs. 1-5 and 12-13 (reads results only).

Each function draws into ``ax`` (or ``fig`` for two panels) if given, else into a new figure,
and returns the :class:`~matplotlib.figure.Figure`; :func:`all_figures` saves them all.  Units:
see :mod:`workbench.plots._common` (positions m, t s, T m²/s², J m², u N).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.plots._common import (DEFAULT_DPI, J_LABEL, RESIDUAL_LABEL, T_LABEL, TIME_LABEL, U_LABEL, axes_for,
                                     figure_for, legend_outside, save_all)

#: up to this many members the trajectory figure draws (and lists in its legend) one line each
LEGEND_MEMBERS = 20

__all__ = ["trajectories", "size", "centre_tracking", "temperature", "potential", "inputs", "all_figures"]


def trajectories(result, *, ax=None, title: str | None = None):
    """Members' trajectories and the centre x̄ (95) with its target (Fig. 1; Figs. 6-11 for other targets)."""
    fig, ax = axes_for(ax, (6.6, 5.0))
    if result.M <= LEGEND_MEMBERS:
        for i in range(result.M):
            ax.plot(result.x[:, i, 0], result.x[:, i, 1], lw=0.6, label=f"member {i + 1}")
    else:  # one collection and one legend entry: a line and an entry per member cost seconds at M = 1000
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(np.moveaxis(result.x[:, :, :2], 1, 0), lw=0.4, alpha=0.6,
                                         colors=[f"C{i % 10}" for i in range(result.M)],
                                         label=f"members 1-{result.M}"))
        ax.autoscale_view()
    ax.plot(result.centre[:, 0], result.centre[:, 1], "k-", lw=1.5, label="centre x̄ (95)")
    ax.plot(result.centre_des[:, 0], result.centre_des[:, 1], "k--", lw=1, label="x̄_des")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title or "Trajectories of the swarm members (cf. Fig. 1)")
    legend_outside(ax, fontsize=7)
    return fig


def _series(ax, t, ys, labels, ylabel, title, styles=None):
    fig, ax = axes_for(ax, (7.0, 3.4))
    for k, (y, lab) in enumerate(zip(ys, labels)):
        ax.plot(t, y, (styles or ["-"] * len(ys))[k], lw=1, label=lab)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    return fig


def size(result, *, ax=None):
    """The swarm size ρ (100) against time (Fig. 2)."""
    return _series(ax, result.t, [result.rho], ["ρ (100)"], "swarm size ρ [m]", "Swarm size (cf. Fig. 2)")


def centre_tracking(result, *, fig=None):
    """x̄ and ȳ of the centre (95) against their targets, one panel each (Fig. 3)."""
    fig = figure_for(fig, (7.0, 4.4))
    axes = fig.subplots(2, 1, sharex=True)
    for j, (ax, name) in enumerate(zip(axes, ["x̄", "ȳ"])):
        ax.plot(result.t, result.centre[:, j], lw=1, label=name)
        ax.plot(result.t, result.centre_des[:, j], "--", lw=1, label=f"{name}_des")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
        legend_outside(ax)
    axes[0].set_title("Trajectory tracking of the swarm centre (cf. Fig. 3)")
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def temperature(result, *, ax=None):
    """T (97) against T_des (Fig. 4)."""
    return _series(ax, result.t, [result.T, result.T_des], ["T (97)", "T_des"], T_LABEL,
                   "Swarm temperature regulation (cf. Fig. 4)", ["-", "--"])


def potential(result, *, ax=None):
    """J (101) against J_des (Fig. 5)."""
    return _series(ax, result.t, [result.J, result.J_des], ["J (101)", "J_des"], J_LABEL,
                   "Swarm potential regulation (cf. Fig. 5)", ["-", "--"])


def inputs(result, *, fig=None, agent: int = 1, bound=None):
    """u^ext of one member with the bound ±U of (146) if there is one (Fig. 12), and the
    virtual-input residual ‖Bu − ν‖ (Fig. 13).  ``bound``: t -> U, or None."""
    fig = figure_for(fig, (7.0, 4.8))
    axes = fig.subplots(2, 1, sharex=True)
    ax = axes[0]
    i = agent - 1
    for j, name in enumerate(["u_x", "u_y", "u_z"][: result.n]):
        ax.plot(result.t, result.u[:, i, j], lw=0.8, label=f"{name} of member {agent}")
    if bound is not None:
        b = np.asarray([bound(t) for t in result.t])
        if np.isfinite(b).any():
            ax.plot(result.t, b, "k--", lw=0.8, label="bound ±U (146)")
            ax.plot(result.t, -b, "k--", lw=0.8)
    ax.set_ylabel(U_LABEL)
    ax.set_title("External inputs (cf. Fig. 12) and allocation residual (cf. Fig. 13)")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    ax = axes[1]
    res = np.where(result.step_residual > 0, result.step_residual, np.nan)
    ax.semilogy(result.step_t, res, lw=0.6)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(RESIDUAL_LABEL)
    ax.grid(alpha=0.3, which="both")
    return fig


def all_figures(result, folder: Path, *, bound=None, formats=("png",), dpi: float = DEFAULT_DPI) -> list[Path]:
    """Save every figure of one run into ``folder`` (``trajectories``, ``size``, ``centre``,
    ``temperature``, ``potential``, ``inputs``, one file per format); returns the paths."""
    return save_all([("trajectories", trajectories(result)), ("size", size(result)),
                     ("centre", centre_tracking(result)), ("temperature", temperature(result)),
                     ("potential", potential(result)), ("inputs", inputs(result, bound=bound))],
                    folder, formats=formats, dpi=dpi)
