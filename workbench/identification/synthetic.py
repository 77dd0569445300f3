"""Synthetic identification data: the model simulated with a camera and Gaussian noise.

The truth is simulated more finely than any fit does (RK4 substeps of at most ``h`` = 0.5 ms and
a sign smoothed over only ``eps`` = 1e-3 rad/s, against the fit's defaults of 10 ms and 0.05
rad/s) so that fits on these files are not an "inverse crime".  Inputs are sampled at the camera
times and zero-order held.  Noise is white Gaussian, ``noise`` on ``angle``/``omega`` (servo) or
on ``x, y`` in metres (WMR; ``noise_theta`` on ``theta``, default ``noise``), drawn from
``numpy.random.default_rng(seed)``.  Servo experiments start at a random shaft angle drawn from
the same generator; WMR experiments at the poses of Tables 6-7 (origin otherwise).

Before anything is allocated, :func:`plan_work` estimates the samples and RK4 substeps from
duration x rate and refuses a run over :data:`MAX_SAMPLES`, :data:`MAX_SUBSTEPS` or
:data:`MAX_RK4_STEPS`; the truth's overrides satisfy :class:`~.specs.ServoLimits`; noise is at most
:data:`MAX_NOISE`; the seed lies in 0 ... 2**64 - 1.  The simulation runs in chunks (see
:func:`_simulate`) so that SIGTERM/SIGINT stop it at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from workbench.errors import InputError
from workbench.identification.data import Geometry
from workbench.identification.experiments import DEFAULT_PARAMETERS, Schedule, expand
from workbench.identification.options import Model
from workbench.identification.simulate import SPECS
from workbench.identification.specs import check_servo_parameter


def true_parameters(model: Model, overrides: dict | None = None, motor: str = "right") -> dict:
    """Default parameters (Table 4 motor ``motor`` or Table 9) with ``overrides`` applied, each
    override within the physical limits of :class:`~.specs.ServoLimits` (key ``--set NAME``)."""
    model = Model.parse(model)
    base = dict(DEFAULT_PARAMETERS[Model.SERVO][motor] if model is Model.SERVO else DEFAULT_PARAMETERS[Model.WMR])
    for k, v in (overrides or {}).items():
        if k not in base:
            raise InputError(k, f"unknown {model.value} parameter; expected one of {', '.join(base)}")
        base[k] = check_servo_parameter(k, v, f"--set {k}")
    return base


def generate(model: Model, experiments, parameters: dict | None = None, noise: float = 0.01,
             seed: int = 0, rate: float = 25.0, duration: float = 15.0, geometry: Geometry | None = None,
             output: str = "angle", noise_theta: float | None = None, wrap: bool = False,
             motor: str = "right", h: float = 5e-4, eps: float = 1e-3, progress=None) -> pd.DataFrame:
    """Simulate experiments and return a data frame in the identification CSV format.

    Parameters
    ----------
    model : Model, "servo" or "wmr"
    experiments : list of str or Schedule
        Experiment names, presets or specs (see :mod:`.experiments`), or input schedules (each
        of its own duration).
    parameters : dict, optional
        Truth overrides, e.g. ``{"a3": 0.5}``; the rest are Table 4 / Table 9.
    noise, noise_theta : float
        Standard deviations of the camera noise.
    seed : int
        0 ... 2**64 - 1 (``numpy.random.default_rng``).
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
    model = Model.parse(model)
    _check_settings(model, geometry, noise, noise_theta, rate, duration)
    check_seed(seed)
    truth = true_parameters(model, parameters, motor)
    expanded = list(expand(experiments, model))
    plan = plan_work(expanded, rate, duration, h)
    p = [truth[k] for k in SPECS[model].param_names]
    g = geometry.as_list() if geometry is not None else []
    rng = np.random.default_rng(seed)
    out_kind = output if model is Model.SERVO else "pose"
    names = (output,) if model is Model.SERVO else ("x", "y", "theta")
    sig = [noise] if model is Model.SERVO else [noise, noise, noise if noise_theta is None else noise_theta]
    frames = []
    for j, (e, n) in enumerate(zip(expanded, plan.samples)):
        if progress is not None and j:
            progress(j, len(expanded), f"experiment {j}")
        t = np.arange(n) / rate
        u = e.inputs(t)
        if model is Model.SERVO:
            q = [rng.uniform(-np.pi, np.pi)] if output == "angle" else []
        else:
            q = list(e.pose0)
        Y = _simulate(model, out_kind, p, q, g, eps, u, 1.0 / rate, plan.substeps)
        if not np.all(np.isfinite(Y)):
            raise InputError("--set", f"the simulated {e.name} diverged (a non-finite output) with the truth "
                             f"{', '.join(f'{k}={v:g}' for k, v in truth.items())}: the parameters are outside what "
                             f"RK4 steps of {1.0 / rate / plan.substeps:.3g} s can integrate")
        Y = Y + np.vstack([s * rng.standard_normal(n) for s in sig])
        frames.append(_frame(model, e.name, t, u, names, Y, wrap))
    return pd.concat(frames, ignore_index=True)


