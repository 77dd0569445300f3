"""Identification driver: ``identify(data, IdentifyOptions(...))`` and ``validate(result, data)``.

Order of work in :func:`identify` (see :class:`~.options.IdentifyOptions` for the settings):

1. ``Method.THESIS`` / ``Method.EQUATION_ERROR``: the regression (159)-(161) is the result
   (:mod:`.equation_error`); only the nuisance initial angle/pose is then fitted for the summary.
2. ``Method.OUTPUT_ERROR``: the start is the better (by output-error cost) of two Huber-robust
   equation-error estimates, on the raw and on the smoothed data (``a2 <= 0`` is replaced by
   ``1/(10 dt)``); then

   a. a fit with the sign smoothed over ``eps_start`` (0.05 rad/s) on the sample grid;
   b. the continuation: the fit with the final ``eps`` (1e-3 rad/s), warm-started, on the grid
      refined where a speed's sign switches (:mod:`.grid`) -- together they remove the bias a
      fixed-step RK4 makes at the Coulomb discontinuity;

   each stage by single shooting (Levenberg-Marquardt) or multiple shooting (``nlpsol``), and
   with Huber's loss by iteratively reweighted least squares.  For the WMR the channel weights
   ``1/sigma_c`` (x, y, theta) start from a robust noise estimate of the data and are
   re-estimated from the residuals.
3. covariance (Gauss-Newton, or Huber's sandwich), correlation, condition number, warnings
   (:mod:`.statistics`);
4. per-experiment fits (each experiment alone, started from the pooled estimate) and their
   average, the thesis's way of combining experiments (Tables 2-4, 8-9), with a warning where
   the average leaves the pooled 95 % interval.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from workbench.errors import InputError
from workbench.identification import statistics as st
from workbench.identification.data import Dataset
from workbench.identification.equation_error import fit_equation_error
from workbench.identification.fitting import (accurate_grids, channel_weights, cost, fit_huber, fit_lm, initial_q,
                                             make_problem, smoothed, solve, summaries)
from workbench.identification.options import (DEFAULT_HUBER_DELTA, MAX_EXPERIMENTS, MAX_JACOBIAN_BYTES,
                                              IdentifyOptions, Method, Model, Shooting)
from workbench.identification.output_error import substeps_for
from workbench.identification.results import Identifiability, IdentificationResult, ParameterEstimate
from workbench.identification.simulate import SPECS, nuisance_names
from workbench.identification.validation import predictions, validate  # noqa: F401 (public API)
from workbench.run_warnings import RunWarning, WarningCode

PER_EXPERIMENT_MAX_ITER = 30  # single-experiment fits are often unidentifiable; do not chase the valley


@dataclass(frozen=True)
class _Core:
    """What a method returns to :func:`identify` (internal)."""

    p: np.ndarray
    cov: np.ndarray          # free parameters
    free_idx: list
    dof: int
    cond: float
    fit: object              # FitSummary
    converged: bool
    settings: dict
    robust: dict | None
    start: dict | None       # the equation-error start of an output-error fit


def check_size(data: Dataset) -> None:
    """Refuse problems that cannot fit in memory, before any work (issue 11)."""
    E = len(data.experiments)
    if E > MAX_EXPERIMENTS:
        raise InputError("experiment", f"{E} experiment labels; at most {MAX_EXPERIMENTS} are supported (each "
                         f"brings its own nuisance parameters and fit); merge or split the file")
    spec = SPECS[data.model]
    nq = len(nuisance_names(data.model, data.output))
    rows = data.n_samples * len(data.output_names)
    need = 8.0 * rows * (spec.np + E * nq) * 2
    if need > MAX_JACOBIAN_BYTES:
        raise InputError("experiment" if E > 1 else "t",
                         f"{data.n_samples} samples in {E} experiment(s) need about {need / 2 ** 30:.1f} GiB for the "
                         f"Jacobian (limit {MAX_JACOBIAN_BYTES / 2 ** 30:.0f} GiB); use fewer experiments or "
                         f"samples")


def _options(options, overrides) -> IdentifyOptions:
    opts = options if options is not None else IdentifyOptions()
    if not isinstance(opts, IdentifyOptions):
        raise TypeError("options must be an IdentifyOptions")
    return replace(opts, **overrides) if overrides else opts


def identify(data: Dataset, options: IdentifyOptions | None = None, progress=None,
             **overrides) -> IdentificationResult:
    """Identify the servo (157) or WMR (156) parameters from validated data.

    Parameters
    ----------
    data : Dataset
        From :func:`~workbench.identification.data.load_data`.
    options : IdentifyOptions
        Method, loss, shooting, fixed/bounded/initial parameters, smoothing, geometry (WMR).
    progress : callable, optional
        ``progress(done, total, note)`` after the pooled fit and after each per-experiment fit
        (the CLI's progress bar).
    **overrides
        Fields of :class:`IdentifyOptions` replacing those of ``options`` (convenience:
        ``identify(data, method="thesis")``).
    """
    opts = _options(options, overrides)
    if data.model is Model.WMR and opts.geometry is None:
        raise InputError("geometry", "a WMR file needs --wheel-radius (or --wheel-radius-right/--wheel-radius-left) "
                         "and --axle-length, or --geometry FILE.toml")
    check_size(data)
    setup = opts.parameter_setup(SPECS[data.model].param_names)
    dt = float(np.median(np.concatenate([np.diff(e.t) for e in data.experiments])))
    check_interval(data, opts, dt)
    try:
        with np.errstate(all="ignore"):
            core = (_output_error(data, opts, setup) if opts.method == Method.OUTPUT_ERROR
                    else _equation_error(data, opts, setup))
    except np.linalg.LinAlgError as exc:
        raise InputError(data.source or "data", f"the fit failed numerically ({exc}); if some frames are "
                         f"mis-detected, try --loss huber") from None
    n_fits = 1 + (len(data.experiments) if opts.per_experiment and len(data.experiments) > 1 else 0)
    if progress is not None:
        progress(1, n_fits, "pooled fit")
    params, at_bounds = _estimates(core, setup)
    fnames = [setup.names[i] for i in core.free_idx]
    corr = st.correlation(core.cov) if core.cov.size else np.zeros((0, 0))
    warns, coded = _fit_warnings(core, fnames, corr, dt, opts, at_bounds)
    per, averaged = {}, {}
    if opts.per_experiment and len(data.experiments) > 1:
        per, averaged = _per_experiment(data, opts, setup, core.p, progress, n_fits)
        for w in _average_warnings(params, averaged):
            warns.append(w)
            coded.append(RunWarning(WarningCode.UNIDENTIFIABLE, w))
    ident = Identifiability(tuple(fnames), tuple(tuple(float(c) for c in row) for row in corr), float(core.cond),
                            tuple(warns))
    settings = {**opts.to_dict(), **core.settings,
                "fixed": setup.fix, "bounds": {k: list(v) for k, v in setup.bounds.items()},
                "initial": setup.initial,
                "geometry": opts.geometry.to_dict() if opts.geometry is not None and data.model is Model.WMR else None}
    info, quality = _data_summary(data, dt, core.robust)
    return IdentificationResult(data.model, opts.method, params, core.fit, ident, per, averaged, None, info,
                                settings, core.start, core.robust, tuple(quality + coded))


def _estimates(core: _Core, setup) -> tuple:
    """``({name: ParameterEstimate}, names of free parameters at a bound)``."""
    names, p = setup.names, core.p
    se_all = np.zeros(len(names))
    se_all[core.free_idx] = np.sqrt(np.abs(np.diag(core.cov)))
    params, at_bounds = {}, []
    for i, n in enumerate(names):
        if n in setup.fix:
            params[n] = ParameterEstimate(n, float(p[i]), 0.0, (float(p[i]), float(p[i])), True)
            continue
        params[n] = ParameterEstimate(n, float(p[i]), float(se_all[i]), st.confidence(p[i], se_all[i], core.dof))
        lo, hi = setup.lo[i], setup.hi[i]
        if np.isfinite(lo) and np.isclose(p[i], lo) or np.isfinite(hi) and np.isclose(p[i], hi):
            at_bounds.append(n)
    return params, at_bounds


def _fit_warnings(core: _Core, fnames, corr, dt: float, opts: IdentifyOptions, at_bounds) -> tuple:
    """The pooled fit's warnings: ``(texts, coded)`` -- identifiability (:func:`.statistics.warnings_for`),
    no convergence, outliers the Huber loss down-weighted."""
    se_free = np.sqrt(np.abs(np.diag(core.cov)))
    warns = st.warnings_for(fnames, core.p[core.free_idx], se_free, corr, dt, opts.method.value, at_bounds)
    coded = [RunWarning(WarningCode.UNIDENTIFIABLE, w) for w in warns]
    if not core.converged:
        warns.append("the output-error iteration did not converge within the iteration limit")
        coded.append(RunWarning(WarningCode.SOLVER_NOT_CONVERGED, warns[-1]))
    if core.robust and core.robust["outliers"]:
        warns.append(f"{len(core.robust['outliers'])} frame residual(s) beyond {core.robust['outlier_threshold_sigma']:g} "
                     f"robust standard deviations (likely mis-detections) were down-weighted by the Huber loss")
        coded.append(RunWarning(WarningCode.DATA_QUALITY, warns[-1]))
    return warns, coded


def _per_experiment(data: Dataset, opts: IdentifyOptions, setup, p, progress, n_fits: int) -> tuple:
    """Each experiment fitted alone, started from the pooled estimate ``p``, and the average of
    those fits (the thesis's Tables 2-4, 8-9): ``({name: IdentificationResult}, {parameter:
    {value, min, max, std}})``."""
    names = setup.names
    start = {n: float(v) for n, v in zip(names, p) if n not in setup.fix}
    sub = replace(opts, initial=start if opts.method == Method.OUTPUT_ERROR else {},
                  shooting=Shooting.SINGLE, interval=None, per_experiment=False, eps_start=opts.eps,
                  max_iter=min(opts.max_iter, PER_EXPERIMENT_MAX_ITER))
    per, averaged = {}, {}
    for j, e in enumerate(data.experiments):
        per[e.name] = identify(data.subset([e.name]), sub)
        if progress is not None:
            progress(2 + j, n_fits, f"experiment {e.name}")
    for n in names:
        v = np.array([r.estimates[n].value for r in per.values()])
        averaged[n] = {"value": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
                       "std": float(v.std(ddof=1)) if v.size > 1 else 0.0}
    return per, averaged


def _average_warnings(params: dict, averaged: dict) -> list:
    """A warning for each free parameter whose per-experiment average leaves the pooled 95 % interval."""
    out = []
    for n, est in params.items():
        half = (est.ci95[1] - est.ci95[0]) / 2
        if not est.fixed and np.isfinite(half) and abs(averaged[n]["value"] - est.value) > half:
            out.append(f"{n}: the per-experiment average {averaged[n]['value']:.6g} (the thesis's way) differs "
                       f"from the pooled fit {est.value:.6g} by more than its 95 % interval (+/-{half:.3g}); "
                       f"the experiments disagree or are individually unidentifiable: use the pooled estimate")
    return out


def _data_summary(data: Dataset, dt: float, robust: dict | None) -> tuple:
    """The result's ``data`` document and its data-quality warnings (the file's, dropped frames,
    the frames the Huber loss down-weighted)."""
    gaps = data_gaps(data, dt)
    info = {"source": data.source, "output": data.output, "experiments": [e.name for e in data.experiments],
            "samples": data.n_samples, "sample_time_median": dt, "warnings": list(data.warnings),
            "gaps": gaps}
    quality = [RunWarning(WarningCode.DATA_QUALITY, w) for w in data.warnings]
    quality += [RunWarning(WarningCode.DATA_QUALITY, f"dropped frames in {name}: {g['missing_frames']} in {g['count']} "
                                                     f"gap(s), longest {g['longest']:.4g} s")
                for name, g in gaps.items()]
    if robust and robust.get("downweighted_frames"):
        quality.append(RunWarning(WarningCode.DATA_QUALITY, f"Huber loss down-weighted {robust['downweighted_frames']} "
                                                            f"of {robust['frames']} frames"))
    return info, quality


def check_interval(data: Dataset, opts: IdentifyOptions, dt: float) -> None:
    """A multiple-shooting node spacing the user gave (``--interval``) must lie between the
    median sample period and the longest experiment's length (issue 25)."""
    if opts.shooting != Shooting.MULTIPLE or opts.interval is None:
        return
    longest = max(float(e.t[-1] - e.t[0]) for e in data.experiments)
    if not dt <= opts.interval <= longest:
        raise InputError("interval", f"{opts.interval:g} s: the multiple-shooting node spacing must lie between the "
                         f"sample period ({dt:.4g} s) and the longest experiment's length ({longest:.4g} s)")


