"""Result objects of an identification: frozen dataclasses with ``to_dict()``.

``IdentificationResult.to_dict()`` is the JSON document of ``workbench identify --json``::

    {"model", "method",
     "parameters": {name: {"value", "std_error", "ci95": [lo, hi]}},
     "fit": {"nrmse", "residual_rms", "per_experiment": {exp: {...}}, ...},
     "identifiability": {"names", "correlation", "condition_number", "warnings"},
     "per_experiment_fits": {exp: {"parameters", "fit", "identifiability"}},
     "averaged": {name: {"value", "min", "max", "std"}},
     "equation_error": {name: value} (output error only: its robust equation-error start),
     "robust": {...} (Huber loss only: scale, down-weighted frames, outliers),
     "validation": {...} or null, "data": {...}, "settings": {...},
     "warnings": [{"code", "message"}]}

``warnings`` are the :class:`~workbench.run_warnings.RunWarning` s of the fit: ``unidentifiable``
(the identifiability warnings, also kept as strings in ``identifiability.warnings``),
``solver_not_converged`` and ``data_quality`` (rows dropped, dropped frames, Huber down-weighting).

In Python, ``result.estimates`` maps each name to its :class:`ParameterEstimate` and
``result.parameters`` is the same as a :class:`pandas.DataFrame` with the units
(:data:`PARAMETER_UNITS`); ``result.to_tf()`` is the linear part of (157) as a
:class:`control.TransferFunction`.  Every object here has a short ``repr()`` and an HTML table
for notebooks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from html import escape as html_escape

import numpy as np

from workbench.identification.options import Method, Model
from workbench.results import format_number, html_table, text_summary
from workbench.run_warnings import warnings_document

#: units of the parameters of (157) (per wheel for the WMR's (156): ``a1_R`` is an ``a1``), from
#: ω̇ in rad/s² and U in V (SI, angles in radians; the thesis states none)
PARAMETER_UNITS = {"a1": "rad/(V·s²)", "a2": "1/s", "a3": "rad/s²"}

#: per-experiment entries a ``repr()`` lists before "... and N more"
LISTED = 6


def parameter_unit(name: str) -> str:
    """The unit of an identified parameter (``a1``, ``a2_R``, ...): :data:`PARAMETER_UNITS`."""
    return PARAMETER_UNITS.get(name.split("_")[0], "")


def fit_percent_of(nrmse: float) -> float:
    """The toolbox's fit % from the NRMSE ``‖y − ŷ‖/‖y − mean y‖`` of :func:`~.statistics.nrmse`:
    ``100 (1 − NRMSE)`` (100 % a perfect fit, 0 % no better than the mean)."""
    return 100.0 * (1.0 - float(nrmse)) if nrmse is not None else float("nan")


def _f(x):
    """A JSON-safe float (NaN/inf become None)."""
    x = float(x)
    return x if np.isfinite(x) else None


def _clean(obj):
    """Recursively replace non-finite floats by None (strict JSON) and numpy scalars by floats."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return _f(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


