"""Figures of a two-layer WMR swarm run (thesis Figs. 46-51 and 53-65) and its animation.

Reads a :class:`~workbench.systems.wmr_swarm.WmrSwarmResult` only; computes nothing.  The swarm
layer's figures (Figs. 53-58) are those of :mod:`workbench.plots.swarm`.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from workbench.plots import swarm as swarm_plots  # noqa: E402
from workbench.plots._common import save_figure as _save  # noqa: E402


def wmr_trajectory(result, i: int, path: Path) -> Path:
    """WMR i's path and its online reference (Figs. 46, 50, 59, 63, 65)."""
    w = result.wmr
    fig, ax = plt.subplots(figsize=(5.2, 5))
    ax.plot(w.ref[:, i, 0], w.ref[:, i, 1], "k--", lw=1, label="reference (member of the swarm)")
    ax.plot(w.pose[:, i, 0], w.pose[:, i, 1], lw=1.2, label=f"WMR {i + 1}")
    ax.plot(*w.pose[0, i, :2], "o", ms=4, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"Trajectory tracked by WMR {i + 1} (cf. Figs. 46, 59)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def wmr_inputs(result, i: int, path: Path) -> Path:
    """The low-level inputs v and ω of (173) (Figs. 47-48, 61-62); wheel speeds and voltages too
    for the actuated plant."""
    w = result.wmr
    rows = 4 if w.actuated else 2
    fig, axes = plt.subplots(rows, 1, figsize=(6, 1.9 * rows + 0.6), sharex=True)
    axes[0].plot(w.t, w.v[:, i], lw=0.9)
    axes[0].set_ylabel("v [m/s]")
    axes[1].plot(w.t, w.omega[:, i], lw=0.9)
    axes[1].set_ylabel("ω [rad/s]")
    if w.actuated:
        axes[2].plot(w.t, w.wheels[:, i, 0], lw=0.9, label="ω_R")
        axes[2].plot(w.t, w.wheels[:, i, 1], lw=0.9, label="ω_L")
        axes[2].set_ylabel("wheels [rad/s]")
        axes[2].legend(fontsize=7)
        axes[3].plot(w.t, w.U[:, i, 0], lw=0.9, label="U_R")
        axes[3].plot(w.t, w.U[:, i, 1], lw=0.9, label="U_L")
        axes[3].set_ylabel("U [V]")
        axes[3].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(f"Low-level inputs of WMR {i + 1} (cf. Figs. 47-48, 61-62)")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def wmr_errors(result, path: Path) -> Path:
    """Tracking error ‖x_d − η‖ of every WMR (Figs. 49, 51, 60, 64), log scale."""
    w = result.wmr
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i in range(w.error.shape[1]):
        ax.semilogy(w.t, np.maximum(w.error[:, i], 1e-12), lw=0.8, label=f"WMR {i + 1}")
    T = result.scenario.sync.T_swarm
    if math.isfinite(T):
        for k in np.arange(T, w.t[-1] + 1e-9, T):
            ax.axvline(k, color="0.85", lw=0.5, zorder=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [m]")
    ax.set_title("Tracking errors of the WMRs (cf. Figs. 49, 51, 60, 64)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3)
    return _save(fig, path)


def all_wmr_trajectories(result, path: Path) -> Path:
    w = result.wmr
    M = w.error.shape[1]
    cols = 3
    rows = -(-M // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.2 * rows))
    for i, ax in enumerate(np.ravel(axes)):
        if i >= M:
            ax.axis("off")
            continue
        ax.plot(w.ref[:, i, 0], w.ref[:, i, 1], "k--", lw=0.7)
        ax.plot(w.pose[:, i, 0], w.pose[:, i, 1], lw=0.9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"WMR {i + 1}", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle("Every WMR (solid) and its member's path (dashed)")
    return _save(fig, path)


def figures(result, folder) -> list[Path]:
    """Every figure of one run into ``folder``."""
    folder = Path(folder)
    sw = result.swarm
    U = result.scenario.swarm.allocation
    bound = U.bound_at if math.isfinite(U.u_max) else None
    paths = swarm_plots.all_figures(sw, folder, bound=bound)  # Figs. 53-58
    M = result.wmr.error.shape[1]
    other = min(1, M - 1)
    paths += [wmr_trajectory(result, 0, folder / "wmr1_trajectory.png"),
              wmr_trajectory(result, other + 1 if M > 2 else other, folder / "wmr_other_trajectory.png"),
              wmr_inputs(result, 0, folder / "wmr1_inputs.png"),
              wmr_errors(result, folder / "wmr_errors.png"),
              all_wmr_trajectories(result, folder / "wmr_trajectories.png")]
    return paths


def animate(result, folder, fps: int = 20, trail_s: float = 2.0, max_frames: int = 400,
            frame_dt: float | None = None, size: float = 5.5) -> Path:
    """``animation.gif``: swarm members (circles) and WMRs (arrows: position and heading) with
    trails, written headless by matplotlib's PillowWriter.  A frame every ``frame_dt`` s of
    simulated time (default ``1/fps``: real time), at most ``max_frames``."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    folder = Path(folder)
    w, sw = result.wmr, result.swarm
    t = w.t
    frame_dt = 1.0 / fps if frame_dt is None else frame_dt
    step = max(1, int(round(frame_dt / max(t[1] - t[0], 1e-12)))) if len(t) > 1 else 1
    idx = np.arange(0, len(t), step)[:max_frames]
    trail = max(1, int(round(trail_s / max(t[1] - t[0], 1e-12)))) if len(t) > 1 else 1
    M = w.error.shape[1]
    fig, ax = plt.subplots(figsize=(size, size))
    allx = np.concatenate([sw.x[:, :, 0].ravel(), w.pose[:, :, 0].ravel()])
    ally = np.concatenate([sw.x[:, :, 1].ravel(), w.pose[:, :, 1].ravel()])
    pad = 0.5
    ax.set_xlim(np.nanmin(allx) - pad, np.nanmax(allx) + pad)
    ax.set_ylim(np.nanmin(ally) - pad, np.nanmax(ally) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    colors = plt.cm.tab10(np.arange(M) % 10)
    members = ax.scatter(sw.x[0, :, 0], sw.x[0, :, 1], s=18, c="none", edgecolors=colors, label="swarm members")
    trails = [ax.plot([], [], lw=0.8, color=colors[i])[0] for i in range(M)]
    arrows = ax.quiver(w.pose[0, :, 0], w.pose[0, :, 1], np.cos(w.pose[0, :, 2]), np.sin(w.pose[0, :, 2]),
                       color=colors, scale=25, width=0.008, label="WMRs (heading)")
    centre, = ax.plot([], [], "k+", ms=10, label="centre x̄")
    title = ax.set_title("")
    ax.legend(fontsize=7, loc="upper right")

    def draw(k):
        members.set_offsets(sw.x[k, :, :2])
        arrows.set_offsets(w.pose[k, :, :2])
        arrows.set_UVC(np.cos(w.pose[k, :, 2]), np.sin(w.pose[k, :, 2]))
        lo = max(0, k - trail)
        for i in range(M):
            trails[i].set_data(w.pose[lo : k + 1, i, 0], w.pose[lo : k + 1, i, 1])
        centre.set_data([sw.centre[k, 0]], [sw.centre[k, 1]])
        title.set_text(f"{result.scenario.name}: t = {t[k]:.2f} s")
        return [members, arrows, centre, title, *trails]

    anim = FuncAnimation(fig, draw, frames=idx, blit=False)
    path = folder / "animation.gif"
    tmp = folder / ".animation.tmp.gif"
    anim.save(tmp, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    tmp.replace(path)
    return path