def data_gaps(data: Dataset, dt: float) -> dict:
    """Dropped frames: intervals longer than 1.5 median sample times, per experiment."""
    out = {}
    for e in data.experiments:
        d = np.diff(e.t)
        big = np.flatnonzero(d > 1.5 * dt)
        if big.size:
            out[e.name] = {"count": int(big.size), "missing_frames": int(np.sum(np.round(d[big] / dt) - 1)),
                           "longest": float(d[big].max())}
    return out


def _equation_error(data, opts, setup) -> _Core:
    names, fix = setup.names, setup.fix
    delta = opts.loss.delta if opts.loss.robust else None
    p, cov, free_idx, blocks = fit_equation_error(data, opts.geometry, fix, setup.lo, setup.hi, names,
                                                  literal=opts.method == Method.THESIS, delta=delta)
    n_sub = opts.substeps or substeps_for([e.dt for e in data.experiments], p, data.model, opts.eps_start)
    w = channel_weights(data)
    prob = make_problem(data, opts.geometry, opts.eps, n_sub, np.zeros(len(names), bool), setup.lo, setup.hi, w)
    prob = make_problem(data, opts.geometry, opts.eps, n_sub, np.zeros(len(names), bool), setup.lo, setup.hi, w,
                        accurate_grids(prob, p))
    Q = initial_q(data)
    if prob.nq:
        Q = fit_lm(prob, p, Q, opts.max_iter).Q
    fit = summaries(prob, p, Q, data)
    cond = max(st.reduced_condition(A, np.zeros((A.shape[0], 0)), vals)
               for A, vals in zip(blocks, _block_values(p, free_idx, blocks)))
    dof = max(sum(A.shape[0] for A in blocks) - len(free_idx), 1)
    settings = {"shooting": None, "substeps": int(n_sub)}
    return _Core(p, cov, list(free_idx), dof, cond, fit, True, settings, None, None)


