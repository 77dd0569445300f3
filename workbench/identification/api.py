"""Identification driver: ``identify(data, method=...)`` and ``validate(result, data)``.

Order of work in :func:`identify`:

1. the equation-error estimate (157)-(162) -- the result itself for ``method="equation-error"``,
   otherwise the initial guess (``a2 <= 0`` is replaced by ``1/(10 dt)``);
2. output error: Levenberg-Marquardt single shooting, or multiple shooting
   (:mod:`.output_error`, constrained Gauss-Newton for multiple shooting, polished by single
   shooting); for the WMR the channel weights ``1/sigma_c`` (x, y, theta) start from
   a robust noise estimate of the data and are re-estimated from the residuals once;
3. covariance, correlation, condition number and warnings (:mod:`.statistics`);
4. per-experiment fits (each experiment alone, started from the pooled estimate) and their
   average, the thesis's way of combining experiments (Tables 2-4, 8-9).
"""

from __future__ import annotations

import numpy as np

from workbench.errors import InputError
from workbench.identification import statistics as st
from workbench.identification.data import Dataset, Geometry
from workbench.identification.equation_error import fit_equation_error
from workbench.identification.fitting import (DEFAULT_EPS, cost, fit_lm, initial_q, make_problem, noise_estimate, smoothed,
                                             summaries)
from workbench.identification.output_error import multiple_shooting, substeps_for
from workbench.identification.results import Identifiability, IdentificationResult, ParameterEstimate
from workbench.identification.simulate import SPECS
from workbench.identification.validation import predictions, validate  # noqa: F401 (public API)

METHODS = ("output-error", "equation-error")
PER_EXPERIMENT_MAX_ITER = 30  # single-experiment fits are often unidentifiable; do not chase the valley


def _check_names(kind: str, given: dict | None, names) -> dict:
    given = dict(given or {})
    for k in given:
        if k not in names:
            raise InputError(k, f"unknown parameter in {kind}; expected one of {', '.join(names)}")
    return given


