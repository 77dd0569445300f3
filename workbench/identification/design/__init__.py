"""D-optimal experiment design for the servo (157) and the WMR (156).

A single experiment of ``duration`` seconds from rest, sampled by a camera at ``rate`` Hz, with a
piecewise-constant input of ``segments`` levels, chosen by IPOPT to maximise ``log det`` of the
parameters' Fisher information under a cap on the predicted correlations; its predicted standard
errors are compared with those of the thesis's step pair of the same length.  By job:

* :mod:`.options` -- :class:`DesignOptions` (every bound, an InputError naming the field) and
  :func:`parse_prior`;
* :mod:`.model` -- the design model (:func:`design_model`: the sign smoothing and RK4 substep by
  which the levels are chosen);
* :mod:`.fisher` -- the Fisher information, the predicted standard errors (:func:`predict`) and
  the baseline step pair;
* :mod:`.solver` -- IPOPT over the levels, its starts and its interrupt handling
  (:func:`design_experiment`);
* :mod:`.results` -- :class:`DesignResult`, :class:`Prediction`, each start's
  :class:`StartReport` and :class:`SolverStatus`, and :func:`write_schedule`.
"""

from workbench.identification.design.fisher import baseline_experiments, predict, reduced_information
from workbench.identification.design.model import (DESIGN_EPS_MIN, DESIGN_SUBSTEP, MIN_LEVEL, RESOLUTION, DesignModel,
                                                   design_model)
from workbench.identification.design.options import (BYTES_PER_STEP, MAX_DESIGN_SAMPLES, MAX_DESIGN_STEPS, MAX_ITER,
                                                     MAX_STARTS, MIN_NOISE, DesignOptions, default_prior, parse_prior)
from workbench.identification.design.results import (DesignResult, Prediction, SolverStatus, StartReport,
                                                     write_schedule)
from workbench.identification.design.solver import design_experiment, design_solver

__all__ = ["DesignOptions", "design_experiment", "write_schedule", "parse_prior", "default_prior", "DesignModel",
           "design_model", "DesignResult", "Prediction", "SolverStatus", "StartReport", "predict",
           "baseline_experiments", "reduced_information", "design_solver", "DESIGN_EPS_MIN", "DESIGN_SUBSTEP",
           "RESOLUTION", "MIN_LEVEL", "MAX_DESIGN_SAMPLES", "MAX_DESIGN_STEPS", "BYTES_PER_STEP", "MAX_STARTS",
           "MAX_ITER", "MIN_NOISE"]
