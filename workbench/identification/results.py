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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.run_warnings import warnings_document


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

    def to_dict(self) -> dict:
        return {"value": _f(self.value), "std_error": _f(self.std_error), "ci95": [_f(c) for c in self.ci95]}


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


@dataclass(frozen=True)
class IdentificationResult:
    """Everything an identification produced.

    ``parameters``/``fit``/``identifiability`` describe the pooled fit (all experiments at once);
    ``per_experiment_fits`` fits each experiment alone and ``averaged`` averages those, as the
    thesis did in Tables 2-4 and 8-9.
    """

    model: str
    method: str
    parameters: dict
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

    def values(self) -> dict:
        """Parameter values by name."""
        return {k: v.value for k, v in self.parameters.items()}

    def to_dict(self) -> dict:
        return _clean({
            "model": self.model,
            "method": self.method,
            "parameters": {k: v.to_dict() for k, v in self.parameters.items()},
            "fit": self.fit.to_dict(),
            "identifiability": self.identifiability.to_dict(),
            "per_experiment_fits": {k: {"parameters": {n: p.to_dict() for n, p in r.parameters.items()},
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