def identify(data: Dataset, method: str = "output-error", geometry: Geometry | None = None,
             fix: dict | None = None, bounds: dict | None = None, initial: dict | None = None,
             eps: float = DEFAULT_EPS, shooting: str = "single", interval: float = 1.0,
             substeps: int | None = None, per_experiment: bool = True, max_iter: int = 100) -> IdentificationResult:
    """Identify the servo (157) or WMR (156) parameters from validated data.

    Parameters
    ----------
    data : Dataset
        From :func:`~workbench.identification.data.load_data`.
    method : {"output-error", "equation-error"}
    geometry : Geometry
        Required for the WMR (ERRATA 9).
    fix : dict
        ``{name: value}`` parameters held fixed (e.g. ``{"a3": 0.0}``).
    bounds : dict
        ``{name: (lo, hi)}``.
    initial : dict
        Initial values overriding the equation-error start (output error only).
    eps : float
        Smoothing width (rad/s) of ``tanh(omega/eps)`` for ``sgn(omega)`` in the output-error model.
    shooting : {"single", "multiple"}
    interval : float
        Multiple-shooting node spacing (s).
    substeps : int, optional
        RK4 substeps per sample interval (default from :func:`.output_error.substeps_for`).
    per_experiment : bool
        Also fit each experiment alone (when there are several).
    """
    if method not in METHODS:
        raise InputError("--method", f"unknown method {method!r}; expected {' or '.join(METHODS)}")
    if shooting not in ("single", "multiple"):
        raise InputError("--shooting", f"unknown shooting {shooting!r}; expected single or multiple")
    if not (eps > 0 and np.isfinite(eps)):
        raise InputError("--epsilon", f"must be positive, got {eps}")
    if data.model == "wmr" and geometry is None:
        raise InputError("geometry", "a WMR file needs --wheel-radius (or --wheel-radius-right/--wheel-radius-left) "
                         "and --axle-length, or --geometry FILE.toml")
    names = SPECS[data.model].param_names
    fix = {k: float(v) for k, v in _check_names("--fix", fix, names).items()}
    bounds = _check_names("--bounds", bounds, names)
    initial = _check_names("--initial", initial, names)
    lo = np.array([bounds.get(n, (-np.inf, np.inf))[0] for n in names], float)
    hi = np.array([bounds.get(n, (-np.inf, np.inf))[1] for n in names], float)
    for n, v in fix.items():
        if n in bounds and not lo[names.index(n)] <= v <= hi[names.index(n)]:
            raise InputError(n, f"fixed value {v:g} lies outside its bounds {bounds[n]}")
    if len(fix) == len(names):
        raise InputError("--fix", "every parameter is fixed: nothing to identify")
    free = np.array([n not in fix for n in names])
    dt = float(np.median(np.concatenate([np.diff(e.t) for e in data.experiments])))

    ee, ee_cov, ee_free, ee_A = fit_equation_error(data, geometry, fix, lo, hi, names)
    if method == "equation-error":
        p = ee
        n_sub = substeps or substeps_for([e.dt for e in data.experiments], p, data.model, eps)
        w = 1.0 / noise_estimate(data) if data.model == "wmr" else np.ones(1)
        prob = make_problem(data, geometry, eps, n_sub, np.zeros(len(names), bool), lo, hi, w)
        Q0 = initial_q(data)
        if prob.nq:
            _, Q, *_ = fit_lm(prob, p, Q0, max_iter)
        else:
            Q = Q0
        fit = summaries(prob, p, Q, data)
        cov_p = ee_cov
        free_idx = ee_free
        cond = max(st.reduced_condition(A, np.zeros((A.shape[0], 0)), vals) for A, vals in
                   zip(ee_A, _block_values(p, ee_free, ee_A)))
        dof = max(sum(A.shape[0] for A in ee_A) - len(ee_free), 1)
        iterations, converged = 0, True
    else:
        w = 1.0 / noise_estimate(data) if data.model == "wmr" else np.ones(1)
        Q0 = initial_q(data)
        starts = [ee]
        if len(initial) < len(names) - len(fix):
            starts.append(fit_equation_error(smoothed(data), geometry, fix, lo, hi, names)[0])
        cands = []
        for s in starts:
            c = np.array([initial.get(n, fix.get(n, s[i])) for i, n in enumerate(names)], float)
            for i, n in enumerate(names):
                if n.startswith("a2") and n not in fix and n not in initial and not c[i] > 0:
                    c[i] = 1.0 / (10 * dt)
            cands.append(np.clip(c, lo, hi))
        if len(cands) > 1:
            trial = make_problem(data, geometry, eps, substeps or 4, free, lo, hi, w)
            costs = [cost(trial, c, Q0) for c in cands]
            p0 = cands[int(np.argmin(costs))]
        else:
            p0 = cands[0]
        n_sub = substeps or substeps_for([e.dt for e in data.experiments], p0, data.model, eps)
        prob = make_problem(data, geometry, eps, n_sub, free, lo, hi, w)
        if shooting == "multiple":
            scale = np.where(np.abs(p0) > 0, np.abs(p0), 1.0)
            p0, Q0, it_ms, _ = multiple_shooting(prob, p0, Q0, scale, interval)
        p, Q, r, J, iterations, converged, _ = fit_lm(prob, p0, Q0, max_iter)
        if data.model == "wmr":
            sims = prob.simulate(p, Q)
            res = np.hstack([e.y - Y for (Y, _), e in zip(sims, data.experiments)])
            prob.weights = 1.0 / np.maximum(np.sqrt(np.mean(res ** 2, axis=1)), 1e-12)
            p, Q, r, J, it2, converged, _ = fit_lm(prob, p, Q, max_iter)
            iterations += it2
        cov, dof = st.covariance(J, r)
        k = int(free.sum())
        cov_p = cov[:k, :k]
        free_idx = list(np.flatnonzero(free))
        cond = st.reduced_condition(J[:, :k], J[:, k:], p[free_idx])
        fit = summaries(prob, p, Q, data, iterations, converged)

    se_all = np.zeros(len(names))
    se_free = np.sqrt(np.abs(np.diag(cov_p)))
    se_all[free_idx] = se_free
    params = {}
    at_bounds = []
    for i, n in enumerate(names):
        if n in fix:
            params[n] = ParameterEstimate(n, float(p[i]), 0.0, (float(p[i]), float(p[i])), True)
            continue
        params[n] = ParameterEstimate(n, float(p[i]), float(se_all[i]), st.confidence(p[i], se_all[i], dof))
        if np.isfinite(lo[i]) and np.isclose(p[i], lo[i]) or np.isfinite(hi[i]) and np.isclose(p[i], hi[i]):
            at_bounds.append(n)
    fnames = [names[i] for i in free_idx]
    corr = st.correlation(cov_p) if cov_p.size else np.zeros((0, 0))
    warns = st.warnings_for(fnames, p[free_idx], se_free, corr, dt, method, at_bounds)
    if method == "output-error" and not converged:
        warns.append("the Gauss-Newton iteration did not converge within the iteration limit")
    ident = Identifiability(tuple(fnames), tuple(tuple(float(c) for c in row) for row in corr), float(cond),
                            tuple(warns))
    settings = {"epsilon": eps, "substeps": int(n_sub), "shooting": shooting if method == "output-error" else None,
                "fixed": fix, "bounds": {k: list(v) for k, v in bounds.items()},
                "geometry": geometry.to_dict() if geometry is not None and data.model == "wmr" else None}
    if shooting == "multiple" and method == "output-error":
        settings["shooting_interval"] = interval
        settings["multiple_shooting_iterations"] = it_ms
    info = {"source": data.source, "output": data.output, "experiments": [e.name for e in data.experiments],
            "samples": data.n_samples, "sample_time_median": dt, "warnings": list(data.warnings)}
    per, averaged = {}, {}
    if per_experiment and len(data.experiments) > 1:
        start = {n: float(v) for n, v in zip(names, p) if n not in fix}
        for e in data.experiments:
            per[e.name] = identify(data.subset([e.name]), method, geometry, fix, bounds, start, eps, "single",
                                   interval, n_sub, False, min(max_iter, PER_EXPERIMENT_MAX_ITER))
        for n in names:
            v = np.array([r.parameters[n].value for r in per.values()])
            averaged[n] = {"value": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
                           "std": float(v.std(ddof=1)) if v.size > 1 else 0.0}
    ee_out = {n: float(v) for n, v in zip(names, ee)} if method == "output-error" else None
    return IdentificationResult(data.model, method, params, fit, ident, per, averaged, None, info, settings, ee_out)


def _block_values(p, free_idx, blocks):
    out, k = [], 0
    for A in blocks:
        out.append(p[free_idx[k:k + A.shape[1]]])
        k += A.shape[1]
    return out
