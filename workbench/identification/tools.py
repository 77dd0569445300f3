"""Identification tools after the habits of MATLAB's System Identification Toolbox.

For a fit of the servo (157) ``ω̇ = a1 U − a2 ω − a3 sgn ω`` or the WMR (156) (an
:class:`~.results.IdentificationResult` from :func:`~.api.identify`):

* :func:`compare` -- measured against simulated outputs per experiment and the toolbox's fit %,
  ``100 (1 − ‖y − ŷ‖ / ‖y − mean y‖)`` (:func:`fit_percent`), as a :class:`Comparison`;
* :func:`resid` -- the residual ``e = y − ŷ``'s autocorrelation and its cross-correlation with
  the inputs, with the 99 % bounds ``±2.58/√N`` of white residuals, as a :class:`ResidualAnalysis`;
* :func:`predict` -- the simulated output (an array) for given input samples and times;
* :func:`transfer_function` -- the linear part of (157) as a :class:`control.TransferFunction`
  (``IdentificationResult.to_tf()``).

Simulation is output error's (``ŷ`` from rest, inputs zero-order held, the fit's smoothing ``eps``
and substeps: :mod:`.simulate`); only the initial angle/pose (the nuisance ``q`` of
:mod:`.simulate`) is per experiment.  On the data the model was fitted to, :func:`compare` and
:func:`resid` use the fitted initial angle/pose; on other data they estimate it (the toolbox's
``InitialCondition = 'estimate'``), holding the model parameters fixed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.errors import InputError
from workbench.identification import statistics as st
from workbench.identification.data import Dataset, Experiment, Geometry, load_data
from workbench.identification.options import Method, Model
from workbench.identification.results import LISTED, IdentificationResult, fit_percent_of
from workbench.identification.simulate import SPECS, nuisance_names
from workbench.identification.validation import simulated
from workbench.results import format_number, html_table, text_summary

#: two-sided 99 % quantile of the standard normal: the bound ``±Z99/√N`` of :func:`resid`
Z99 = 2.5758293035489004
#: default number of lags of :func:`resid` (the toolbox's 25)
MAX_LAG = 25


# ----------------------------------------------------------------------------- the numbers
def fit_percent(y, yhat) -> np.ndarray | float:
    """The toolbox's NRMSE fit, ``100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)`` per channel.

    100 % is a perfect fit, 0 % no better than the mean; it is unbounded below.  ``y`` and
    ``yhat`` of shape (N,) give a float, of shape (ny, N) one value per row.  The ratio is
    :func:`~.statistics.nrmse`'s."""
    y, yhat = np.asarray(y, float), np.asarray(yhat, float)
    if y.shape != yhat.shape:
        raise ValueError(f"y {y.shape} and yhat {yhat.shape} differ in shape")
    if y.ndim == 1:
        return fit_percent_of(st.nrmse(y, yhat))
    return np.array([fit_percent_of(st.nrmse(a, b)) for a, b in zip(y, yhat)])


def autocorrelation(x, max_lag: int) -> np.ndarray:
    """Normalised sample autocorrelation of ``x`` (mean removed) at lags ``0..max_lag``:
    ``r(k) = Σ_t x(t) x(t+k) / Σ_t x(t)²`` (``r(0) = 1``; all zero for a constant ``x``)."""
    x = np.asarray(x, float) - np.mean(x)
    d = float(x @ x)
    return np.array([float(x[: x.size - k] @ x[k:]) / d if d > 0 else 0.0 for k in range(max_lag + 1)])


