"""Synthetic identification data: the model simulated with a camera and Gaussian noise.

The truth is simulated more finely than any fit does (RK4 substeps of at most ``h`` = 0.5 ms and
a sign smoothed over only ``eps`` = 1e-3 rad/s, against the fit's defaults of 10 ms and 0.05
rad/s) so that fits on these files are not an "inverse crime".  Inputs are sampled at the camera
times and zero-order held.  Noise is white Gaussian, ``noise`` on ``angle``/``omega`` (servo) or
on ``x, y`` in metres (WMR; ``noise_theta`` on ``theta``, default ``noise``), drawn from
``numpy.random.default_rng(seed)``.  Servo experiments start at a random shaft angle drawn from
the same generator; WMR experiments at the poses of Tables 6-7 (origin otherwise).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from workbench.errors import InputError
from workbench.identification.data import Geometry
from workbench.identification.experiments import DEFAULT_PARAMETERS, Schedule, expand
from workbench.identification.simulate import SPECS, trajectory_function


def true_parameters(model: str, overrides: dict | None = None, motor: str = "right") -> dict:
    """Default parameters (Table 4 motor ``motor`` or Table 9) with ``overrides`` applied."""
    base = dict(DEFAULT_PARAMETERS["servo"][motor] if model == "servo" else DEFAULT_PARAMETERS["wmr"])
    for k, v in (overrides or {}).items():
        if k not in base:
            raise InputError(k, f"unknown {model} parameter; expected one of {', '.join(base)}")
        base[k] = float(v)
    return base


def generate(model: str, experiments, parameters: dict | None = None, noise: float = 0.01,
             seed: int = 0, rate: float = 25.0, duration: float = 15.0, geometry: Geometry | None = None,
             output: str = "angle", noise_theta: float | None = None, wrap: bool = False,
             motor: str = "right", h: float = 5e-4, eps: float = 1e-3, progress=None) -> pd.DataFrame:
    """Simulate experiments and return a data frame in the identification CSV format.

    Parameters
    ----------
    model : {"servo", "wmr"}
    experiments : list of str or Schedule
        Experiment names, presets or specs (see :mod:`.experiments`), or input schedules (each
        of its own duration).
    parameters : dict, optional
        Truth overrides, e.g. ``{"a3": 0.5}``; the rest are Table 4 / Table 9.
    noise, noise_theta : float
        Standard deviations of the camera noise.
    seed : int
    rate, duration : float
        Camera rate (Hz) and length of each experiment (s).
    geometry : Geometry
        Required for the WMR (ERRATA 9).
    output : {"angle", "omega"}
        Servo measurement.
    wrap : bool
        Wrap angles to (-pi, pi] as a camera would report them.
    progress : callable, optional
        ``progress(done, total, note)`` after each experiment (the CLI's progress bar).
    """
    if model not in SPECS:
        raise InputError("model", f"unknown model {model!r}; expected servo or wmr")
    if model == "wmr" and geometry is None:
        raise InputError("geometry", "a WMR needs --wheel-radius (or --wheel-radius-right/--wheel-radius-left) "
                         "and --axle-length")
    checks = [("--noise", noise), ("--rate", rate), ("--duration", duration)]
    if noise_theta is not None:
        checks.append(("--noise-theta", noise_theta))
    for name, v in checks:
        nonneg = name.startswith("--noise")
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (not nonneg and v == 0):
            raise InputError(name, f"must be a {'non-negative' if nonneg else 'positive'} number, got {v}")
    if noise_theta is not None and model != "wmr":
        raise InputError("--noise-theta", "is the WMR heading noise; a servo has no theta")
    if duration * rate > 2_000_000:
        raise InputError("--duration", f"{duration:g} s at {rate:g} Hz is {duration * rate:.3g} samples per experiment; "
                         f"at most 2e6 are supported")
    n = int(round(duration * rate)) + 1
    if n < 10:
        raise InputError("--duration", f"{duration} s at {rate} Hz gives {n} samples; at least 10 are needed")
    truth = true_parameters(model, parameters, motor)
    p = [truth[k] for k in SPECS[model].param_names]
    g = geometry.as_list() if geometry is not None else []
    rng = np.random.default_rng(seed)
    n_sub = max(1, math.ceil((1.0 / rate) / h))
    out_kind = output if model == "servo" else "pose"
    frames = []
    sig_th = noise if noise_theta is None else noise_theta
    n0 = n
    expanded = list(expand(experiments, model))
    for j, e in enumerate(expanded):
        if progress is not None and j:
            progress(j, len(expanded), f"experiment {j}")
        n = int(round(e.duration * rate)) + 1 if isinstance(e, Schedule) else n0
        if n < 10:
            raise InputError("--schedule", f"{e.duration:g} s at {rate:g} Hz gives {n} samples; at least 10 are needed")
        t = np.arange(n) / rate
        dt = np.full((1, n), 1.0 / rate)
        F = trajectory_function(model, out_kind, n, n_sub, jacobian=False)
        u = e.inputs(t)
        if model == "servo":
            q = [rng.uniform(-np.pi, np.pi)] if output == "angle" else []
        else:
            q = list(e.pose0)
        Y = np.atleast_2d(np.asarray(F(p, q, g, eps, u, dt)))
        sig = [noise] if model == "servo" else [noise, noise, sig_th]
        Y = Y + np.vstack([s * rng.standard_normal(n) for s in sig])
        cols = {"t": t}
        cols.update({name: u[i] for i, name in enumerate(SPECS[model].input_names)})
        names = (output,) if model == "servo" else ("x", "y", "theta")
        for i, name in enumerate(names):
            y = Y[i]
            if wrap and name in ("angle", "theta"):
                y = np.angle(np.exp(1j * y))
            cols[name] = y
        cols["experiment"] = e.name
        frames.append(pd.DataFrame(cols))
    return pd.concat(frames, ignore_index=True)
