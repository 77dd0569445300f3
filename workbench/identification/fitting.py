"""Helpers shared by :func:`~.api.identify` and :func:`~.validation.validate`: noise
estimates, problem construction, the scaled Levenberg-Marquardt call, goodness of fit.

* channel noise ``sigma_c``: MAD of second differences / sqrt(6) (robust to the signal's
  curvature at camera rates), floored at 1e-9 of the channel's range;
* the scaled decision vector ``[p_free / |p0|; q_1; ...; q_E]`` of (157)/(156) output error;
* Huber's loss by iteratively reweighted least squares (:func:`fit_huber`);
* the second starting point: data smoothed by a cubic Savitzky-Golay filter over ~0.2 s.
"""

from __future__ import annotations

import numpy as np

from dataclasses import dataclass

from workbench.identification import statistics as st
from workbench.identification.data import Dataset
from workbench.identification.equation_error import huber_weights, robust_sigma
from workbench.identification.grid import change_flags, piece_for, refined_grid, speed_switch_flags
from workbench.identification.multiple_shooting import multiple_shooting
from workbench.identification.options import DEFAULT_EPS, Model, Shooting  # noqa: F401 (DEFAULT_EPS re-exported)
from workbench.identification.output_error import Problem, levenberg_marquardt
from workbench.identification.results import ExperimentFit, FitSummary
from workbench.identification.simulate import nuisance_names


def noise_estimate(data: Dataset) -> np.ndarray:
    """Robust per-channel noise level from second differences (MAD), floored."""
    ny = len(data.output_names)
    out = np.zeros(ny)
    for c in range(ny):
        d = np.concatenate([np.diff(e.y[c], 2) for e in data.experiments])
        s = 1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(6.0)
        span = max(float(np.ptp(np.concatenate([e.y[c] for e in data.experiments]))), 1e-12)
        out[c] = max(s, 1e-9 * span)
    return out


def channel_weights(data: Dataset) -> np.ndarray:
    """The channel weights ``1/sigma_c`` a fit starts from: the WMR's from :func:`noise_estimate`
    (x, y in metres, theta in radians), the servo's one channel 1."""
    return 1.0 / noise_estimate(data) if data.model is Model.WMR else np.ones(1)


def summaries(problem: Problem, p, Q, data: Dataset, iterations=0, converged=True) -> FitSummary:
    names = data.output_names
    qn = nuisance_names(data.model, data.output)
    per, ally, allh = {}, [], []
    for (Y, _), e, q in zip(problem.simulate(p, Q), data.experiments, Q):
        n_by = {c: st.nrmse(e.y[i], Y[i]) for i, c in enumerate(names)}
        r_by = {c: float(np.sqrt(np.mean((e.y[i] - Y[i]) ** 2))) for i, c in enumerate(names)}
        per[e.name] = ExperimentFit(e.name, e.n, st.nrmse(e.y, Y),
                                    float(np.sqrt(np.mean((e.y - Y) ** 2))), n_by, r_by,
                                    {k: float(v) for k, v in zip(qn, q)})
        ally.append(e.y)
        allh.append(Y)
    y, h = np.hstack(ally), np.hstack(allh)
    n_by = {c: st.nrmse(y[i], h[i]) for i, c in enumerate(names)}
    r_by = {c: float(np.sqrt(np.mean((y[i] - h[i]) ** 2))) for i, c in enumerate(names)}
    return FitSummary(st.nrmse(y, h), float(np.sqrt(np.mean((y - h) ** 2))), n_by, r_by,
                      per, iterations, converged)


def make_problem(data, geometry, eps, n_sub, free, lo, hi, weights, grids=None):
    g = geometry.as_list() if geometry is not None and data.model is Model.WMR else []
    return Problem(data.model, data.output, data.experiments, g, eps, n_sub, free, lo, hi,
                   np.asarray(weights, float), grids)


def initial_q(data: Dataset):
    return [e.y[:, 0].copy() if data.output != "omega" else np.zeros(0) for e in data.experiments]


