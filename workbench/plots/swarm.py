"""Figures of one energetic-swarm run, like thesis Figs. 1-5 and 12-13 (reads results only)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from workbench.plots._common import save_figure as _save  # noqa: E402


def trajectories(result, path: Path, title: str | None = None) -> Path:
    """Members' trajectories and the centre (Fig. 1; Figs. 6-11 for other targets)."""
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for i in range(result.M):
        ax.plot(result.x[:, i, 0], result.x[:, i, 1], lw=0.6, label=f"agent {i + 1}")
    ax.plot(result.centre[:, 0], result.centre[:, 1], "k-", lw=1.5, label="centre x̄")
    ax.plot(result.centre_des[:, 0], result.centre_des[:, 1], "k--", lw=1, label="x̄_des")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title or "Trajectories of the swarm members (cf. Fig. 1)")
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def _series(t, ys, labels, ylabel, title, path, styles=None):
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for k, (y, lab) in enumerate(zip(ys, labels)):
        ax.plot(t, y, (styles or ["-"] * len(ys))[k], lw=1, label=lab)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def size(result, path: Path) -> Path:
    return _series(result.t, [result.rho], ["ρ (100)"], "swarm size ρ", "Swarm size (cf. Fig. 2)", path)


def centre_tracking(result, path: Path) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(6, 4.4), sharex=True)
    for j, (ax, name) in enumerate(zip(axes, ["x̄", "ȳ"])):
        ax.plot(result.t, result.centre[:, j], lw=1, label=name)
        ax.plot(result.t, result.centre_des[:, j], "--", lw=1, label=f"{name}_des")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("Trajectory tracking of the swarm centre (cf. Fig. 3)")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def temperature(result, path: Path) -> Path:
    return _series(result.t, [result.T, result.T_des], ["T (97)", "T_des"], "T",
                   "Swarm temperature regulation (cf. Fig. 4)", path, ["-", "--"])


def potential(result, path: Path) -> Path:
    return _series(result.t, [result.J, result.J_des], ["J (101)", "J_des"], "J",
                   "Swarm potential regulation (cf. Fig. 5)", path, ["-", "--"])


def inputs(result, path: Path, agent: int = 1, bound=None) -> Path:
    """u^ext of one agent (Fig. 12) and the virtual-input residual ‖Bu − ν‖ (Fig. 13)."""
    fig, axes = plt.subplots(2, 1, figsize=(6, 4.8), sharex=False)
    ax = axes[0]
    i = agent - 1
    for j, name in enumerate(["u_x", "u_y", "u_z"][: result.n]):
        ax.plot(result.t, result.u[:, i, j], lw=0.8, label=f"{name} of agent {agent}")
    if bound is not None:
        b = np.asarray([bound(t) for t in result.t])
        if np.isfinite(b).any():
            ax.plot(result.t, b, "k--", lw=0.8, label="±u_max")
            ax.plot(result.t, -b, "k--", lw=0.8)
    ax.set_ylabel("u^ext")
    ax.set_title("External inputs (cf. Fig. 12) and allocation residual (cf. Fig. 13)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    res = np.where(result.step_residual > 0, result.step_residual, np.nan)
    ax.semilogy(result.step_t, res, lw=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖Bu − ν‖")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def all_figures(result, folder: Path, bound=None) -> list[Path]:
    """Write every figure of one run into ``folder``; returns the paths."""
    folder = Path(folder)
    return [
        trajectories(result, folder / "trajectories.png"),
        size(result, folder / "size.png"),
        centre_tracking(result, folder / "centre.png"),
        temperature(result, folder / "temperature.png"),
        potential(result, folder / "potential.png"),
        inputs(result, folder / "inputs.png", bound=bound),
    ]