def _start(data, opts, setup, w) -> np.ndarray:
    """Best of the Huber-robust equation-error estimates on raw and smoothed data."""
    names, fix = setup.names, setup.fix
    dt = float(np.median(np.concatenate([np.diff(e.t) for e in data.experiments])))
    args = (opts.geometry, fix, setup.lo, setup.hi, names)
    starts = [fit_equation_error(data, *args, delta=DEFAULT_HUBER_DELTA)[0]]
    if len(setup.initial) < len(names) - len(fix):
        starts.append(fit_equation_error(smoothed(data), *args, delta=DEFAULT_HUBER_DELTA)[0])
    cands = []
    for s in starts:
        c = np.array([setup.initial.get(n, fix.get(n, s[i])) for i, n in enumerate(names)], float)
        for i, n in enumerate(names):
            if n.startswith("a2") and n not in fix and n not in setup.initial and not c[i] > 0:
                c[i] = 1.0 / (10 * dt)
        c = np.where(np.isfinite(c), c, 1.0)
        cands.append(np.clip(c, setup.lo, setup.hi))
    if len(cands) == 1:
        return cands[0], starts[0]
    trial = make_problem(data, opts.geometry, opts.eps_start, opts.substeps or 4, setup.free, setup.lo, setup.hi, w)
    costs = [cost(trial, c, initial_q(data)) for c in cands]
    return cands[int(np.argmin(costs))], starts[0]