@dataclass(frozen=True)
class ParameterEstimate:
    """One parameter: estimate, standard error and 95 % confidence interval (fixed: se 0)."""

    name: str
    value: float
    std_error: float
    ci95: tuple
    fixed: bool = False

    @property
    def unit(self) -> str:
        return parameter_unit(self.name)

    def to_dict(self) -> dict:
        return {"value": _f(self.value), "std_error": _f(self.std_error), "ci95": [_f(c) for c in self.ci95]}

    def __repr__(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        if self.fixed:
            return f"ParameterEstimate {self.name} = {format_number(self.value, '.6g')}{unit} (fixed)"
        return (f"ParameterEstimate {self.name} = {format_number(self.value, '.6g')} ± "
                f"{format_number(self.std_error, '.3g')}{unit} (95 % CI {format_number(self.ci95[0], '.6g')} to "
                f"{format_number(self.ci95[1], '.6g')})")


@dataclass(frozen=True)
class Identifiability:
    """Correlation matrix and condition number of the free parameters, and the warnings."""

    names: tuple
    correlation: tuple
    condition_number: float
    warnings: tuple

    def to_dict(self) -> dict:
        return {"names": list(self.names), "correlation": [[_f(c) for c in row] for row in self.correlation],
                "condition_number": _f(self.condition_number), "warnings": list(self.warnings)}

    def max_correlation(self) -> tuple:
        """The most correlated pair ``(a, b, r)``, or None with fewer than two free parameters."""
        c = np.asarray(self.correlation, float)
        if c.shape[0] < 2:
            return None
        off = np.abs(c) - 2 * np.eye(len(c))
        i, j = np.unravel_index(int(np.argmax(off)), c.shape)
        return self.names[i], self.names[j], float(c[i, j])

    def __repr__(self) -> str:
        top = self.max_correlation()
        pair = f", largest correlation {top[0]}-{top[1]} {top[2]:+.4f}" if top else ""
        lines = [w[:160] + ("..." if len(w) > 160 else "") for w in self.warnings[:3]]
        if len(self.warnings) > 3:
            lines.append(f"... and {len(self.warnings) - 3} more warning(s)")
        return text_summary(f"Identifiability of {', '.join(self.names)}: condition number "
                            f"{format_number(self.condition_number)}{pair}; {len(self.warnings)} warning(s)", lines)

    def _repr_html_(self) -> str:
        rows = [[n] + [format_number(c, "+.4f") for c in row] for n, row in zip(self.names, self.correlation)]
        return (html_table(rows, header=[""] + list(self.names),
                           caption=f"correlation (condition number {format_number(self.condition_number)})")
                + "".join(f"<p>warning: {html_escape(w)}</p>" for w in self.warnings))


@dataclass(frozen=True)
class ExperimentFit:
    """Goodness of fit on one experiment; ``initial`` holds its fitted nuisance parameters."""

    name: str
    n: int
    nrmse: float
    residual_rms: float
    nrmse_by_output: dict
    residual_rms_by_output: dict
    initial: dict

    def to_dict(self) -> dict:
        return {"n": self.n, "nrmse": _f(self.nrmse), "residual_rms": _f(self.residual_rms),
                "nrmse_by_output": {k: _f(v) for k, v in self.nrmse_by_output.items()},
                "residual_rms_by_output": {k: _f(v) for k, v in self.residual_rms_by_output.items()},
                "initial": {k: _f(v) for k, v in self.initial.items()}}

    @property
    def fit_percent(self) -> dict:
        """The toolbox's fit % per output, ``100 (1 − NRMSE)`` (:func:`fit_percent_of`)."""
        return {k: fit_percent_of(v) for k, v in self.nrmse_by_output.items()}

    def __repr__(self) -> str:
        fits = ", ".join(f"{k} {format_number(v, '.2f')} %" for k, v in self.fit_percent.items())
        return (f"ExperimentFit {self.name}: {self.n} samples, fit {fits} (NRMSE {format_number(self.nrmse)}, "
                f"residual RMS {format_number(self.residual_rms)})")


@dataclass(frozen=True)
class FitSummary:
    """Pooled goodness of fit and its per-experiment breakdown."""

    nrmse: float
    residual_rms: float
    nrmse_by_output: dict
    residual_rms_by_output: dict
    per_experiment: dict
    iterations: int = 0
    converged: bool = True

    def to_dict(self) -> dict:
        return {"nrmse": _f(self.nrmse), "residual_rms": _f(self.residual_rms),
                "nrmse_by_output": {k: _f(v) for k, v in self.nrmse_by_output.items()},
                "residual_rms_by_output": {k: _f(v) for k, v in self.residual_rms_by_output.items()},
                "per_experiment": {k: v.to_dict() for k, v in self.per_experiment.items()},
                "iterations": self.iterations, "converged": self.converged}

    def experiment_lines(self) -> list:
        """One line per experiment (at most :data:`LISTED`): samples and fit % per output."""
        items = list(self.per_experiment.values())
        lines = [f"{e.name}: {e.n} samples, fit " + ", ".join(f"{k} {format_number(v, '.2f')} %"
                                                               for k, v in e.fit_percent.items())
                 for e in items[:LISTED]]
        if len(items) > LISTED:
            lines.append(f"... and {len(items) - LISTED} more experiment(s)")
        return lines

    def __repr__(self) -> str:
        pct = format_number(fit_percent_of(self.nrmse), '.2f')
        return text_summary(f"FitSummary: NRMSE {format_number(self.nrmse)} (fit {pct} %), "
                            f"residual RMS {format_number(self.residual_rms)}, {self.iterations} iteration(s), "
                            f"{'converged' if self.converged else 'NOT converged'}", self.experiment_lines())


@dataclass(frozen=True)
class IdentificationResult:
    """Everything an identification produced.

    ``parameters``/``fit``/``identifiability`` describe the pooled fit (all experiments at once);
    ``per_experiment_fits`` fits each experiment alone and ``averaged`` averages those, as the
    thesis did in Tables 2-4 and 8-9.  ``estimates`` maps each parameter name to its
    :class:`ParameterEstimate`; :attr:`parameters` is the same as a DataFrame with units.
    """

    model: Model
    method: Method
    estimates: dict
    fit: FitSummary
    identifiability: Identifiability
    per_experiment_fits: dict = field(default_factory=dict)
    averaged: dict = field(default_factory=dict)
    validation: dict | None = None
    data: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    equation_error: dict | None = None
    robust: dict | None = None
    warnings: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "model", Model.parse(self.model))

    def values(self) -> dict:
        """Parameter values by name."""
        return {k: v.value for k, v in self.estimates.items()}

    @property
    def parameters(self):
        """The parameter table, a :class:`pandas.DataFrame` indexed by name: ``value``,
        ``std_error``, ``ci95_low``, ``ci95_high`` (the 95 % interval), ``unit``
        (:data:`PARAMETER_UNITS`) and ``fixed``.  :attr:`estimates` holds the same as
        :class:`ParameterEstimate` objects."""
        import pandas as pd

        rows = [{"parameter": n, "value": e.value, "std_error": e.std_error, "ci95_low": e.ci95[0],
                 "ci95_high": e.ci95[1], "unit": e.unit, "fixed": bool(e.fixed)} for n, e in self.estimates.items()]
        cols = ["parameter", "value", "std_error", "ci95_low", "ci95_high", "unit", "fixed"]
        return pd.DataFrame(rows, columns=cols).set_index("parameter")

    def to_tf(self, output: str = "omega"):
        """The linear part of (157) as a :class:`control.TransferFunction` (python-control): the
        Coulomb term ``a3 sgn ω`` is left out (a constant torque while ω keeps its sign), as in the
        ``--report``'s ``transfer_function.png``.

        ``output="omega"``: ``G(s) = a1/(s + a2)`` from U (V) to ω (rad/s) -- DC gain ``a1/a2``
        rad/s/V, pole ``-a2``; ``output="angle"``: ``a1/(s (s + a2))`` to the angle (rad).  For the
        WMR (156): the 2 × 2 diagonal system from (U_R, U_L) to the wheel speeds (ω_R, ω_L) (or
        angles), each wheel its own (157).  See :func:`workbench.identification.tools.transfer_function`."""
        from workbench.identification.tools import transfer_function

        return transfer_function(self, output)

    def _fit_line(self) -> str:
        f = self.fit
        line = (f"fit: NRMSE {format_number(f.nrmse)} (fit {format_number(fit_percent_of(f.nrmse), '.2f')} %), "
                f"residual RMS {format_number(f.residual_rms)}")
        if not f.converged:
            line += ", NOT converged"
        v = self.validation
        if v:
            pct = fit_percent_of(v["nrmse"]) if v.get("nrmse") is not None else None
            line += (f"; validation on {v.get('source')}: NRMSE {format_number(v.get('nrmse'))} "
                     f"(fit {format_number(pct, '.2f')} %)")
        return line

    def __repr__(self) -> str:
        d = self.data or {}
        est = "; ".join(f"{n} = {format_number(e.value, '.5g')}"
                        + ("" if e.fixed else f" ± {format_number(e.std_error, '.2g')}")
                        + (f" {e.unit}" if e.unit else "") for n, e in self.estimates.items())
        lines = [est, self._fit_line()] + [f"  {x}" for x in self.fit.experiment_lines()]
        codes = sorted({str(getattr(w.code, "value", w.code)) for w in self.warnings})
        lines.append(f"condition number {format_number(self.identifiability.condition_number)}; "
                     f"{len(self.warnings)} warning(s){' (' + ', '.join(codes) + ')' if codes else ''}; "
                     f"{len(self.per_experiment_fits)} per-experiment fit(s); .parameters, .to_tf(), to_dict()")
        head = (f"IdentificationResult {self.model.value} ({self.method.value}): {len(d.get('experiments', ()))} "
                f"experiment(s), "
                f"{d.get('samples', '?')} samples of {d.get('output', '?')}")
        return text_summary(head, lines)

    def _repr_html_(self) -> str:
        d = self.data or {}
        rows = [(n, format_number(e.value, ".6g"), "fixed" if e.fixed else format_number(e.std_error, ".3g"),
                 "" if e.fixed else f"{format_number(e.ci95[0], '.6g')} to {format_number(e.ci95[1], '.6g')}", e.unit)
                for n, e in self.estimates.items()]
        out = html_table(rows, header=["parameter", "value", "std error", "95 % interval", "unit"],
                         caption=f"{self.model.value} identification ({self.method.value}): {len(d.get('experiments', ()))} "
                                 f"experiment(s), {d.get('samples', '?')} samples")
        fits = [(e.name, e.n, ", ".join(f"{k} {format_number(v, '.2f')} %" for k, v in e.fit_percent.items()),
                 format_number(e.residual_rms)) for e in self.fit.per_experiment.values()]
        out += html_table(fits, header=["experiment", "samples", "fit %", "residual RMS"], caption=self._fit_line())
        out += "".join(f"<p>warning ({html_escape(str(getattr(w.code, 'value', w.code)))}): "
                       f"{html_escape(w.message)}</p>" for w in self.warnings)
        return out

    def to_dict(self) -> dict:
        return _clean({
            "model": self.model.value,
            "method": self.method.value,
            "parameters": {k: v.to_dict() for k, v in self.estimates.items()},
            "fit": self.fit.to_dict(),
            "identifiability": self.identifiability.to_dict(),
            "per_experiment_fits": {k: {"parameters": {n: p.to_dict() for n, p in r.estimates.items()},
                                        "fit": {"nrmse": _f(r.fit.nrmse), "residual_rms": _f(r.fit.residual_rms)},
                                        "identifiability": r.identifiability.to_dict()}
                                    for k, r in self.per_experiment_fits.items()},
            "averaged": {k: {n: _f(x) for n, x in v.items()} for k, v in self.averaged.items()},
            "equation_error": self.equation_error,
            "robust": self.robust,
            "validation": self.validation,
            "data": self.data,
            "settings": self.settings,
            "warnings": warnings_document(self.warnings),
        })