def cross_correlation(e, u, max_lag: int) -> np.ndarray:
    """Normalised sample cross-correlation at lags ``−max_lag..max_lag`` (means removed):
    ``r(k) = Σ_t e(t) u(t − k) / √(Σ e² Σ u²)``, so a positive lag pairs the residual with an
    earlier input (the toolbox's convention).  All zero when either is constant."""
    e = np.asarray(e, float) - np.mean(e)
    u = np.asarray(u, float) - np.mean(u)
    d = float(np.sqrt((e @ e) * (u @ u)))
    n = e.size
    out = []
    for k in range(-max_lag, max_lag + 1):
        if d == 0:
            out.append(0.0)
        elif k >= 0:
            out.append(float(e[k:] @ u[: n - k]) / d)
        else:
            out.append(float(e[: n + k] @ u[-k:]) / d)
    return np.array(out)


# ----------------------------------------------------------------------------- inputs
def _dataset(fit: IdentificationResult, data, key: str = "data") -> Dataset:
    if isinstance(data, Dataset):
        ds = data
    elif isinstance(data, (str, Path)):
        ds = load_data(data)
    else:
        raise InputError(key, f"expected a Dataset (load_data) or a CSV path, got {type(data).__name__}")
    if ds.model != fit.model:
        raise InputError(key, f"{ds.source or 'the data'} holds {ds.model.value} data but the fit is of a "
                              f"{fit.model.value}")
    return ds


def _geometry(fit: IdentificationResult, geometry: Geometry | None) -> Geometry | None:
    if fit.model is not Model.WMR:
        return None
    if geometry is not None:
        return geometry
    g = (fit.settings or {}).get("geometry")
    if not g:
        raise InputError("geometry", "the fit holds no WMR geometry; pass geometry=")
    return Geometry(float(g["R_R"]), float(g["R_L"]), float(g["L"]))


def _is_fitted_data(fit: IdentificationResult, data: Dataset) -> bool:
    """``data`` is what ``fit`` was fitted to: same file, output and experiments (names, sizes)."""
    d = fit.data or {}
    per = fit.fit.per_experiment
    return (data.source == d.get("source") and data.output == d.get("output")
            and all(e.name in per and per[e.name].n == e.n for e in data.experiments))


def _simulate(fit, data, geometry, estimate_initial):
    ds = _dataset(fit, data)
    geom = _geometry(fit, geometry)
    fitted = _is_fitted_data(fit, ds)
    estimate = (not fitted) if estimate_initial is None else bool(estimate_initial)
    if not estimate and not fitted:
        raise InputError("estimate_initial", f"False needs the data the model was fitted to; "
                                             f"{ds.source or 'these data'} are not (estimate the initial angle/pose)")
    with np.errstate(all="ignore"):
        sims = simulated(fit, ds, geom, fit_nuisance=estimate)
    return ds, sims, estimate


@dataclass(frozen=True)
class ExperimentChannels:
    """What each experiment's entry of :func:`compare` and :func:`residual_analysis` starts with:
    the experiment's name and the names of its output and input channels."""

    name: str
    output_names: tuple
    input_names: tuple


# ----------------------------------------------------------------------------- compare
@dataclass(frozen=True)
class ExperimentComparison(ExperimentChannels):
    """One experiment of :func:`compare`: times ``t`` (N,), inputs ``u`` (nu, N), ``measured`` and
    ``simulated`` outputs (ny, N), the fit % per output and the initial angle/pose used."""

    fit_percent: dict
    initial: dict
    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    measured: np.ndarray = field(repr=False)
    simulated: np.ndarray = field(repr=False)

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def residuals(self) -> np.ndarray:
        """``measured − simulated`` (ny, N)."""
        return self.measured - self.simulated

    def __repr__(self) -> str:
        fits = ", ".join(f"{k} {format_number(v, '.2f')} %" for k, v in self.fit_percent.items())
        return f"ExperimentComparison {self.name}: {self.n} samples, fit {fits}"


class _PerExperiment:
    """A result with one entry per experiment in ``experiments``: iterable, sized, and indexed by
    the experiment's name."""

    experiments: tuple

    def __getitem__(self, name: str):
        for e in self.experiments:
            if e.name == name:
                return e
        raise KeyError(name)

    def __len__(self) -> int:
        return len(self.experiments)

    def __iter__(self):
        return iter(self.experiments)