def _stage(prob, p, Q, opts, setup, refit_weights: bool, final: bool = True):
    """One continuation stage: a solve (or Huber IRLS) at the problem's eps."""
    if opts.loss.robust:
        fit, info = fit_huber(prob, p, Q, opts.max_iter, opts.shooting, opts.node_interval, opts.loss.delta,
                              setup.names, max_outer=12 if final else 3)
        return fit, info
    fit = solve(prob, p, Q, opts.max_iter, opts.shooting, opts.node_interval)
    if refit_weights:
        res = np.hstack(prob.raw_residuals(fit.p, fit.Q))
        prob.weights = 1.0 / np.maximum(np.sqrt(np.mean(res ** 2, axis=1)), 1e-12)
        again = fit_lm(prob, fit.p, fit.Q, opts.max_iter)
        fit = replace(again, iterations=fit.iterations + again.iterations)
    return fit, None


def _output_error(data, opts, setup) -> _Core:
    names, free = setup.names, setup.free
    w = channel_weights(data)
    p0, ee = _start(data, opts, setup, w)
    Q0 = initial_q(data)
    n_sub = opts.substeps or substeps_for([e.dt for e in data.experiments], p0, data.model, opts.eps_start)
    its, stages = 0, []
    if opts.eps_start > opts.eps:
        prob1 = make_problem(data, opts.geometry, opts.eps_start, n_sub, free, setup.lo, setup.hi, w)
        fit, _ = _stage(prob1, p0, Q0, opts, setup, data.model is Model.WMR, final=False)
        p0, Q0, w, its = fit.p, fit.Q, prob1.weights, fit.iterations
        stages.append(opts.eps_start)
    base = make_problem(data, opts.geometry, opts.eps, n_sub, free, setup.lo, setup.hi, w)
    prob = make_problem(data, opts.geometry, opts.eps, n_sub, free, setup.lo, setup.hi, w, accurate_grids(base, p0))
    fit, info = _stage(prob, p0, Q0, opts, setup, data.model is Model.WMR and not stages)
    stages.append(opts.eps)
    k = int(free.sum())
    if info is not None:
        cov, dof = st.huber_covariance(fit.J, fit.r, opts.loss.delta)
    else:
        cov, dof = st.covariance(fit.J, fit.r)
    cov_p = cov[:k, :k]
    free_idx = list(np.flatnonzero(free))
    cond = st.reduced_condition(fit.J[:, :k], fit.J[:, k:], fit.p[free_idx])
    summary = summaries(prob, fit.p, fit.Q, data, its + fit.iterations, fit.converged)
    settings = {"substeps": int(n_sub), "epsilon_continuation": stages,
                "refined_intervals": int(sum(g.m - g.samples.size for g in prob.grids))}
    if opts.shooting == Shooting.MULTIPLE:
        settings["shooting_interval"] = opts.node_interval
    start = {n: float(v) for n, v in zip(names, ee)}
    return _Core(fit.p, cov_p, free_idx, dof, cond, summary, fit.converged, settings,
                 info.to_dict() if info is not None else None, start)


def _block_values(p, free_idx, blocks):
    out, k = [], 0
    for A in blocks:
        out.append(p[free_idx[k:k + A.shape[1]]])
        k += A.shape[1]
    return out
