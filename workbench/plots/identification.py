"""Identification figures (thesis Figs. 22-44 style): measured against simulated outputs,
residuals and their autocorrelation, and the servo transfer function ``a1/(s + a2)`` with its
step response (python-control).  Figures read results; they compute no fit.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

UNITS = {"angle": "rad", "omega": "rad/s", "x": "m", "y": "m", "theta": "rad"}


def fit_figure(experiment, yhat, output_names, title: str = ""):
    """Measured (dots) against simulated (line) outputs of one experiment, with the inputs;
    for the WMR also the path in the plane (Figs. 33, 44)."""
    ny = len(output_names)
    wmr = ny == 3
    ncols = 2 if wmr else 1
    fig, axes = plt.subplots(ny + 1, ncols, figsize=(9 if wmr else 7, 2.2 * (ny + 1)), squeeze=False)
    t = experiment.t
    for i, name in enumerate(output_names):
        ax = axes[i, 0]
        ax.plot(t, experiment.y[i], ".", ms=2.5, color="0.4", label="measured")
        ax.plot(t, yhat[i], "-", lw=1.2, color="C0", label="simulated")
        ax.set_ylabel(f"{name} ({UNITS.get(name, '')})")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    ax = axes[ny, 0]
    for k in range(experiment.u.shape[0]):
        ax.step(t, experiment.u[k], where="post", lw=1.0, label=["U_R", "U_L"][k] if wmr else "U")
    ax.set_ylabel("input (V)")
    ax.set_xlabel("t (s)")
    ax.grid(alpha=0.3)
    if wmr:
        ax.legend(fontsize=8)
        gs = axes[0, 1].get_gridspec()
        for a in axes[:, 1]:
            a.remove()
        axp = fig.add_subplot(gs[:, 1])
        axp.plot(experiment.y[0], experiment.y[1], ".", ms=2.5, color="0.4", label="measured")
        axp.plot(yhat[0], yhat[1], "-", color="C0", label="simulated")
        axp.set_xlabel("x (m)")
        axp.set_ylabel("y (m)")
        axp.set_aspect("equal", adjustable="datalim")
        axp.grid(alpha=0.3)
        axp.set_title("path")
    fig.suptitle(title or f"experiment {experiment.name}")
    fig.tight_layout()
    return fig


def residual_figure(experiments, yhats, output_names):
    """Residuals against time, every experiment and output."""
    ny = len(output_names)
    fig, axes = plt.subplots(ny, 1, figsize=(7, 2.2 * ny), squeeze=False)
    for i, name in enumerate(output_names):
        ax = axes[i, 0]
        for e in experiments:
            ax.plot(e.t, e.y[i] - yhats[e.name][i], lw=0.7, label=e.name)
        ax.set_ylabel(f"residual {name} ({UNITS.get(name, '')})")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=7, ncol=4)
    fig.tight_layout()
    return fig


def autocorrelation(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised sample autocorrelation for lags 0..max_lag."""
    x = np.asarray(x, float) - np.mean(x)
    d = float(x @ x)
    return np.array([float(x[: x.size - k] @ x[k:]) / d if d > 0 else 0.0 for k in range(max_lag + 1)])


def autocorrelation_figure(experiments, yhats, output_names, max_lag: int = 50):
    """Residual autocorrelation with the +/-1.96/sqrt(N) band of white noise."""
    ny = len(output_names)
    fig, axes = plt.subplots(ny, 1, figsize=(7, 2.2 * ny), squeeze=False)
    for i, name in enumerate(output_names):
        ax = axes[i, 0]
        n_min = min(e.n for e in experiments)
        lag = min(max_lag, n_min - 1)
        for e in experiments:
            ax.plot(np.arange(lag + 1), autocorrelation(e.y[i] - yhats[e.name][i], lag), ".-", ms=3, lw=0.7,
                    label=e.name)
        band = 1.96 / np.sqrt(n_min)
        ax.axhspan(-band, band, color="0.85", zorder=0)
        ax.set_ylabel(f"ACF {name}")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("lag (samples)")
    axes[0, 0].legend(fontsize=7, ncol=4)
    fig.tight_layout()
    return fig


def transfer_function_figure(motors: dict, t_final: float | None = None):
    """Step responses of ``G(s) = a1/(s + a2)`` (omega/U, the linear part of (157)) with
    python-control; ``motors`` maps a label to ``(a1, a2)``."""
    import control

    fig, ax = plt.subplots(figsize=(7, 3.2))
    for label, (a1, a2) in motors.items():
        G = control.tf([a1], [1.0, a2])
        T = np.linspace(0, t_final or (5.0 / a2 if a2 > 0 else 5.0), 400)
        resp = control.step_response(G, T)
        ax.plot(resp.time, np.squeeze(resp.outputs), label=f"{label}: G(s) = {a1:.4g}/(s + {a2:.4g})")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("omega per volt (rad/s/V)")
    ax.set_title("unit step response of the linear servo model (Coulomb term a3 omitted)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save(fig, path) -> None:
    """Save and close a figure."""
    fig.savefig(path, dpi=110)
    plt.close(fig)
