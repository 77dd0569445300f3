"""Settings of an identification: enums and the :class:`IdentifyOptions` dataclass.

Every value a user can type goes through here; contradictions and out-of-range values raise
:class:`~workbench.errors.InputError` naming the option's field (``loss``, ``eps``, ``fix a1`` ...;
the CLI names its flag instead, ``--loss``, ``--epsilon``, ``--fix a1``, and turns the error into
one line and exit code 2).  Checks that need the model's parameter names are in
:meth:`IdentifyOptions.parameter_setup`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from workbench.errors import InputError


class Model(str, Enum):
    """The identified model: the servo (157) or the actuated WMR (156)."""

    SERVO = "servo"
    WMR = "wmr"

    @classmethod
    def parse(cls, value, key: str = "model") -> "Model":
        """``value`` (a member or its text, ``"servo"``/``"wmr"``) as a member; else an
        :class:`~workbench.errors.InputError` naming ``key``."""
        try:
            return cls(value)
        except (ValueError, TypeError):
            raise InputError(key, f"unknown model {value!r}; expected servo or wmr") from None


class Method(str, Enum):
    """Identification method.

    * ``THESIS``: the thesis's literal (159)-(161): rows ``[U(t_k), -omega_k, -sgn(omega_k)]``
      with central differences of the angle (Section 4.4.1);
    * ``EQUATION_ERROR``: this project's improvement of it -- the input column is the held input
      seen by the same difference operator (ZOH-consistent), see :mod:`.equation_error`;
    * ``OUTPUT_ERROR``: simulate the model and fit the measured outputs (default).
    """

    THESIS = "thesis"
    EQUATION_ERROR = "equation-error"
    OUTPUT_ERROR = "output-error"


class Shooting(str, Enum):
    """Output-error transcription: single shooting, or multiple shooting through ``nlpsol``."""

    SINGLE = "single"
    MULTIPLE = "multiple"


class LossKind(str, Enum):
    LEAST_SQUARES = "least-squares"
    HUBER = "huber"


#: Huber threshold in robust standard deviations: 95 % efficiency at Gaussian noise
DEFAULT_HUBER_DELTA = 1.345
#: sgn(omega) -> tanh(omega/eps): continuation from EPS_START to the final eps (rad/s)
EPS_START = 0.05
DEFAULT_EPS = 1e-3
DEFAULT_INTERVAL = 1.0
#: supported range of the smoothing widths ``--epsilon`` / ``eps_start`` (rad/s)
MIN_EPS, MAX_EPS = 1e-6, 1.0
#: refuse problems whose dense Jacobian would exceed this many bytes
MAX_JACOBIAN_BYTES = 2 * 1024 ** 3
MAX_EXPERIMENTS = 2000


@dataclass(frozen=True)
class Loss:
    """The fit's loss: least squares or Huber's, with threshold ``delta`` (robust std devs)."""

    kind: LossKind = LossKind.LEAST_SQUARES
    delta: float = DEFAULT_HUBER_DELTA

    @classmethod
    def parse(cls, text: str) -> "Loss":
        """``least-squares`` (or ``ls``), ``huber`` or ``huber:DELTA``."""
        name, _, value = str(text).strip().partition(":")
        name = name.strip().lower()
        if name in ("least-squares", "ls", "l2"):
            if value:
                raise InputError("loss", f"least-squares takes no parameter, got {text!r}")
            return cls()
        if name != "huber":
            raise InputError("loss", f"unknown loss {text!r}; expected least-squares, huber or huber:DELTA")
        if not value:
            return cls(LossKind.HUBER)
        try:
            delta = float(value)
        except ValueError:
            raise InputError("loss", f"malformed {text!r}: {value!r} is not a number") from None
        return cls(LossKind.HUBER, delta)

    def __post_init__(self):
        object.__setattr__(self, "kind", _enum(LossKind, self.kind, "loss"))
        if not (isinstance(self.delta, (int, float)) and math.isfinite(self.delta) and self.delta > 0):
            raise InputError("loss", f"the Huber threshold must be a positive number, got {self.delta!r}")

    @property
    def robust(self) -> bool:
        return self.kind == LossKind.HUBER

    def __str__(self) -> str:
        return f"huber:{self.delta:g}" if self.robust else "least-squares"


def _enum(cls, value, key):
    try:
        return cls(value)
    except ValueError:
        raise InputError(key, f"unknown value {value!r}; expected one of "
                         f"{', '.join(m.value for m in cls)}") from None


@dataclass(frozen=True)
class ParameterSetup:
    """Fixed values, bounds and the free mask, in the model's parameter order."""

    names: tuple
    fix: dict
    bounds: dict
    initial: dict
    lo: np.ndarray
    hi: np.ndarray

    @property
    def free(self) -> np.ndarray:
        return np.array([n not in self.fix for n in self.names])


