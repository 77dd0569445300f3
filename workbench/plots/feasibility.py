"""Figures of Section 3.5: saturated inputs (Figs. 12, 14), residual (Fig. 13), the map (Fig. 15).

Reads results (a :class:`~workbench.results.SimulationResult`, rows of ``feasibility.csv``,
``fit.json``) and computes nothing beyond drawing the fitted planes over the grid.  Each function
draws into ``ax`` (or ``fig``) if given, else into a new figure, and returns the
:class:`~matplotlib.figure.Figure`; :func:`write_map_figures` saves the map's.  Units: see
:mod:`workbench.plots._common` (T_des m²/s², J_des m², bounds U and u_sat_min N).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.plots._common import (DEFAULT_DPI, RESIDUAL_LABEL, TIME_LABEL, U_LABEL, axes_for, figure_for,
                                     legend_outside, save_all)

__all__ = ["surface", "contour", "write_map_figures", "feasible_sets", "saturated_inputs", "residual"]

PLANES = (("tight", "tight LP plane", "tab:red"), ("least_squares", "least squares", "tab:green"),
          ("thesis", "thesis c0=12, c1=1.45, c2=-0.20", "tab:purple"))
T_DES_LABEL = "T_des [m²/s²]"
J_DES_LABEL = "J_des [m²]"


def _grid(results, key: str = "u_sat_min"):
    """(T axis, J axis, U matrix with NaN where empty) if the rows form a full grid, else None."""
    Ts = sorted({r.T_des for r in results})
    Js = sorted({r.J_des for r in results})
    if len(Ts) < 2 or len(Js) < 2 or len(results) != len(Ts) * len(Js):
        return None
    U = np.full((len(Js), len(Ts)), np.nan)
    for r in results:
        if getattr(r, key) is not None:
            U[Js.index(r.J_des), Ts.index(r.T_des)] = getattr(r, key)
    return np.asarray(Ts), np.asarray(Js), U


def surface(results, fit: dict, *, key: str = "u_sat_min", ax=None):
    """A reading (u_sat_min or u_sat_robust) over (T, J) with its planes (150) (cf. Fig. 15).
    ``ax``, if given, is a 3D axes (``projection="3d"``)."""
    fig, ax = axes_for(ax, (8.4, 5.2), projection="3d")
    if getattr(ax, "name", None) != "3d":
        raise TypeError("surface draws into a 3D axes: add_subplot(projection='3d')")
    T = np.array([r.T_des for r in results])
    J = np.array([r.J_des for r in results])
    u = np.array([np.nan if getattr(r, key) is None else getattr(r, key) for r in results])
    g = _grid(results, key)
    if g is not None:
        Ts, Js, U = g
        TT, JJ = np.meshgrid(Ts, Js)
        ax.plot_surface(TT, JJ, np.ma.masked_invalid(U), cmap="viridis", alpha=0.7, edgecolor="k", lw=0.3)
        for name, label, colour in PLANES:
            c = fit.get(name)
            if c:
                ax.plot_wireframe(TT, JJ, c["c0"] + c["c1"] * TT + c["c2"] * JJ, color=colour, lw=0.8, label=label)
    elif len(T):
        for name, label, colour in PLANES:
            c = fit.get(name)
            if c:
                ax.scatter(T, J, c["c0"] + c["c1"] * T + c["c2"] * J, color=colour, marker="x", label=label)
    ax.scatter(T, J, u, color="k", s=12, label=key)
    out = [r for r in results if getattr(r, key) is None]
    if out:
        ax.scatter([r.T_des for r in out], [r.J_des for r in out], [0] * len(out), color="r", marker="v",
                   label="out of reach")
    ax.set_xlabel(T_DES_LABEL)
    ax.set_ylabel(J_DES_LABEL)
    ax.set_zlabel(f"{key} [N]")
    ax.set_title(f"{key}: minimum allowable saturation (cf. Fig. 15)")
    ax.view_init(elev=22, azim=-125)
    legend_outside(ax, fontsize=7)
    return fig


def contour(results, *, ax=None):
    """Contour map of u_sat_min over (T, J); points out of reach marked."""
    fig, ax = axes_for(ax, (5.8, 4.6))
    g = _grid(results)
    if g is not None and np.isfinite(g[2]).sum() >= 4:
        Ts, Js, U = g
        cs = ax.contourf(Ts, Js, np.ma.masked_invalid(U), levels=12, cmap="viridis")
        ax.contour(Ts, Js, np.ma.masked_invalid(U), levels=12, colors="k", linewidths=0.4)
        fig.colorbar(cs, ax=ax, label="u_sat_min [N]")
    else:
        have = [r for r in results if r.u_sat_min is not None]
        sc = ax.scatter([r.T_des for r in have], [r.J_des for r in have], c=[r.u_sat_min for r in have],
                        cmap="viridis", s=80)
        if have:
            fig.colorbar(sc, ax=ax, label="u_sat_min [N]")
    out_of_reach = [r for r in results if r.u_sat_min is None]
    for r in results:
        if r.u_sat_min is not None:
            # labels at the grid's corners stay inside the axes: the margins below make room
            ax.annotate(f"{r.u_sat_min:.1f}", (r.T_des, r.J_des), fontsize=7, ha="center", va="bottom",
                        annotation_clip=False)
    if out_of_reach:
        ax.plot([r.T_des for r in out_of_reach], [r.J_des for r in out_of_reach], "rx", label="out of reach")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), borderaxespad=0.0)
    for values, setter in (([r.T_des for r in results], ax.set_xlim), ([r.J_des for r in results], ax.set_ylim)):
        if values:
            lo, hi = min(values), max(values)
            pad = 0.08 * (hi - lo) if hi > lo else 0.5
            setter(lo - pad, hi + 1.6 * pad)  # room for the labels above the top row
    ax.set_xlabel(T_DES_LABEL)
    ax.set_ylabel(J_DES_LABEL)
    ax.set_title("u_sat_min(T, J)")
    return fig


def write_map_figures(results, fit: dict, folder: Path, *, formats=("png",), dpi: float = DEFAULT_DPI) -> list[Path]:
    """Save ``surface``, ``contour`` and, when the points have it, ``surface_robust`` in ``folder``
    (one file per format); returns the paths."""
    figures = [("surface", surface(results, fit)), ("contour", contour(results))]
    robust_fit = (fit.get("readings") or {}).get("u_sat_robust")
    if robust_fit is not None:
        figures.append(("surface_robust", surface(results, robust_fit, key="u_sat_robust")))
    return save_all(figures, folder, formats=formats, dpi=dpi)


def feasible_sets(scans: dict, *, fig=None, title: str | None = None):
    """The feasible set of U at a few points, from their scans (``points/T_J.csv``).

    ``scans`` maps a label (e.g. ``"T=10, J=10"``) to ``{"steady": rows, "transient": rows}`` as
    :func:`workbench.feasibility.store.read_point_scan` returns them.  One row of panels per point:
    each probe that works is a green tick at its U, each failing one a red dot at its first
    violation time; the U from which every probe works (u_sat_robust) and the first that works
    (u_sat_min) are marked.
    """
    n = len(scans)
    fig = figure_for(fig, (11.5, 2.1 * n + 0.6))
    axes = fig.subplots(n, 2, squeeze=False)
    for i, (label, windows) in enumerate(scans.items()):
        for j, name in enumerate(("steady", "transient")):
            ax = axes[i, j]
            rows = [r for r in windows.get(name, []) if r["source"] != "witness" or r["U"] < 150]
            if not rows:
                ax.set_visible(False)
                continue
            U = np.array([r["U"] for r in rows])
            ok = np.array([r["feasible"] for r in rows])
            tv = np.array([np.nan if r["t_violation"] is None else r["t_violation"] for r in rows])
            ax.vlines(U[ok], 0, 1, colors="tab:green", lw=0.6, transform=ax.get_xaxis_transform(), label="works")
            ax.plot(U[~ok], tv[~ok], "r.", ms=3, label="fails: first violation")
            order = np.argsort(U)
            Us, oks = U[order], ok[order]
            bad = np.flatnonzero(~oks)
            robust = Us[bad[-1] + 1] if bad.size and bad[-1] + 1 < len(Us) else (Us[0] if not bad.size else None)
            if robust is not None:
                ax.axvline(robust, color="k", ls="--", lw=0.9, label=f"u_sat_robust {robust:.2f}")
            first_ok = Us[oks][0] if oks.any() else None
            if first_ok is not None:
                ax.axvline(first_ok, color="tab:blue", ls=":", lw=0.9, label=f"u_sat_min {first_ok:.2f}")
            ax.set_xlim(U.min() - 0.2, min(U.max(), (robust if robust is not None else U.max()) + 3.0))
            ax.set_title(f"{label}: {name} window", fontsize=8)
            ax.set_xlabel("bound U [N]", fontsize=8)
            ax.set_ylabel("violation t [s]", fontsize=8)
            ax.tick_params(labelsize=7)
            legend_outside(ax, fontsize=6)
    fig.suptitle(title or "Feasible set of U: every probe of the scan", fontsize=9)
    return fig


def saturated_inputs(result, *, ax=None, agent: int = 1, bounds=None, title: str | None = None):
    """u^ext of one member with its limits (cf. Fig. 12; Fig. 14 with two-stage limits).

    ``bounds`` is a list of ``(t_start, t_end, U)`` segments drawn as ±U (one legend entry).
    """
    fig, ax = axes_for(ax, (7.6, 3.4))
    i = agent - 1
    for j, name in enumerate(["u_x", "u_y", "u_z"][: result.n]):
        ax.step(result.t, result.u[:, i, j], where="post", lw=0.8, label=f"{name} of member {agent}")
    for k, (t0, t1, U) in enumerate(bounds or []):
        ax.hlines([U, -U], t0, t1, colors="k", linestyles="--", lw=0.9, label="bound ±U (146)" if k == 0 else None)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(U_LABEL)
    ax.set_title(title or "Control input with saturation limits (cf. Fig. 12)")
    legend_outside(ax, fontsize=7)
    return fig


def residual(result, *, ax=None, title: str | None = None):
    """‖Bu − ν‖ at every step (cf. Fig. 13: the virtual-input demand the allocation misses)."""
    fig, ax = axes_for(ax, (6.4, 3.2))
    ax.plot(result.step_t, result.step_residual, lw=0.7)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(RESIDUAL_LABEL)
    ax.set_title(title or "Virtual input minus what the allocation delivers (cf. Fig. 13)")
    return fig
