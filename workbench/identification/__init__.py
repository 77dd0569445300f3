"""Servo and WMR parameter identification, thesis Chapter 4.

Public entry points:

* :func:`load_data` -- read and validate a servo or WMR CSV (:mod:`.data`);
* :func:`identify` -- the thesis's equation error (159)-(161), its improved variant, or the
  output-error fit (:mod:`.api`), configured by :class:`IdentifyOptions`;
* :func:`validate` -- simulate a fitted model on held-out data;
* :func:`generate` -- synthetic camera data for the thesis's experiments (:mod:`.synthetic`).

The ``--report DIR`` writer is :func:`workbench.reports.identification.write_report` (it draws
figures, so it lives outside the computing library).
"""

from workbench.identification.data import Dataset, Experiment, Geometry, load_data, make_geometry
from workbench.identification.experiments import DEFAULT_PARAMETERS, EXPERIMENTS, PRESETS
from workbench.identification.api import identify, validate
from workbench.identification.options import IdentifyOptions, Loss, LossKind, Method, Model, Shooting
from workbench.identification.results import IdentificationResult
from workbench.identification.synthetic import generate


__all__ = ["Dataset", "Experiment", "Geometry", "load_data", "make_geometry", "identify", "validate",
           "generate", "IdentificationResult", "DEFAULT_PARAMETERS", "EXPERIMENTS",
           "PRESETS", "IdentifyOptions", "Loss", "LossKind", "Method", "Model", "Shooting"]
