"""Helpers shared by :func:`~.api.identify` and :func:`~.validation.validate`: noise
estimates, problem construction, the scaled Levenberg-Marquardt call, goodness of fit.

* channel noise ``sigma_c``: MAD of second differences / sqrt(6) (robust to the signal's
  curvature at camera rates), floored at 1e-9 of the channel's range;
* the scaled decision vector ``[p_free / |p0|; q_1; ...; q_E]`` of (157)/(156) output error;
* the second starting point: data smoothed by a cubic Savitzky-Golay filter over ~0.2 s.
"""

from __future__ import annotations

import numpy as np

from workbench.identification import statistics as st
from workbench.identification.data import Dataset
from workbench.identification.output_error import Problem, levenberg_marquardt
from workbench.identification.results import ExperimentFit, FitSummary
from workbench.identification.simulate import nuisance_names

DEFAULT_EPS = 0.05  # rad/s, width of tanh(omega/eps) replacing sgn(omega) in (157)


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


def make_problem(data, geometry, eps, n_sub, free, lo, hi, weights):
    g = geometry.as_list() if geometry is not None and data.model == "wmr" else []
    return Problem(data.model, data.output, data.experiments, g, eps, n_sub, free, lo, hi, weights)


def initial_q(data: Dataset):
    return [e.y[:, 0].copy() if data.output != "omega" else np.zeros(0) for e in data.experiments]


def fit_lm(problem: Problem, p0, Q0, max_iter):
    """LM over ``[p_free/scale; q...]``; returns p, Q, r, J (unscaled columns), iterations, converged."""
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
    z, r, J, it, ok = levenberg_marquardt(fun, z0, lo, hi, max_iter=max_iter)
    p, Q = unpack(z)
    return p, Q, r, J / colscale, it, ok, scale


def cost(problem: Problem, p, Q) -> float:
    with np.errstate(all="ignore"):
        r = problem.residuals(p, Q, with_jacobian=False)
    c = float(r @ r)
    return c if np.isfinite(c) else np.inf


def smoothed(data: Dataset) -> Dataset:
    """The data smoothed by a cubic Savitzky-Golay filter over ~0.2 s (at least 5 samples), used
    only for a second equation-error starting point of the output-error fit."""
    from dataclasses import replace

    from scipy.signal import savgol_filter

    exps = []
    for e in data.experiments:
        m = max(5, int(round(0.2 / float(np.median(np.diff(e.t))))) | 1)
        if m >= e.n:
            exps.append(e)
            continue
        exps.append(replace(e, y=np.vstack([savgol_filter(y, m, 3) for y in e.y])))
    return replace(data, experiments=tuple(exps))