def _check_settings(model: Model, geometry, noise, noise_theta, rate, duration) -> None:
    """The settings of :func:`generate` that need no experiment: the WMR's geometry, the noise
    levels (non-negative, within :data:`MAX_NOISE`; ``noise_theta`` for a WMR only), rate and
    duration positive."""
    if model is Model.WMR and geometry is None:
        raise InputError("geometry", "a WMR needs --wheel-radius (or --wheel-radius-right/--wheel-radius-left) "
                         "and --axle-length")
    checks = [("--noise", noise), ("--rate", rate), ("--duration", duration)]
    if noise_theta is not None:
        checks.append(("--noise-theta", noise_theta))
    for name, v in checks:
        nonneg = name.startswith("--noise")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 \
                or (not nonneg and v == 0):
            raise InputError(name, f"must be a {'non-negative' if nonneg else 'positive'} number, got {v}")
        if nonneg and v > MAX_NOISE:
            raise InputError(name, f"{v:g} is beyond the noise cap {MAX_NOISE:g} (rad, rad/s or m: a camera that "
                             f"noisy measures nothing)")
    if noise_theta is not None and model is not Model.WMR:
        raise InputError("--noise-theta", "is the WMR heading noise; a servo has no theta")


def _frame(model: Model, name: str, t, u, output_names, Y, wrap: bool) -> pd.DataFrame:
    """One experiment in the CSV format: ``t``, the inputs, the outputs (angles wrapped to
    (-pi, pi] with ``wrap``), the experiment's name."""
    cols = {"t": t}
    cols.update({c: u[i] for i, c in enumerate(SPECS[model].input_names)})
    for i, c in enumerate(output_names):
        y = Y[i]
        if wrap and c in ("angle", "theta"):
            y = np.angle(np.exp(1j * y))
        cols[c] = y
    cols["experiment"] = name
    return pd.DataFrame(cols)


#: cap of the camera noise standard deviations (rad, rad/s or m)
MAX_NOISE = 10.0
#: at most this many samples in one generate-data file (all experiments)
MAX_SAMPLES = 2_000_000
#: at most this many RK4 substeps in one generate-data run (all experiments; about a minute for a
#: WMR on a 2-core VM, 0.5 us (servo) to 1.5 us (WMR) per substep)
MAX_RK4_STEPS = 50_000_000
#: at most this many RK4 substeps per sample interval (a camera of at least 1 Hz at h = 0.5 ms)
MAX_SUBSTEPS = 2000
#: RK4 substeps simulated per call of the compiled step (at most :data:`CHUNK_SAMPLES` samples);
#: between two calls SIGTERM/SIGINT are honoured, so a stop takes at most about 0.2 s
CHUNK_STEPS = 100_000
CHUNK_SAMPLES = 1000
#: seeds of ``numpy.random.default_rng``: 0 ... 2**64 - 1
MAX_SEED = 2 ** 64 - 1


@dataclass(frozen=True)
class WorkPlan:
    """What :func:`generate` will compute, estimated before anything is allocated."""

    samples: tuple      # per experiment
    substeps: int       # RK4 substeps per sample interval

    @property
    def total_samples(self) -> int:
        return int(sum(self.samples))

    @property
    def rk4_steps(self) -> int:
        return int(sum(max(n - 1, 0) for n in self.samples)) * self.substeps


