"""Figures of the classic swarm models (Section 2.1); they read a
:class:`~workbench.systems.classic.ClassicResult` (its ``distance_error``, ``s_inf`` and
``profile_field`` among the rest) and compute nothing but the drawing (the ball's circle, the
floor of a log axis)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.plots._common import DEFAULT_DPI, TIME_LABEL, axes_for, legend_outside, save_all

__all__ = ["figures", "trajectories", "size"]


def trajectories(result, *, ax=None):
    """Agent paths in the plane (start ○, end ●), the centre, and the ball of the bound if there
    is one; returns the Figure (drawn into ``ax`` if given)."""
    fig, ax = axes_for(ax, (7.2, 5.5))
    sc = result.settings
    prof = sc.profile
    if prof is not None and result.n == 2:
        _profile_contours(ax, result)
    for i in range(result.M):
        ax.plot(result.x[:, i, 0], result.x[:, i, 1], lw=0.8)
        ax.plot(result.x[0, i, 0], result.x[0, i, 1], "o", mfc="none", color="0.3", ms=4)
        ax.plot(result.x[-1, i, 0], result.x[-1, i, 1], "o", color="k", ms=4)
    ax.plot(result.centre[:, 0], result.centre[:, 1], "k--", lw=1.2, label="centre x̄ (4)")
    b = result.bounds
    radius, label = (b.get("r_bar"), "r̄ (6)") if b.get("r_bar") is not None else (b.get("r1"), "r₁ (40)")
    if radius is not None:
        th = np.linspace(0, 2 * np.pi, 200)
        c = result.centre[-1]
        ax.plot(c[0] + radius * np.cos(th), c[1] + radius * np.sin(th), color="tab:red", lw=1, label=f"ball of {label}")
    if sc.formation is not None:
        iu = np.triu_indices(result.M, 1)
        for i, j in zip(*iu):
            ax.plot(result.x[-1, [i, j], 0], result.x[-1, [i, j], 1], color="tab:green", lw=0.6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.plot([], [], "o", mfc="none", color="0.3", ms=4, label="start")
    ax.plot([], [], "o", color="k", ms=4, label="end")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{result.scenario}: agent paths")
    legend_outside(ax)
    return fig


def _profile_contours(ax, result) -> None:
    gx, gy, sigma = result.profile_field()
    cs = ax.contour(gx, gy, sigma, levels=15, cmap="viridis", linewidths=0.6)
    ax.clabel(cs, fontsize=6)


def size(result, *, ax=None):
    """max_i ‖x_i - x̄‖ against time with the bound, or (formation) the distance error and ‖s‖;
    returns the Figure (drawn into ``ax`` if given)."""
    fig, ax = axes_for(ax, (7.4, 3.5))
    b = result.bounds
    if result.settings.formation is not None:
        ax.semilogy(result.t, np.maximum(result.distance_error, 1e-16), label="max |‖x_i − x_j‖ − d_ij| / d_ij")
        ax.semilogy(result.t, np.maximum(result.s_inf, 1e-16), label="max |s_ij| (27)")
        ax.axhline(0.01, color="0.5", ls=":", lw=1, label="1 %")
        if b.get("t_reach_bound") is not None and b["t_reach_bound"] <= result.t[-1]:
            ax.axvline(b["t_reach_bound"], color="tab:red", lw=1, label="reaching-time bound (32)")
        ax.set_ylabel("relative error [-], |s_ij| [m/s]")
    else:
        ax.plot(result.t, result.radius, label="max_i ‖x_i − x̄‖")
        ax.plot(result.t, result.e_rms, label="e_rms")
        for key, label in (("r_bar", "r̄ (6)"), ("e_bound_15", "(15)"), ("r1", "r₁ (40)"), ("e_rms_bound_22", "(22)")):
            if b.get(key) is not None:
                ax.axhline(b[key], ls="--", lw=1, label=label, color={"r_bar": "tab:red", "e_bound_15": "tab:orange",
                                                                      "r1": "tab:red", "e_rms_bound_22": "tab:purple"}[key])
        if b.get("t_bar") is not None:
            ax.axvline(b["t_bar"], color="0.4", ls=":", lw=1, label="t̄ (7)")
        ax.set_ylabel("size, e_rms [m]")
    ax.set_xlabel(TIME_LABEL)
    ax.set_title(f"{result.scenario}: " + ("distance error and sliding variable" if result.settings.formation is not None
                                          else "size against its bound"))
    legend_outside(ax)
    return fig


def figures(result, folder, *, formats=("png",), dpi: float = DEFAULT_DPI) -> list[Path]:
    """Save ``trajectories`` and ``size`` in ``folder`` (one file per format); returns the paths."""
    return save_all([("trajectories", trajectories(result)), ("size", size(result))], folder, formats=formats,
                    dpi=dpi)