@dataclass(frozen=True)
class Comparison(_PerExperiment):
    """Result of :func:`compare`: one :class:`ExperimentComparison` per experiment (also by name:
    ``comparison["IC1"]``); ``initial_estimated`` says whether the initial angle/pose of each
    experiment was estimated (other data) or the fitted one (the fitted data)."""

    model: Model
    method: Method
    source: str
    output_names: tuple
    experiments: tuple
    initial_estimated: bool

    @property
    def fit_percent(self) -> dict:
        """``{experiment: {output: fit %}}``."""
        return {e.name: dict(e.fit_percent) for e in self.experiments}

    def to_frame(self):
        """The fit % as a :class:`pandas.DataFrame`: one row per experiment, one column per output."""
        import pandas as pd

        return pd.DataFrame([{"experiment": e.name, "samples": e.n, **e.fit_percent} for e in self.experiments]
                            ).set_index("experiment")

    def to_dict(self) -> dict:
        """JSON-ready: source, whether the initial angle/pose was estimated, fit % per experiment."""
        return {"source": self.source, "initial_estimated": self.initial_estimated,
                "definition": "fit % = 100 (1 - |y - yhat| / |y - mean(y)|) per output",
                "fit_percent": {e.name: {k: (float(v) if np.isfinite(v) else None) for k, v in e.fit_percent.items()}
                                for e in self.experiments}}

    def _lines(self) -> list:
        lines = [repr(e).removeprefix("ExperimentComparison ") for e in self.experiments[:LISTED]]
        if len(self.experiments) > LISTED:
            lines.append(f"... and {len(self.experiments) - LISTED} more experiment(s)")
        return lines

    def __repr__(self) -> str:
        how = "estimated" if self.initial_estimated else "fitted"
        return text_summary(f"Comparison {self.model.value} ({self.method.value}) on {self.source or 'data'}: "
                            f"{len(self.experiments)} experiment(s), initial angle/pose {how}; fit % = "
                            f"100 (1 − ‖y − ŷ‖/‖y − ȳ‖)", self._lines())

    def _repr_html_(self) -> str:
        rows = [[e.name, e.n] + [format_number(e.fit_percent[k], ".2f") for k in self.output_names]
                for e in self.experiments]
        return html_table(rows, header=["experiment", "samples"] + [f"fit % {k}" for k in self.output_names],
                          caption=f"compare on {self.source or 'data'} (initial angle/pose "
                                  f"{'estimated' if self.initial_estimated else 'fitted'})")


def compare(fit: IdentificationResult, data, *, geometry: Geometry | None = None,
            estimate_initial: bool | None = None) -> Comparison:
    """Measured against simulated outputs of ``fit`` on ``data`` (the toolbox's ``compare``).

    Parameters
    ----------
    fit : IdentificationResult
    data : Dataset or path
        The data the model was fitted to, or other (held-out) data; a path is read by
        :func:`~.data.load_data`.
    geometry : Geometry, optional
        WMR only; by default the fit's.
    estimate_initial : bool, optional
        Estimate each experiment's initial angle/pose (model parameters fixed).  Default: False
        on the fitted data (its fitted values are used), True on other data.

    Returns
    -------
    Comparison
        Per experiment: ``t``, ``u``, ``measured``, ``simulated`` and the fit %
        (:func:`fit_percent`).  Plot it with :func:`workbench.plots.identification.plot_compare`.
    """
    ds, sims, estimated = _simulate(fit, data, geometry, estimate_initial)
    exps = []
    for e in ds.experiments:
        Y, q = sims[e.name]
        fits = dict(zip(ds.output_names, np.atleast_1d(fit_percent(e.y, Y)).tolist()))
        exps.append(ExperimentComparison(e.name, tuple(ds.output_names), tuple(ds.input_names), fits, q,
                                         e.t, e.u, e.y, np.asarray(Y)))
    return Comparison(fit.model, fit.method, ds.source, tuple(ds.output_names), tuple(exps), estimated)