def check_seed(seed) -> int:
    """A seed of ``numpy.random.default_rng``: an integer 0 ... 2**64 - 1, else an InputError."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= MAX_SEED:
        raise InputError("--seed", f"must be an integer from 0 to 2**64 - 1, got {seed!r}")
    return int(seed)


def plan_work(experiments, rate: float, duration: float, h: float = 5e-4) -> WorkPlan:
    """Samples and RK4 substeps of every experiment, from duration x rate, checked against
    :data:`MAX_SAMPLES`, :data:`MAX_RK4_STEPS` and :data:`MAX_SUBSTEPS` before any allocation
    (an InputError with the estimate)."""
    for name, v in (("--rate", rate), ("--duration", duration)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise InputError(name, f"must be a positive number, got {v}")
    n_sub = math.ceil((1.0 / rate) / h)
    if n_sub > MAX_SUBSTEPS:
        raise InputError("--rate", f"{rate:g} Hz: one sample interval of {1.0 / rate:.3g} s needs {n_sub:.3g} RK4 "
                         f"substeps of {h:g} s; at most {MAX_SUBSTEPS} are supported (a rate of at least "
                         f"{1.0 / (MAX_SUBSTEPS * h):g} Hz)")
    n_sub = max(1, n_sub)
    samples = []
    for e in experiments:
        length = e.duration if isinstance(e, Schedule) else duration
        key = "--schedule" if isinstance(e, Schedule) else "--duration"
        estimate = length * rate + 1
        if estimate > MAX_SAMPLES:
            raise InputError(key, f"{length:g} s at {rate:g} Hz is about {estimate:.3g} samples; at most "
                             f"{MAX_SAMPLES:.3g} are supported")
        n = int(round(length * rate)) + 1
        if n < 10:
            raise InputError(key, f"{length:g} s at {rate:g} Hz gives {n} samples; at least 10 are needed")
        samples.append(n)
    plan = WorkPlan(tuple(samples), n_sub)
    if plan.total_samples > MAX_SAMPLES:
        raise InputError("--experiment", f"{len(samples)} experiments of {plan.total_samples:.3g} samples in all; at "
                         f"most {MAX_SAMPLES:.3g} are supported")
    if plan.rk4_steps > MAX_RK4_STEPS:
        raise InputError("--rate", f"{plan.total_samples:.3g} samples x {n_sub} RK4 substeps is {plan.rk4_steps:.3g} "
                         f"steps; at most {MAX_RK4_STEPS:.3g} are supported (lower --duration or --rate)")
    return plan


def _simulate(model, out_kind, p, q, g, eps, u, dt, n_sub) -> np.ndarray:
    """The outputs (ny, n) of one experiment from rest, :data:`CHUNK` samples per call of the
    cached multiple-shooting segment (the same RK4 hold steps as the fits; a Python loop between
    calls, so that a SIGTERM/SIGINT turned into ``KeyboardInterrupt`` stops it within one chunk:
    one compiled call over the whole experiment would hold the signal until it returned)."""
    import casadi as ca

    from workbench.identification.simulate import output_map, segment_function

    n = u.shape[1]
    chunk = max(10, min(CHUNK_SAMPLES, CHUNK_STEPS // n_sub))
    seg = segment_function(model, chunk, n_sub)
    x = np.zeros(SPECS[model].nx)
    parts = []
    for k0 in range(0, n, chunk):
        uc = u[:, k0:k0 + chunk]
        m = uc.shape[1]
        if m < chunk:  # pad the last chunk with zero-length holds (the state does not move)
            uc = np.hstack([uc, np.zeros((uc.shape[0], chunk - m))])
        dc = np.zeros((1, chunk))
        dc[0, :m] = dt
        X, x_end = seg(x, p, g, eps, uc, dc)
        parts.append(np.asarray(X)[:, :m])
        x = np.asarray(x_end).ravel()
    X = np.hstack(parts)
    return np.atleast_2d(np.asarray(output_map(model, out_kind, ca.DM(X), ca.DM(q) if q else ca.DM(0, 1))))