@dataclass(frozen=True)
class OutputErrorFit:
    """An output-error solution: parameters ``p``, nuisances ``Q``, the weighted residual ``r``
    and its Jacobian ``J`` (unscaled columns: free parameters, then the nuisances)."""

    p: np.ndarray
    Q: list
    r: np.ndarray
    J: np.ndarray
    iterations: int
    converged: bool


def fit_lm(problem: Problem, p0, Q0, max_iter) -> OutputErrorFit:
    """Levenberg-Marquardt over ``[p_free/scale; q...]`` (single shooting)."""
    free = np.flatnonzero(problem.free)
    scale = np.where(np.abs(p0) > 0, np.abs(p0), 1.0)
    nq, E = problem.nq, len(Q0)

    def unpack(z):
        p = np.array(p0, float)
        p[free] = z[: free.size] * scale[free]
        return p, [z[free.size + k * nq: free.size + (k + 1) * nq] for k in range(E)]

    cols = np.concatenate([free, problem.spec.np + np.arange(E * nq)]).astype(int)
    colscale = np.concatenate([scale[free], np.ones(E * nq)])

    def fun(z):
        p, Q = unpack(z)
        r, J = problem.residuals(p, Q)
        return r, J[:, cols] * colscale

    z0 = np.concatenate([np.asarray(p0, float)[free] / scale[free]] + [np.asarray(q, float) for q in Q0])
    lo = np.concatenate([problem.lo[free] / scale[free], np.full(E * nq, -np.inf)])
    hi = np.concatenate([problem.hi[free] / scale[free], np.full(E * nq, np.inf)])
    res = levenberg_marquardt(fun, z0, lo, hi, max_iter=max_iter)
    p, Q = unpack(res.z)
    return OutputErrorFit(p, Q, res.r, res.J / colscale, res.iterations, res.converged)


def jacobian_at(problem: Problem, p, Q, iterations=0, converged=True) -> OutputErrorFit:
    """Residual and (free-parameter, nuisance) Jacobian at a given solution, without iterating."""
    free = np.flatnonzero(problem.free)
    cols = np.concatenate([free, problem.spec.np + np.arange(len(Q) * problem.nq)]).astype(int)
    r, J = problem.residuals(p, Q)
    return OutputErrorFit(np.asarray(p, float), list(Q), r, J[:, cols], iterations, converged)


def solve(problem: Problem, p0, Q0, max_iter, shooting: Shooting, interval: float) -> OutputErrorFit:
    """One output-error solve by the chosen transcription."""
    if shooting == Shooting.MULTIPLE:
        ms = multiple_shooting(problem, p0, Q0, interval, max_iter=max(max_iter, 200))
        return jacobian_at(problem, ms.p, ms.Q, ms.iterations, ms.converged)
    return fit_lm(problem, p0, Q0, max_iter)


@dataclass(frozen=True)
class RobustInfo:
    """Huber IRLS outcome: per-channel robust scale and the frames it down-weighted."""

    delta: float
    sigma: dict
    downweighted: int
    frames: int
    outliers: tuple          # ({"experiment", "t", "channel", "residual", "weight"}, ...)
    outer_iterations: int

    def to_dict(self) -> dict:
        return {"loss": "huber", "delta": self.delta, "sigma": self.sigma, "downweighted_frames": self.downweighted,
                "frames": self.frames, "outlier_threshold_sigma": OUTLIER_SIGMA,
                "outliers": list(self.outliers), "irls_iterations": self.outer_iterations}


OUTLIER_SIGMA = 4.0  # frames with a residual beyond this many robust std devs are listed as outliers
MAX_LISTED = 200


def huber_update(problem: Problem, p, Q, delta: float, names) -> tuple[np.ndarray, list]:
    """Set the channel weights to 1/sigma_c (robust per-channel scale of the residuals) and the
    frame weights to the square roots of Huber's IRLS weights; returns (sigma, raw residuals)."""
    raw = problem.raw_residuals(p, Q)
    allr = np.hstack(raw)
    sigma = np.array([robust_sigma(allr[c]) for c in range(allr.shape[0])])
    problem.weights = 1.0 / sigma
    problem.frame_weights = [np.sqrt(huber_weights(r / sigma[:, None], delta)) for r in raw]
    return sigma, raw