# ----------------------------------------------------------------------------- resid
@dataclass(frozen=True)
class ExperimentResiduals(ExperimentChannels):
    """Residual tests of one experiment: ``autocorrelation`` (ny, L+1) at ``lags`` 0..L,
    ``cross_correlation`` (ny, nu, 2L+1) with each input at ``cross_lags`` −L..L, and, from the
    ``n`` samples, the 99 % ``bound`` ``±Z99/√n`` of white residuals."""

    lags: np.ndarray = field(repr=False)
    autocorrelation: np.ndarray = field(repr=False)
    cross_lags: np.ndarray = field(repr=False)
    cross_correlation: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    n: int
    bound: float

    @property
    def outside_autocorrelation(self) -> dict:
        """Per output: how many lags 1..L (lag 0 is 1 by definition) lie outside the bound."""
        return {k: int(np.sum(np.abs(r[1:]) > self.bound)) for k, r in zip(self.output_names, self.autocorrelation)}

    @property
    def outside_cross_correlation(self) -> dict:
        """Per (output, input): how many lags −L..L lie outside the bound."""
        return {(k, i): int(np.sum(np.abs(self.cross_correlation[a, b]) > self.bound))
                for a, k in enumerate(self.output_names) for b, i in enumerate(self.input_names)}

    @property
    def fraction_inside(self) -> float:
        """Share of the autocorrelation lags 1..L of every output inside the bound (about 0.99 for
        white residuals)."""
        r = np.abs(self.autocorrelation[:, 1:])
        return float(np.mean(r <= self.bound)) if r.size else 1.0

    def __repr__(self) -> str:
        L = int(self.lags[-1]) if self.lags.size else 0
        auto = ", ".join(f"{k} {v}" for k, v in self.outside_autocorrelation.items())
        cross = ", ".join(f"{k}-{i} {v}" for (k, i), v in self.outside_cross_correlation.items())
        return (f"ExperimentResiduals {self.name}: {self.n} samples, 99 % bound ±{self.bound:.3g}; outside: "
                f"autocorrelation {auto} of {L} lags, cross-correlation {cross} of {2 * L + 1} lags")


def residual_analysis(residuals, inputs, max_lag: int = MAX_LAG, *, name: str = "", output_names=None,
                      input_names=None) -> ExperimentResiduals:
    """The tests of :func:`resid` on given signals: ``residuals`` (ny, N) or (N,), ``inputs``
    (nu, N) or (N,).  ``max_lag`` is capped at N − 1."""
    e = np.atleast_2d(np.asarray(residuals, float))
    u = np.atleast_2d(np.asarray(inputs, float))
    if e.shape[1] != u.shape[1]:
        raise ValueError(f"residuals ({e.shape[1]} samples) and inputs ({u.shape[1]}) differ in length")
    n = e.shape[1]
    L = _check_lag(max_lag, n)
    out_names = tuple(output_names or [f"y{i + 1}" for i in range(e.shape[0])])
    in_names = tuple(input_names or [f"u{i + 1}" for i in range(u.shape[0])])
    auto = np.array([autocorrelation(r, L) for r in e])
    cross = np.array([[cross_correlation(r, v, L) for v in u] for r in e])
    return ExperimentResiduals(name, out_names, in_names, np.arange(L + 1), auto, np.arange(-L, L + 1), cross, e,
                               n, Z99 / np.sqrt(n))


def _check_lag(max_lag, n: int) -> int:
    if isinstance(max_lag, bool) or not isinstance(max_lag, (int, np.integer)) or max_lag < 1:
        raise InputError("max_lag", f"must be a whole number of lags, at least 1; got {max_lag!r}")
    return int(min(max_lag, n - 1))