@dataclass(frozen=True)
class IdentifyOptions:
    """Options of :func:`~workbench.identification.identify`.

    Parameters
    ----------
    method : Method
    geometry : Geometry or None
        Required for the WMR (ERRATA 9).
    fix, bounds, initial : dict
        ``{name: value}``, ``{name: (lo, hi)}``, ``{name: value}``; a parameter may not be both
        fixed and given an initial value (a contradiction).
    eps : float
        Final smoothing width (rad/s) of ``tanh(omega/eps)`` for ``sgn(omega)`` in the output-error
        model; the fit continues from ``eps_start`` to it, warm-started.
    eps_start : float
        First smoothing width of the continuation (``eps_start == eps``: no continuation).
    shooting : Shooting
    interval : float or None
        Multiple-shooting node spacing (s); only with ``Shooting.MULTIPLE`` (default 1 s).
    substeps : int or None
        RK4 substeps per sample interval (default: automatic).
    loss : Loss
    per_experiment : bool
        Also fit each experiment alone and average (the thesis's Tables 2-4, 8-9).
    max_iter : int
    """

    method: Method = Method.OUTPUT_ERROR
    geometry: object = None
    fix: dict = field(default_factory=dict)
    bounds: dict = field(default_factory=dict)
    initial: dict = field(default_factory=dict)
    eps: float = DEFAULT_EPS
    eps_start: float = EPS_START
    shooting: Shooting = Shooting.SINGLE
    interval: float | None = None
    substeps: int | None = None
    loss: Loss = field(default_factory=Loss)
    per_experiment: bool = True
    max_iter: int = 100

    def __post_init__(self):
        object.__setattr__(self, "method", _enum(Method, self.method, "method"))
        object.__setattr__(self, "shooting", _enum(Shooting, self.shooting, "shooting"))
        if isinstance(self.loss, str):
            object.__setattr__(self, "loss", Loss.parse(self.loss))
        for key, v in (("eps", self.eps), ("eps_start", self.eps_start)):
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(key, f"must be a positive number, got {v!r}")
            if not MIN_EPS <= v <= MAX_EPS:
                raise InputError(key, f"{v:g} rad/s is outside the supported smoothing widths {MIN_EPS:g} to "
                                 f"{MAX_EPS:g} rad/s (sgn(w) -> tanh(w/EPS): a wider one is no sign at all, a "
                                 f"narrower one a discontinuity RK4 cannot resolve)")
        if self.eps_start < self.eps:
            object.__setattr__(self, "eps_start", float(self.eps))
        if self.interval is not None:
            if not (isinstance(self.interval, (int, float)) and math.isfinite(self.interval) and self.interval > 0):
                raise InputError("interval", f"must be a positive time in seconds, got {self.interval!r}")
            if self.shooting != Shooting.MULTIPLE:
                raise InputError("interval", "sets the node spacing of --shooting multiple; it contradicts "
                                 "single shooting")
        if self.substeps is not None:
            if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) \
                    or not 1 <= self.substeps <= 1000:
                raise InputError("substeps", f"must be an integer from 1 to 1000, got {self.substeps!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise InputError("max_iter", f"must be a positive integer, got {self.max_iter!r}")
        if self.method != Method.OUTPUT_ERROR:
            if self.shooting == Shooting.MULTIPLE:
                raise InputError("shooting", f"multiple shooting is an output-error transcription; it "
                                 f"contradicts --method {self.method.value}")
            if self.initial:
                raise InputError("initial", f"initial values are for the output-error iteration; "
                                 f"--method {self.method.value} is a linear regression and takes none")

    @property
    def node_interval(self) -> float:
        return DEFAULT_INTERVAL if self.interval is None else float(self.interval)

    def parameter_setup(self, names) -> ParameterSetup:
        """Check ``fix``/``bounds``/``initial`` against the model's parameter names and each other."""
        names = tuple(names)
        for kind, given in (("--fix", self.fix), ("--bounds", self.bounds), ("--initial", self.initial)):
            for k in given:
                if k not in names:
                    raise InputError(k, f"unknown parameter in {kind}; expected one of {', '.join(names)}")
        fix = {k: float(v) for k, v in self.fix.items()}
        initial = {k: float(v) for k, v in self.initial.items()}
        from workbench.identification.specs import check_servo_parameter

        for kind, given in (("fix", fix), ("initial", initial)):
            for k, v in given.items():  # the physical limits of (157): a1 > 0, a2 >= 0, caps
                check_servo_parameter(k, v, f"{kind} {k}")
        both = [k for k in names if k in fix and k in initial]
        if both:
            k = both[0]
            raise InputError(k, f"both --fix {k}={fix[k]:g} and --initial {k}={initial[k]:g}: a fixed parameter "
                             f"has no initial value; give one of them")
        lo = np.array([self.bounds.get(n, (-np.inf, np.inf))[0] for n in names], float)
        hi = np.array([self.bounds.get(n, (-np.inf, np.inf))[1] for n in names], float)
        for i, n in enumerate(names):
            if not lo[i] < hi[i]:
                raise InputError(n, f"bounds {self.bounds[n]}: the lower bound must be below the upper bound")
        for kind, given in (("fixed", fix), ("initial", initial)):
            for n, v in given.items():
                i = names.index(n)
                if not lo[i] <= v <= hi[i]:
                    raise InputError(n, f"{kind} value {v:g} lies outside its bounds {tuple(self.bounds[n])}")
        if len(fix) == len(names):
            raise InputError("fix", "every parameter is fixed: nothing to identify")
        return ParameterSetup(names, fix, dict(self.bounds), initial, lo, hi)

    def to_dict(self) -> dict:
        return {"method": self.method.value, "shooting": self.shooting.value, "loss": str(self.loss),
                "epsilon": self.eps, "epsilon_start": self.eps_start}
