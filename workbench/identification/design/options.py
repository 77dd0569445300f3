"""Settings of an experiment design: :class:`DesignOptions` and the ``prior`` parser.

**Bounds** (each an :class:`~workbench.errors.InputError` naming the option field, before anything
is built; the CLI maps the field to its flag): ``duration``, ``rate`` positive and finite; at most
:data:`MAX_DESIGN_SAMPLES` camera samples and :data:`MAX_DESIGN_STEPS` RK4 substeps of the design
model (its memory, about :data:`BYTES_PER_STEP` per substep, is estimated in the message);
``0 < u_max <= MAX_INPUT`` (100 V, the identification data's input cap); ``MIN_NOISE <= noise <=
MAX_NOISE``; ``0 < max_correlation <= 1``; integers ``1 <= segments <= samples - 1``,
``1 <= starts <= MAX_STARTS``, ``1 <= max_iter <= MAX_ITER``; the prior within the physical limits
of (157) (:class:`~workbench.identification.specs.ServoLimits`: a1 > 0, a2 >= 0, finite, capped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from workbench.errors import InputError
from workbench.identification.data import MAX_INPUT
from workbench.identification.design.model import DESIGN_SUBSTEP, MIN_LEVEL, DesignModel, design_model
from workbench.identification.experiments import DEFAULT_PARAMETERS
from workbench.identification.options import Model
from workbench.identification.simulate import SPECS
from workbench.identification.specs import check_servo_parameter, finite_number
from workbench.identification.synthetic import MAX_NOISE

MAX_DESIGN_SAMPLES = 20_000
MAX_DESIGN_STEPS = 15_000     # RK4 substeps of one design-model simulation (the defaults: 3000)
BYTES_PER_STEP = 200_000      # measured: peak 0.77 GB at the defaults (3000 substeps, expanded problem)
MAX_STARTS = 20
MAX_ITER = 10_000
MIN_NOISE = 1e-9         # rad or m: below it F = S^T S / sigma^2 overflows


def _real(key: str, v, *, low: float = 0.0, high: float = math.inf, low_open: bool = True) -> float:
    """``v`` as a float in ``(low, high]`` (``[low, high]`` with ``low_open=False``); else an
    InputError naming ``key``."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise InputError(key, f"must be a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:
        raise InputError(key, "is too large (not a finite float)") from None
    if not math.isfinite(x):
        raise InputError(key, f"must be finite, got {v!r}")
    if (x <= low if low_open else x < low) or x > high:
        lo = f"> {low:g}" if low_open else f">= {low:g}"
        raise InputError(key, f"must be {lo}" + (f" and <= {high:g}" if math.isfinite(high) else "") + f", got {x:g}")
    return x


