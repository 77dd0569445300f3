"""Held-out validation and predictions of a fitted model (``--validate``, ``--report``)."""

from __future__ import annotations

import numpy as np

from workbench.errors import InputError
from workbench.identification.data import Dataset, Geometry
from workbench.identification.fitting import accurate_grids, channel_weights, fit_lm, initial_q, make_problem, summaries
from workbench.identification.options import DEFAULT_EPS, EPS_START, Model
from workbench.identification.output_error import substeps_for
from workbench.identification.results import IdentificationResult
from workbench.identification.simulate import SPECS, nuisance_names


def _problem(result, data, geometry, weights):
    names = SPECS[data.model].param_names
    p = np.array([result.estimates[n].value for n in names])
    eps = result.settings.get("epsilon", DEFAULT_EPS)
    n_sub = result.settings.get("substeps") or substeps_for([e.dt for e in data.experiments], p, data.model,
                                                              result.settings.get("epsilon_start", EPS_START))
    args = (data, geometry, eps, n_sub, np.zeros(len(names), bool), np.full(len(names), -np.inf),
            np.full(len(names), np.inf), weights)
    base = make_problem(*args)
    return p, make_problem(*args, accurate_grids(base, p))


def validate(result: IdentificationResult, data: Dataset, geometry: Geometry | None = None) -> dict:
    """Simulate the fitted model on held-out data and report NRMSE.

    Only the nuisance initial angle/pose of each held-out experiment is fitted; the model
    parameters are those of ``result``.  Returns ``{"source", "nrmse", "residual_rms",
    "per_experiment": {...}}``.
    """
    if data.model != result.model:
        raise InputError("--validate", f"{data.source} holds {data.model.value} data but the fit is of a "
                                        f"{result.model.value}")
    if data.model is Model.WMR and geometry is None:
        raise InputError("geometry", "validating a WMR needs its geometry")
    p, prob = _problem(result, data, geometry, channel_weights(data))
    Q = initial_q(data)
    if prob.nq:
        Q = fit_lm(prob, p, Q, 100).Q
    fit = summaries(prob, p, Q, data)
    d = fit.to_dict()
    d.pop("iterations"), d.pop("converged")
    return {"source": data.source, **d}


def predictions(result: IdentificationResult, data: Dataset, geometry: Geometry | None = None,
                fit_nuisance: bool = False) -> dict:
    """Simulated outputs of the fitted model for every experiment of ``data``.

    Uses the fitted initial angle/pose of each experiment when ``result`` has it; otherwise (or
    with ``fit_nuisance=True``, e.g. held-out data) fits only those nuisances.  Returns
    ``{name: Yhat (ny, n)}``.
    """
    return {k: Y for k, (Y, _) in simulated(result, data, geometry, fit_nuisance=fit_nuisance).items()}


def simulated(result: IdentificationResult, data: Dataset, geometry: Geometry | None = None, *,
              fit_nuisance: bool = False, initial: dict | None = None) -> dict:
    """Like :func:`predictions`, with the nuisances used: ``{name: (Yhat (ny, n), {nuisance: value})}``.

    ``initial`` (``{experiment: {nuisance: value}}``, e.g. ``{"IC1": {"angle0": 0.1}}``) gives the
    initial angle/pose of every experiment instead of the fitted or estimated ones."""
    p, prob = _problem(result, data, geometry, np.ones(len(data.output_names)))
    qn = nuisance_names(data.model, data.output)
    per = result.fit.per_experiment
    if initial is not None:
        Q = [np.array([float(initial[e.name][k]) for k in qn]) for e in data.experiments]
    elif not fit_nuisance and all(e.name in per for e in data.experiments):
        Q = [np.array([per[e.name].initial[k] for k in qn]) for e in data.experiments]
    else:
        prob.weights = channel_weights(data)
        Q = initial_q(data)
        if prob.nq:
            Q = fit_lm(prob, p, Q, 100).Q
    return {e.name: (Y, {k: float(v) for k, v in zip(qn, q)})
            for e, (Y, _), q in zip(data.experiments, prob.simulate(p, Q), Q)}
