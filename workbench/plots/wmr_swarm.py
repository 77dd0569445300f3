"""Figures of a two-layer WMR swarm run (thesis Figs. 46-51 and 53-65) and its animation.

Reads a :class:`~workbench.systems.wmr_swarm.WmrSwarmResult` only; computes nothing.  The swarm
layer's figures (Figs. 53-58) are those of :mod:`workbench.plots.swarm`.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from workbench.plots import swarm as swarm_plots
from workbench.plots._common import DEFAULT_DPI, TIME_LABEL, axes_for, figure_for, legend_outside, save_all

__all__ = ["wmr_trajectory", "wmr_inputs", "wmr_errors", "all_wmr_trajectories", "figures", "animate"]


def wmr_trajectory(result, i: int, *, ax=None):
    """WMR i's path and its online reference (Figs. 46, 50, 59, 63, 65); ``i`` counts from 0."""
    w = result.wmr
    fig, ax = axes_for(ax, (6.8, 5.0))
    ax.plot(w.ref[:, i, 0], w.ref[:, i, 1], "k--", lw=1, label="reference (member of the swarm)")
    ax.plot(w.pose[:, i, 0], w.pose[:, i, 1], lw=1.2, label=f"WMR {i + 1}")
    ax.plot(*w.pose[0, i, :2], "o", ms=4, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"Trajectory tracked by WMR {i + 1} (cf. Figs. 46, 59)")
    legend_outside(ax)
    return fig


def wmr_inputs(result, i: int, *, fig=None):
    """The low-level inputs v and ω of (173) (Figs. 47-48, 61-62); wheel speeds and voltages too
    for the actuated plant."""
    w = result.wmr
    rows = 4 if w.actuated else 2
    fig = figure_for(fig, (7.0, 1.9 * rows + 0.6))
    axes = fig.subplots(rows, 1, sharex=True)
    axes[0].plot(w.t, w.v[:, i], lw=0.9)
    axes[0].set_ylabel("v [m/s]")
    axes[1].plot(w.t, w.omega[:, i], lw=0.9)
    axes[1].set_ylabel("ω [rad/s]")
    if w.actuated:
        axes[2].plot(w.t, w.wheels[:, i, 0], lw=0.9, label="ω_R")
        axes[2].plot(w.t, w.wheels[:, i, 1], lw=0.9, label="ω_L")
        axes[2].set_ylabel("wheels [rad/s]")
        legend_outside(axes[2])
        axes[3].plot(w.t, w.U[:, i, 0], lw=0.9, label="U_R")
        axes[3].plot(w.t, w.U[:, i, 1], lw=0.9, label="U_L")
        axes[3].set_ylabel("U [V]")
        legend_outside(axes[3])
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(f"Low-level inputs of WMR {i + 1} (cf. Figs. 47-48, 61-62)")
    axes[-1].set_xlabel(TIME_LABEL)
    return fig


def wmr_errors(result, *, ax=None):
    """Tracking error ‖x_d − η‖ of every WMR (Figs. 49, 51, 60, 64), log scale; the
    re-synchronisations every T_swarm as light vertical lines."""
    w = result.wmr
    fig, ax = axes_for(ax, (7.2, 3.6))
    for i in range(w.error.shape[1]):
        ax.semilogy(w.t, np.maximum(w.error[:, i], 1e-12), lw=0.8, label=f"WMR {i + 1}")
    T = result.scenario.sync.T_swarm
    if math.isfinite(T):
        for k in np.arange(T, w.t[-1] + 1e-9, T):
            ax.axvline(k, color="0.85", lw=0.5, zorder=0)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel("tracking error [m]")
    ax.set_title("Tracking errors of the WMRs (cf. Figs. 49, 51, 60, 64)")
    ax.grid(alpha=0.3, which="both")
    legend_outside(ax, fontsize=7)
    return fig