@dataclass(frozen=True)
class ResidualAnalysis(_PerExperiment):
    """Result of :func:`resid`: one :class:`ExperimentResiduals` per experiment (by name too)."""

    model: Model
    method: Method
    source: str
    max_lag: int
    experiments: tuple
    initial_estimated: bool

    def __repr__(self) -> str:
        lines = [repr(e).removeprefix("ExperimentResiduals ") for e in self.experiments[:LISTED]]
        if len(self.experiments) > LISTED:
            lines.append(f"... and {len(self.experiments) - LISTED} more experiment(s)")
        return text_summary(f"ResidualAnalysis {self.model.value} ({self.method.value}) on {self.source or 'data'}: "
                            f"{len(self.experiments)} experiment(s), lags up to {self.max_lag}, 99 % bounds "
                            f"±2.58/√N of white residuals", lines)

    def _repr_html_(self) -> str:
        rows = []
        for e in self.experiments:
            L = int(e.lags[-1]) if e.lags.size else 0
            cross = e.outside_cross_correlation.items()
            rows.append([e.name, e.n, f"±{e.bound:.3g}",
                         ", ".join(f"{k}: {v} of {L}" for k, v in e.outside_autocorrelation.items()),
                         ", ".join(f"{k}-{i}: {v} of {2 * L + 1}" for (k, i), v in cross)])
        return html_table(rows, header=["experiment", "samples", "99 % bound", "autocorrelation outside",
                                        "cross-correlation outside"],
                          caption=f"resid on {self.source or 'data'}")


def resid(fit: IdentificationResult, data, *, max_lag: int = MAX_LAG, geometry: Geometry | None = None,
          estimate_initial: bool | None = None) -> ResidualAnalysis:
    """Residual analysis of ``fit`` on ``data`` (the toolbox's ``resid``).

    The residual ``e = y − ŷ`` of each experiment and output (``ŷ`` as in :func:`compare`); its
    autocorrelation (:func:`autocorrelation`) at lags 0..``max_lag`` and its cross-correlation
    with each input (:func:`cross_correlation`) at lags −``max_lag``..``max_lag``.  The bound
    ``±2.58/√N`` (99 %, N the experiment's samples) is that of white residuals independent of the
    input: a model that explains the data leaves about 99 % of the lags inside it.  Standard errors
    of :func:`~.api.identify` assume white residuals (:mod:`.statistics`)."""
    ds, sims, estimated = _simulate(fit, data, geometry, estimate_initial)
    _check_lag(max_lag, max(e.n for e in ds.experiments))
    exps = tuple(residual_analysis(e.y - np.asarray(sims[e.name][0]), e.u, max_lag, name=e.name,
                                   output_names=ds.output_names, input_names=ds.input_names)
                 for e in ds.experiments)
    return ResidualAnalysis(fit.model, fit.method, ds.source, int(max_lag), exps, estimated)


