"""Servo and WMR parameter identification, thesis Chapter 4.

The model is named by :class:`Model` (``Model.SERVO``, ``Model.WMR``; a ``str`` enum valued
``"servo"``/``"wmr"``, what the CSV, the JSON and the CLI carry).  Public entry points:

* :func:`load_data` -- read and validate a servo or WMR CSV (:mod:`.data`);
* :func:`identify` -- the thesis's equation error (159)-(161), its improved variant, or the
  output-error fit (:mod:`.api`), configured by :class:`IdentifyOptions`;
* :func:`validate` -- simulate a fitted model on held-out data;
* :func:`generate` -- synthetic camera data for the thesis's experiments (:mod:`.synthetic`);
* :func:`compare`, :func:`resid`, :func:`predict` -- the System Identification Toolbox's habits
  (:mod:`.tools`): measured against simulated with fit %, residual tests with 99 % bounds, the
  simulated output as an array; ``result.to_tf()`` and ``result.parameters`` (a DataFrame with units).

The ``--report DIR`` writer is :func:`workbench.reports.identification.write_report` (it draws
figures, so it lives outside the computing library).
"""

from workbench.identification.data import Dataset, Experiment, Geometry, load_data, make_geometry
from workbench.identification.experiments import DEFAULT_PARAMETERS, EXPERIMENTS, PRESETS
from workbench.identification.api import identify, validate
from workbench.identification.options import IdentifyOptions, Loss, LossKind, Method, Model, Shooting
from workbench.identification.results import PARAMETER_UNITS, IdentificationResult, ParameterEstimate
from workbench.identification.synthetic import generate
from workbench.identification.tools import (Comparison, ResidualAnalysis, compare, fit_percent, predict, resid,
                                            servo_transfer_function)


__all__ = ["Dataset", "Experiment", "Geometry", "load_data", "make_geometry", "identify", "validate",
           "generate", "IdentificationResult", "ParameterEstimate", "PARAMETER_UNITS", "DEFAULT_PARAMETERS",
           "EXPERIMENTS", "PRESETS", "IdentifyOptions", "Loss", "LossKind", "Method", "Model", "Shooting",
           "compare", "resid", "predict", "fit_percent", "servo_transfer_function", "Comparison", "ResidualAnalysis"]