def all_wmr_trajectories(result, *, fig=None):
    """Every WMR's path (solid) and its member's (dashed), one panel each."""
    w = result.wmr
    M = w.error.shape[1]
    cols = min(3, M)
    rows = -(-M // cols)
    fig = figure_for(fig, (3.4 * cols, 3.3 * rows + 0.4))
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for i, ax in enumerate(axes):
        if i >= M:
            ax.set_visible(False)
            continue
        ax.plot(w.ref[:, i, 0], w.ref[:, i, 1], "k--", lw=0.7)
        ax.plot(w.pose[:, i, 0], w.pose[:, i, 1], lw=0.9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"WMR {i + 1}", fontsize=9)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle("Every WMR (solid) and its member's path (dashed)")
    return fig


def figures(result, folder, *, formats=("png",), dpi: float = DEFAULT_DPI) -> list[Path]:
    """Save every figure of one run into ``folder`` (the swarm layer's, Figs. 53-58, and the
    robots'; one file per format); returns the paths."""
    sw = result.swarm
    U = result.scenario.swarm.allocation
    bound = U.bound_at if math.isfinite(U.u_max) else None
    paths = swarm_plots.all_figures(sw, folder, bound=bound, formats=formats, dpi=dpi)  # Figs. 53-58
    M = result.wmr.error.shape[1]
    other = min(1, M - 1)
    paths += save_all([("wmr1_trajectory", wmr_trajectory(result, 0)),
                       ("wmr_other_trajectory", wmr_trajectory(result, other + 1 if M > 2 else other)),
                       ("wmr1_inputs", wmr_inputs(result, 0)), ("wmr_errors", wmr_errors(result)),
                       ("wmr_trajectories", all_wmr_trajectories(result))], folder, formats=formats, dpi=dpi)
    return paths


#: the GIF's text sizes (points at :data:`GIF_DPI`): readable at the GIF's own size
GIF_FONTS = {"title": 12, "label": 11, "ticks": 10, "legend": 9}
GIF_DPI = 100


def animate(result, folder, *, fps: float = 20, trail_s: float = 2.0, max_frames: int = 400,
            frame_dt: float | None = None, size: float = 6.0, progress=None) -> Path:
    """``animation.gif`` in ``folder``: swarm members (circles) and WMRs (arrows: position and
    heading) with ``trail_s`` s trails, the centre x̄ (95) and the time; returns its path.

    A frame every ``frame_dt`` s of simulated time (default ``1/fps``: real time), at most
    ``max_frames``, ``size`` inches square at :data:`GIF_DPI` with the text sizes of
    :data:`GIF_FONTS`.  Drawn without pyplot (headless) and written atomically with Pillow, all
    frames on one palette.  ``progress``: a callback ``progress(done, total)`` called after each
    frame (a :class:`workbench.progress.Progress` is one).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib import colormaps
    from PIL import Image

    from workbench.io import atomic_write_bytes
    from workbench.plots._common import new_figure

    folder = Path(folder)
    w, sw = result.wmr, result.swarm
    t = w.t
    frame_dt = 1.0 / fps if frame_dt is None else frame_dt
    step = max(1, int(round(frame_dt / max(t[1] - t[0], 1e-12)))) if len(t) > 1 else 1
    idx = np.arange(0, len(t), step)[:max_frames]
    trail = max(1, int(round(trail_s / max(t[1] - t[0], 1e-12)))) if len(t) > 1 else 1
    M = w.error.shape[1]
    fig = new_figure((size, size + 0.6))
    fig.set_dpi(GIF_DPI)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    allx = np.concatenate([sw.x[:, :, 0].ravel(), w.pose[:, :, 0].ravel()])
    ally = np.concatenate([sw.x[:, :, 1].ravel(), w.pose[:, :, 1].ravel()])
    pad = 0.5
    ax.set_xlim(np.nanmin(allx) - pad, np.nanmax(allx) + pad)
    ax.set_ylim(np.nanmin(ally) - pad, np.nanmax(ally) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]", fontsize=GIF_FONTS["label"])
    ax.set_ylabel("y [m]", fontsize=GIF_FONTS["label"])
    ax.tick_params(labelsize=GIF_FONTS["ticks"])
    colors = colormaps["tab10"](np.arange(M) % 10)
    members = ax.scatter(sw.x[0, :, 0], sw.x[0, :, 1], s=30, c="none", edgecolors=colors, label="swarm members")
    trails = [ax.plot([], [], lw=0.9, color=colors[i])[0] for i in range(M)]
    arrows = ax.quiver(w.pose[0, :, 0], w.pose[0, :, 1], np.cos(w.pose[0, :, 2]), np.sin(w.pose[0, :, 2]),
                       color=colors, scale=25, width=0.008, label="WMRs (heading)")
    centre, = ax.plot([], [], "k+", ms=12, label="centre x̄ (95)")
    title = ax.set_title(f"{result.scenario.name}: t = {t[idx[0]]:.2f} s", fontsize=GIF_FONTS["title"])
    ax.legend(fontsize=GIF_FONTS["legend"], loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3,
              borderaxespad=0.0)
    canvas.draw()
    fig.set_layout_engine("none")  # laid out once: every frame the same size and place

    def frame(k):
        members.set_offsets(sw.x[k, :, :2])
        arrows.set_offsets(w.pose[k, :, :2])
        arrows.set_UVC(np.cos(w.pose[k, :, 2]), np.sin(w.pose[k, :, 2]))
        lo = max(0, k - trail)
        for i in range(M):
            trails[i].set_data(w.pose[lo : k + 1, i, 0], w.pose[lo : k + 1, i, 1])
        centre.set_data([sw.centre[k, 0]], [sw.centre[k, 1]])
        title.set_text(f"{result.scenario.name}: t = {t[k]:.2f} s")
        canvas.draw()
        return Image.frombuffer("RGBA", canvas.get_width_height(), bytes(canvas.buffer_rgba())).convert("RGB")

    frames = []
    for n, k in enumerate(idx):
        rgb = frame(k)
        # one palette for all frames (the first's): colours do not flicker, and a frame is 1 byte a pixel
        frames.append(rgb.quantize(colors=255, dither=0) if not frames else rgb.quantize(palette=frames[0], dither=0))
        if progress is not None:
            progress(n + 1, len(idx))
    buffer = io.BytesIO()
    frames[0].save(buffer, format="GIF", save_all=True, append_images=frames[1:], loop=0,
                   duration=max(20, int(round(1000.0 / fps))))
    return atomic_write_bytes(folder / "animation.gif", buffer.getvalue())