def _count(key: str, v, high: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise InputError(key, f"must be a whole number, got {v!r}")
    if not 1 <= v <= high:
        raise InputError(key, f"must be between 1 and {high}, got {v}")
    return int(v)



def default_prior(model: Model) -> dict:
    """The default prior: Table 4 (right motor) for the servo, Table 9 for the WMR."""
    model = Model.parse(model)
    return dict(DEFAULT_PARAMETERS[Model.SERVO]["right"] if model is Model.SERVO else DEFAULT_PARAMETERS[Model.WMR])


@dataclass(frozen=True)
class DesignOptions:
    """Settings of :func:`design_experiment` (see the module docstring for every bound).

    Errors name the field (``duration``, ``u_max``, ...); the CLI maps them to its flags.
    ``prior`` overrides the default prior (:func:`default_prior`) per parameter name.
    """

    model: Model = Model.SERVO
    duration: float = 15.0
    rate: float = 25.0
    u_max: float = 1.0
    noise: float = 0.01
    noise_theta: float | None = None
    prior: dict | None = None
    segments: int = 75
    max_correlation: float = 0.85
    geometry: object = None
    starts: int = 3
    max_iter: int = 500

    def __post_init__(self):
        object.__setattr__(self, "model", Model.parse(self.model))
        _real("duration", self.duration)
        _real("rate", self.rate)
        _real("u_max", self.u_max, high=MAX_INPUT)
        _real("noise", self.noise, low=MIN_NOISE, low_open=False, high=MAX_NOISE)
        if self.noise_theta is not None:
            if self.model is not Model.WMR:
                raise InputError("noise_theta", "is the WMR heading noise; a servo has no theta")
            _real("noise_theta", self.noise_theta, low=MIN_NOISE, low_open=False, high=MAX_NOISE)
        _real("max_correlation", self.max_correlation, high=1.0)
        _count("max_iter", self.max_iter, MAX_ITER)
        _count("starts", self.starts, MAX_STARTS)
        if isinstance(self.segments, bool) or not isinstance(self.segments, (int, np.integer)) or self.segments < 1:
            raise InputError("segments", f"must be a positive whole number, got {self.segments!r}")
        if self.prior is not None:
            if not isinstance(self.prior, dict):
                raise InputError("prior", f"must map parameter names to values, got {type(self.prior).__name__}")
            names = SPECS[self.model].param_names
            for k, v in self.prior.items():
                if k not in names:
                    raise InputError("prior", f"unknown {self.model.value} parameter {k!r}; expected "
                                              f"{', '.join(names)}")
                check_servo_parameter(k, v, "prior")
        if self.model is Model.WMR and self.geometry is None:
            raise InputError("geometry", "a WMR design needs the wheel radii and the axle length")
        if self.model is Model.SERVO and self.geometry is not None:
            raise InputError("geometry", "is the WMR's; a servo has no wheels")
        frames = self.duration * self.rate          # finite: both are finite and below 1.8e308 ...
        if not math.isfinite(frames) or frames + 1 > MAX_DESIGN_SAMPLES:
            raise InputError("duration", f"{self.duration:g} s at {self.rate:g} Hz is {frames + 1:.4g} camera "
                                         f"samples; at most {MAX_DESIGN_SAMPLES} are supported")
        n = self.samples
        if n < 10:
            raise InputError("duration", f"{self.duration:g} s at {self.rate:g} Hz gives {n} samples; at least 10")
        if self.segments > n - 1:
            raise InputError("segments", f"{self.segments} segments need at least one camera frame each; "
                             f"{self.duration:g} s at {self.rate:g} Hz has {n - 1} frames")
        m = self.design_model
        steps = (n - 1) * m.n_sub
        if steps > MAX_DESIGN_STEPS:
            raise InputError("duration", f"{self.duration:g} s at {self.rate:g} Hz with {self.segments} segments "
                             f"needs {n - 1} x {m.n_sub} = {steps} RK4 substeps of {m.h:.3g} s (about "
                             f"{steps * BYTES_PER_STEP / 2 ** 30:.1f} GiB); at most {MAX_DESIGN_STEPS} "
                             f"(about {MAX_DESIGN_STEPS * BYTES_PER_STEP / 2 ** 30:.1f} GiB): shorten the "
                             f"experiment (substeps are at most {DESIGN_SUBSTEP:g} s, whatever the rate)")

    @property
    def samples(self) -> int:
        return int(round(self.duration * self.rate)) + 1

    @property
    def prior_values(self) -> dict:
        """The prior in force: :func:`default_prior` with ``prior`` applied."""
        return {**default_prior(self.model), **{k: float(v) for k, v in (self.prior or {}).items()}}

    @property
    def prior_vector(self) -> np.ndarray:
        """:attr:`prior_values` in the model's parameter order."""
        truth = self.prior_values
        return np.array([truth[k] for k in SPECS[self.model].param_names], float)

    @property
    def design_model(self) -> DesignModel:
        return design_model(self.model, self.rate, self.u_max, self.prior_values)

    @property
    def output(self) -> str:
        """What the camera measures: the servo's ``angle`` or the WMR's ``pose``."""
        return "angle" if self.model is Model.SERVO else "pose"

    @property
    def sigmas(self) -> np.ndarray:
        """The camera noise per output channel: the servo's angle, or the WMR's x, y, theta."""
        if self.model is Model.SERVO:
            return np.array([self.noise])
        return np.array([self.noise, self.noise, self.noise if self.noise_theta is None else self.noise_theta])

    @property
    def geometry_values(self) -> list:
        """The WMR's ``[R_R, R_L, L]`` (empty for the servo)."""
        return self.geometry.as_list() if self.model is Model.WMR else []

    def to_dict(self) -> dict:
        """Every setting (the JSON's ``"settings"``), the prior in force and the design model."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "model":
                v = v.value
            elif f.name == "geometry":
                v = None if v is None else v.to_dict()
            elif f.name == "prior":
                v = self.prior_values
            out[f.name] = v
        m = self.design_model
        out.update(samples=self.samples, design_model={"eps": m.eps, "substep": m.h, "substeps_per_sample": m.n_sub},
                   min_level=MIN_LEVEL)
        return out


def parse_prior(text, model: Model, key: str = "prior") -> dict | None:
    """``prior``: values in the model's order (``a1,a2,a3``), or a JSON result file
    (``identify --json`` / ``result.json``: ``{"parameters": {name: {"value": x} or x}}``), read by
    :func:`workbench.readers.read_json` (regular files only, size and depth capped).  Values must
    be JSON numbers (not booleans or strings); the physical limits are :class:`DesignOptions`'s."""
    if text is None:
        return None
    from workbench.readers import read_json

    names = SPECS[Model.parse(model)].param_names
    parts = [x.strip() for x in str(text).split(",")]
    if len(parts) == len(names):
        try:
            vals = [float(x) for x in parts]
        except (ValueError, OverflowError):
            vals = None
        if vals is not None:
            if not all(math.isfinite(v) for v in vals):
                raise InputError(key, f"values must be finite, got {text!r}")
            return dict(zip(names, vals))
    if len(parts) > 1:
        raise InputError(key, f"{text!r}: expected {len(names)} comma-separated numbers ({','.join(names)}) "
                              f"or a JSON result file")
    doc = read_json(text, key, what="prior JSON file")
    params = doc.get("parameters") if isinstance(doc, dict) else None
    if not isinstance(params, dict):
        raise InputError(key, f"{text}: not an identification result (no \"parameters\" object)")
    out = {}
    for n in names:
        if n not in params:
            raise InputError(key, f"{text}: parameter {n} is missing (expected {', '.join(names)})")
        v = params[n]["value"] if isinstance(params[n], dict) and "value" in params[n] else params[n]
        out[n] = finite_number(v, key, f"{text}: parameter {n}")
    return out