# ----------------------------------------------------------------------------- predict
def predict(fit: IdentificationResult, inputs, t, *, initial: dict | None = None,
            geometry: Geometry | None = None, output: str | None = None) -> np.ndarray:
    """The fitted model's simulated output for input samples ``inputs`` at times ``t``.

    Parameters
    ----------
    inputs : array (nu, N) or (N,) for the servo
        Input samples in V (servo ``U``; WMR ``U_R``, ``U_L``), zero-order held: ``inputs[:, k]``
        acts on ``[t[k], t[k+1])``.
    t : array (N,)
        Strictly increasing times (s), at least 2.
    initial : dict, optional
        The initial angle/pose: ``{"angle0": ...}`` for a servo's angle, ``{"x0", "y0", "theta0"}``
        for the WMR; missing entries are 0.  The motors start from rest.
    output : str, optional
        Servo only: ``"angle"`` or ``"omega"``; by default the fitted output.

    Returns
    -------
    ndarray (ny, N)
        Servo: the angle (rad) or ω (rad/s); WMR: x, y (m), theta (rad).  The model is (157)
        (and (154) for the WMR) with the fit's parameters, smoothing ``eps`` and substeps.
    """
    spec = SPECS[fit.model]
    t = np.asarray(t, float).reshape(-1)
    u = np.asarray(inputs, float)
    u = u.reshape(1, -1) if u.ndim == 1 else u
    if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError("t", f"needs at least 2 finite, strictly increasing times; got {t.size} value(s)")
    if u.ndim != 2 or u.shape != (spec.nu, t.size):
        raise InputError("inputs", f"shape {np.shape(inputs)}: a {fit.model.value} needs {spec.nu} input row(s) "
                                   f"({', '.join(spec.input_names)}) of {t.size} samples, one per time")
    if not np.all(np.isfinite(u)):
        raise InputError("inputs", "holds a value that is not a finite number")
    out = output or (fit.data or {}).get("output") or ("pose" if fit.model is Model.WMR else "angle")
    if fit.model is Model.WMR:
        out = "pose"
    elif out not in ("angle", "omega"):
        raise InputError("output", f"{out!r}: a servo's output is angle or omega")
    qn = nuisance_names(fit.model, out)
    initial = dict(initial or {})
    unknown = sorted(set(initial) - set(qn))
    if unknown:
        raise InputError("initial", f"unknown entry {unknown[0]!r}; expected {', '.join(qn) or 'none (omega)'}")
    names = ("x", "y", "theta") if fit.model is Model.WMR else (out,)
    exp = Experiment("predict", t, u, np.zeros((len(names), t.size)))
    ds = Dataset(fit.model, out, tuple(spec.input_names), names, (exp,), (), "predict")
    q = {k: float(initial.get(k, 0.0)) for k in qn}
    with np.errstate(all="ignore"):
        return np.asarray(simulated(fit, ds, _geometry(fit, geometry), initial={"predict": q})["predict"][0])


# ----------------------------------------------------------------------------- transfer function
def servo_transfer_function(a1: float, a2: float, output: str = "omega", *, input_name: str = "U",
                            output_name: str | None = None, name: str | None = None):
    """The linear part of (157), ``ω̇ = a1 U − a2 ω``, as a SISO :class:`control.TransferFunction`:
    ``a1/(s + a2)`` to ω (``output="omega"``) or ``a1/(s (s + a2))`` to the angle."""
    import control

    if output not in ("omega", "angle"):
        raise InputError("output", f"{output!r}: the transfer function's output is omega or angle")
    den = [1.0, float(a2)] if output == "omega" else [1.0, float(a2), 0.0]
    kw = {"inputs": input_name, "outputs": output_name or output}
    if name:
        kw["name"] = name
    return control.tf([float(a1)], den, **kw)


def transfer_function(fit: IdentificationResult, output: str = "omega"):
    """``fit.to_tf(output)``: the servo's :func:`servo_transfer_function`, or for the WMR the
    2 × 2 diagonal system from (U_R, U_L) to (ω_R, ω_L) (or the wheel angles), one (157) per wheel."""
    import control

    v = fit.values()
    if fit.model is Model.SERVO:
        return servo_transfer_function(v["a1"], v["a2"], output, name=Model.SERVO.value)
    if output not in ("omega", "angle"):
        raise InputError("output", f"{output!r}: the transfer function's output is omega or angle")
    wheels = ("R", "L")
    tail = [0.0] if output == "angle" else []
    num = [[[v[f"a1_{w}"]] if i == j else [0.0] for j in range(2)] for i, w in enumerate(wheels)]
    den = [[[1.0, v[f"a2_{w}"], *tail] if i == j else [1.0] for j in range(2)] for i, w in enumerate(wheels)]
    return control.tf(num, den, inputs=["U_R", "U_L"], outputs=[f"{output}_{w}" for w in wheels],
                      name=Model.WMR.value)


__all__ = ["Comparison", "ExperimentComparison", "ExperimentResiduals", "ResidualAnalysis", "autocorrelation",
           "compare", "cross_correlation", "fit_percent", "predict", "resid", "residual_analysis",
           "servo_transfer_function", "transfer_function", "MAX_LAG", "Z99"]