def fit_huber(problem: Problem, p0, Q0, max_iter, shooting, interval, delta, names, max_outer=12):
    """Huber's M-estimate by iteratively reweighted least squares around :func:`solve` (the first
    pass by the chosen transcription, the reweighted passes by single shooting, warm-started)."""
    p, Q = np.asarray(p0, float), Q0
    its, prev, outer = 0, None, 0
    for outer in range(1, max_outer + 1):
        huber_update(problem, p, Q, delta, names)
        fw = np.concatenate([f.ravel() for f in problem.frame_weights])
        change = np.inf if prev is None else float(np.max(np.abs(fw - prev)))
        prev = fw
        if change < 1e-3:
            break
        fit = solve(problem, p, Q, max_iter if outer == 1 else min(max_iter, 8),
                    shooting if outer == 1 else Shooting.SINGLE, interval)
        its += fit.iterations
        moved = float(np.max(np.abs(fit.p - p) / (1e-12 + np.abs(p))))
        p, Q = fit.p, fit.Q
        if outer > 1 and moved < 1e-7:
            break
    sigma, raw = huber_update(problem, p, Q, delta, names)
    problem.frame_weights = None   # r, J of the standardised residuals, for the sandwich covariance
    fit = jacobian_at(problem, p, Q, its, True)
    return fit, robust_summary(problem, raw, sigma, delta, outer)


def robust_summary(problem: Problem, raw, sigma, delta, outer) -> RobustInfo:
    down, frames, listed = 0, 0, []
    chans = _channel_names(problem)
    for e, r in zip(problem.experiments, raw):
        u = r / sigma[:, None]
        frames += e.n
        down += int(np.any(np.abs(u) > delta, axis=0).sum())
        for c, k in zip(*np.nonzero(np.abs(u) > OUTLIER_SIGMA)):
            if len(listed) < MAX_LISTED:
                listed.append({"experiment": e.name, "t": float(e.t[k]), "channel": chans[c],
                               "residual": float(r[c, k]), "weight": float(delta / abs(u[c, k]))})
    return RobustInfo(delta, {c: float(s) for c, s in zip(chans, sigma)}, down, frames, tuple(listed), outer)


def _channel_names(problem: Problem):
    return ("x", "y", "theta") if problem.model == Model.WMR else (problem.output,)


def accurate_grids(problem, p) -> tuple:
    """Grids refined at input changes and where a simulated speed switches sign at ``p``."""
    speeds = problem.speeds(p)
    piece = piece_for(max(float(np.max(e.dt)) for e in problem.experiments), problem.n_sub)
    return tuple(refined_grid(e, change_flags(e) | speed_switch_flags(s, e.u), piece)
                 for e, s in zip(problem.experiments, speeds))


def cost(problem: Problem, p, Q) -> float:
    with np.errstate(all="ignore"):
        r = problem.residuals(p, Q, with_jacobian=False)
    c = float(r @ r)
    return c if np.isfinite(c) else np.inf


def smoothed(data: Dataset) -> Dataset:
    """The data smoothed by a running median over 5 samples (robust to isolated mis-detected
    frames) and then a cubic Savitzky-Golay filter over ~0.2 s (at least 5 samples), used only
    for a second equation-error starting point of the output-error fit."""
    from dataclasses import replace

    from scipy.ndimage import median_filter
    from scipy.signal import savgol_filter

    exps = []
    for e in data.experiments:
        m = max(5, int(round(0.2 / float(np.median(np.diff(e.t))))) | 1)
        if m >= e.n:
            exps.append(e)
            continue
        exps.append(replace(e, y=np.vstack([savgol_filter(median_filter(y, size=5, mode="nearest"), m, 3)
                                            for y in e.y])))
    return replace(data, experiments=tuple(exps))
