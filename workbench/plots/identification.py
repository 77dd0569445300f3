"""Identification figures (thesis Figs. 22-44 style): measured against simulated outputs,
residuals and their autocorrelation, and the servo transfer function ``a1/(s + a2)`` with its
step response (python-control).  Figures read results; they compute no fit.

Each function draws into ``fig`` (or ``ax``) if given, else into a new figure made without
pyplot, and returns the :class:`~matplotlib.figure.Figure`; save it with
:func:`workbench.plots.save_figure`.  Units in brackets (SI, angles in radians).
"""

from __future__ import annotations

import numpy as np

from workbench.plots._common import axes_for, figure_for, legend_outside

UNITS = {"angle": "rad", "omega": "rad/s", "x": "m", "y": "m", "theta": "rad"}


def fit_figure(experiment, yhat, output_names, title: str = "", *, fig=None):
    """Measured (dots) against simulated (line) outputs of one experiment, with the inputs;
    for the WMR also the path in the plane (Figs. 33, 44)."""
    ny = len(output_names)
    wmr = ny == 3
    ncols = 2 if wmr else 1
    fig = figure_for(fig, (10 if wmr else 8, 2.2 * (ny + 1)))
    axes = fig.subplots(ny + 1, ncols, squeeze=False, sharex="col")
    t = experiment.t
    for i, name in enumerate(output_names):
        ax = axes[i, 0]
        ax.plot(t, experiment.y[i], ".", ms=2.5, color="0.4", label="measured")
        ax.plot(t, yhat[i], "-", lw=1.2, color="C0", label="simulated")
        ax.set_ylabel(f"{name} [{UNITS.get(name, '-')}]")
        ax.grid(alpha=0.3)
    legend_outside(axes[0, 0])
    ax = axes[ny, 0]
    for k in range(experiment.u.shape[0]):
        ax.step(t, experiment.u[k], where="post", lw=1.0, label=["U_R", "U_L"][k] if wmr else "U")
    ax.set_ylabel("input [V]")
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    if wmr:
        legend_outside(ax)
        gs = axes[0, 1].get_gridspec()
        for a in axes[:, 1]:
            a.remove()
        axp = fig.add_subplot(gs[:, 1])
        axp.plot(experiment.y[0], experiment.y[1], ".", ms=2.5, color="0.4", label="measured")
        axp.plot(yhat[0], yhat[1], "-", color="C0", label="simulated")
        axp.set_xlabel("x [m]")
        axp.set_ylabel("y [m]")
        axp.set_aspect("equal", adjustable="datalim")
        axp.grid(alpha=0.3)
        axp.set_title("path")
    fig.suptitle(title or f"experiment {experiment.name}")
    return fig


def residual_figure(experiments, yhats, output_names, *, fig=None):
    """Residuals against time, every experiment and output."""
    ny = len(output_names)
    fig = figure_for(fig, (8, 2.2 * ny + 0.3))
    axes = fig.subplots(ny, 1, squeeze=False, sharex="col")
    for i, name in enumerate(output_names):
        ax = axes[i, 0]
        for e in experiments:
            ax.plot(e.t, e.y[i] - yhats[e.name][i], lw=0.7, label=e.name)
        ax.set_ylabel(f"residual {name} [{UNITS.get(name, '-')}]")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    legend_outside(axes[0, 0], fontsize=7)
    return fig


def autocorrelation_figure(experiments, yhats, output_names, max_lag: int = 50, *, fig=None):
    """Residual autocorrelation with the +/-1.96/sqrt(N) band of white noise (the autocorrelation
    is :func:`workbench.identification.tools.autocorrelation`)."""
    from workbench.identification.tools import autocorrelation

    ny = len(output_names)
    fig = figure_for(fig, (8, 2.2 * ny + 0.3))
    axes = fig.subplots(ny, 1, squeeze=False, sharex="col")
    for i, name in enumerate(output_names):
        ax = axes[i, 0]
        n_min = min(e.n for e in experiments)
        lag = min(max_lag, n_min - 1)
        for e in experiments:
            ax.plot(np.arange(lag + 1), autocorrelation(e.y[i] - yhats[e.name][i], lag), ".-", ms=3, lw=0.7,
                    label=e.name)
        band = 1.96 / np.sqrt(n_min)
        ax.axhspan(-band, band, color="0.85", zorder=0, label="±1.96/√N (white noise)" if i == 0 else None)
        ax.set_ylabel(f"ACF of residual {name} [-]")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("lag [samples]")
    legend_outside(axes[0, 0], fontsize=7)
    return fig


def transfer_function_figure(motors: dict, t_final: float | None = None, *, ax=None):
    """Step responses of ``G(s) = a1/(s + a2)`` (omega/U, the linear part of (157)) with
    python-control; ``motors`` maps a label to ``(a1, a2)``."""
    import control

    from workbench.identification.tools import servo_transfer_function

    fig, ax = axes_for(ax, (8.5, 3.2))
    for label, (a1, a2) in motors.items():
        G = servo_transfer_function(a1, a2)
        T = np.linspace(0, t_final or (5.0 / a2 if a2 > 0 else 5.0), 400)
        resp = control.step_response(G, T)
        ax.plot(resp.time, np.squeeze(resp.outputs), label=f"{label}: G(s) = {a1:.4g}/(s + {a2:.4g})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ω per volt [rad/s/V]")
    ax.set_title("unit step response of the linear servo model (Coulomb term a3 omitted)")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    return fig


def plot_compare(comparison, *, ax=None):
    """Measured (dots) against simulated (lines) outputs of a
    :func:`workbench.identification.compare` result, one panel per output, every experiment in its
    colour with its fit % (100 (1 − ‖y − ŷ‖/‖y − ȳ‖)) in the legend.

    ``ax``: an axes (one output, e.g. the servo's angle) or a sequence of one axes per output;
    by default a new figure.  Returns the Figure."""
    from pathlib import Path

    from matplotlib.lines import Line2D

    from workbench.plots._common import root_figure

    names = list(comparison.output_names)
    ny = len(names)
    if ax is None:
        fig = figure_for(None, (8.5, 2.4 * ny + 0.5))
        axes = list(fig.subplots(ny, 1, squeeze=False, sharex="col")[:, 0])
    else:
        axes = list(ax) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]
        axes = list(np.ravel(axes))
        if len(axes) != ny:
            raise ValueError(f"plot_compare needs {ny} axes (one per output: {', '.join(names)}), got {len(axes)}")
        fig = root_figure(axes[0])
    for i, (a, name) in enumerate(zip(axes, names)):
        handles = []
        for k, e in enumerate(comparison.experiments):
            colour = f"C{k % 10}"
            a.plot(e.t, e.measured[i], ".", ms=2.0, color=colour, alpha=0.35)
            (line,) = a.plot(e.t, e.simulated[i], "-", lw=1.2, color=colour,
                             label=f"{e.name}: fit {e.fit_percent[name]:.2f} %")
            handles.append(line)
        handles.append(Line2D([], [], ls="", marker=".", color="0.4", label="measured (dots)"))
        a.set_ylabel(f"{name} [{UNITS.get(name, '-')}]")
        a.grid(alpha=0.3)
        legend_outside(a, handles=handles, fontsize=7)
    axes[-1].set_xlabel("t [s]")
    how = "initial angle/pose estimated" if comparison.initial_estimated else "fitted initial angle/pose"
    axes[0].set_title(f"compare: {Path(comparison.source).name or 'data'} ({how})", fontsize=9)
    return fig
