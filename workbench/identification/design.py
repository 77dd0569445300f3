"""D-optimal experiment design for the servo (157) and the WMR (156).

A single experiment of ``duration`` seconds from rest, sampled by a camera at ``rate`` Hz, with a
piecewise-constant input of ``segments`` levels (each held over a whole number of camera frames,
``|U| <= u_max``, zero-order held like the data).  The Fisher information of the parameters at the
prior ``p`` for white camera noise of standard deviation ``sigma_c`` per channel is

    F = sum_k  S_k^T diag(1/sigma_c^2) S_k,      S_k = d y_k / d [p; q]

(``q``: the nuisance initial angle or pose), from CasADi's exact sensitivities of the RK4
simulation of :mod:`.simulate`.  The design maximises ``log det`` of the Schur complement of the
nuisance block, for the relative parameters ``p / |p_prior|`` (D-optimality, invariant to that
scaling; a prior value 0 is scaled by 1), by IPOPT over the levels (limited-memory Hessian; up to
``starts`` deterministic starts, stopping at the first that converges to a feasible design).  The
design is D-optimal under a cap on the predicted correlations (``|corr_ij| <= max_correlation``,
default 0.85, as nonlinear constraints): unconstrained, a D-optimal 15 s servo experiment holds
long constant levels whose ramps fix a1/a2 very precisely but leave corr(a1, a2) at 0.998.

**The design model** (:func:`design_model`) smooths ``sgn(omega)`` of (157) by
``tanh(omega/eps)`` and integrates by RK4 substeps of length ``h``, chosen together so that the
substeps *resolve* the smoothing band: at a level reversal the speed crosses the band
``|omega| < eps`` at a rate of up to ``2 a1 u_max``, i.e. in ``eps / (a1 u_max)`` seconds, and this
must span at least :data:`CROSSING_SUBSTEPS` substeps.  A band crossed inside one substep makes the
discrete Fisher information a rippled function of the levels (where the speed lands in the band
within a substep moves with every level): the line search and the limited-memory Hessian then see
noise, and IPOPT does not converge (the former 5 ms substep with eps = 0.05 rad/s crossed the band
in about 0.15 ms: the defaults ended at ``Maximum_Iterations_Exceeded`` after 150 iterations and had
not converged 180 iterations later; now ``Solve_Succeeded`` after 126, see docs/identification.md
§7a).  The design model is a smooth surrogate for choosing the levels only: every reported number
is the identification's own model, and the correlation cap binds on the design model's
correlations (the predicted ones can differ slightly).  Every level obeys ``|U| >= 0.1 u_max`` (:data:`MIN_LEVEL`): with
Table 4's negative a3 the smoothed rest state is unstable and a level near zero lets the optimiser
exploit that unphysical exponential sensitivity.

**Predicted** standard errors and the **criterion** are those of the identification itself at the
prior (:func:`predict`): ``sqrt(diag((J^T J)^-1))`` of its own model (sign smoothed over 1e-3 rad/s,
refined grids, nuisances included) and ``log det`` of the nuisance-reduced information of the
relative parameters, for the design and for the baseline.

The baseline is the thesis's step pair of the same total length: two experiments of
``duration/2``, the input off for the first third and then +0.5 V / -0.5 V (servo, Table 1) or
IC#4 (0.5, 0.5) / IC#5 (0.5, -0.5) (WMR, Tables 6, 7), clipped to ``u_max``.

**Bounds** (:class:`DesignOptions`, each an :class:`~workbench.errors.InputError` naming the option
field, before anything is built): ``duration``, ``rate`` positive and finite; at most
:data:`MAX_DESIGN_SAMPLES` camera samples and :data:`MAX_DESIGN_STEPS` RK4 substeps of the design
model (its memory, about :data:`BYTES_PER_STEP` per substep, is estimated in the message);
``0 < u_max <= MAX_INPUT`` (100 V, the identification data's input cap); ``MIN_NOISE <= noise <=
MAX_NOISE``; ``0 < max_correlation <= 1``; integers ``1 <= segments <= samples - 1``,
``1 <= starts <= MAX_STARTS``, ``1 <= max_iter <= MAX_ITER``; the prior within the physical limits
of (157) (:class:`~workbench.identification.specs.ServoLimits`: a1 > 0, a2 >= 0, finite, capped).

**Interruption**: SIGINT and SIGTERM (the CLI turns SIGTERM into :class:`KeyboardInterrupt`) stop
IPOPT through CasADi's interrupt check; a start that IPOPT ended with ``User_Requested_Stop`` is
never taken as a result: :func:`design_experiment` raises :class:`KeyboardInterrupt`.
"""

from __future__ import annotations

import contextlib
import enum
import io
import math
import sys
import time
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from workbench.errors import InputError
from workbench.identification.data import MAX_INPUT
from workbench.identification.experiments import DEFAULT_PARAMETERS, Schedule
from workbench.identification.simulate import SPECS, nuisance_names, trajectory_function
from workbench.identification.specs import check_servo_parameter, finite_number
from workbench.identification.synthetic import MAX_NOISE
from workbench.interrupts import StopRequest
from workbench.run_warnings import RunWarning, WarningCode

DESIGN_EPS_MIN = 0.05    # rad/s: narrowest sign smoothing of the design model
DESIGN_SUBSTEP = 0.005   # s: longest RK4 substep of the design model
RESOLUTION = 0.6         # eps >= RESOLUTION a1 u_max h: a substep at full input moves omega < 2 eps
MAX_DESIGN_SAMPLES = 20_000
MAX_DESIGN_STEPS = 15_000     # RK4 substeps of one design-model simulation (the defaults: 3000)
BYTES_PER_STEP = 200_000      # measured: peak 0.77 GB at the defaults (3000 substeps, expanded problem)
MAX_STARTS = 20
MAX_ITER = 10_000
MIN_NOISE = 1e-9         # rad or m: below it F = S^T S / sigma^2 overflows
MIN_LEVEL = 0.1          # |U| >= MIN_LEVEL u_max on every segment (see the module docstring)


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


def default_prior(model: str) -> dict:
    """The default prior: Table 4 (right motor) for the servo, Table 9 for the WMR."""
    return dict(DEFAULT_PARAMETERS["servo"]["right"] if model == "servo" else DEFAULT_PARAMETERS["wmr"])


@dataclass(frozen=True)
class DesignModel:
    """The design model's sign smoothing ``eps`` (rad/s) and RK4 substep ``h`` (s), per camera
    interval ``n_sub`` substeps (see the module docstring)."""

    eps: float
    n_sub: int
    h: float


def design_model(model: str, rate: float, u_max: float, prior: dict) -> DesignModel:
    """The substep ``h = 1 / (rate n_sub)`` with ``h <= DESIGN_SUBSTEP`` and ``h <= 0.25 / a2``
    (a stable, accurate RK4 step for the damping), then the smoothing
    ``eps = max(DESIGN_EPS_MIN, RESOLUTION a1 u_max h, 2 |a3| h)``: one substep at full input moves
    the speed by less than the band width ``2 eps`` (the substeps resolve the band, see the module
    docstring), and the smoothed Coulomb term's stiffness ``|a3| / eps`` stays below ``0.5 / h``."""
    p = {k: abs(float(v)) for k, v in prior.items()}
    names = SPECS[model].param_names
    a1 = max(p[n] for n in names if n.startswith("a1"))
    a2 = max(p[n] for n in names if n.startswith("a2"))
    a3 = max(p[n] for n in names if n.startswith("a3"))
    h_max = min(DESIGN_SUBSTEP, 0.25 / a2) if a2 > 0 else DESIGN_SUBSTEP
    n_sub = max(1, math.ceil(1.0 / (rate * h_max) - 1e-9))
    h = 1.0 / rate / n_sub
    eps = max(DESIGN_EPS_MIN, RESOLUTION * a1 * u_max * h, 2.0 * a3 * h)
    return DesignModel(float(eps), int(n_sub), float(h))


@dataclass(frozen=True)
class DesignOptions:
    """Settings of :func:`design_experiment` (see the module docstring for every bound).

    Errors name the field (``duration``, ``u_max``, ...); the CLI maps them to its flags.
    ``prior`` overrides the default prior (:func:`default_prior`) per parameter name.
    """

    model: str = "servo"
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
        if self.model not in SPECS:
            raise InputError("model", f"unknown model {self.model!r}; expected servo or wmr")
        _real("duration", self.duration)
        _real("rate", self.rate)
        _real("u_max", self.u_max, high=MAX_INPUT)
        _real("noise", self.noise, low=MIN_NOISE, low_open=False, high=MAX_NOISE)
        if self.noise_theta is not None:
            if self.model != "wmr":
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
                    raise InputError("prior", f"unknown {self.model} parameter {k!r}; expected {', '.join(names)}")
                check_servo_parameter(k, v, "prior")
        if self.model == "wmr" and self.geometry is None:
            raise InputError("geometry", "a WMR design needs the wheel radii and the axle length")
        if self.model == "servo" and self.geometry is not None:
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
    def design_model(self) -> DesignModel:
        return design_model(self.model, self.rate, self.u_max, self.prior_values)

    def to_dict(self) -> dict:
        """Every setting (the JSON's ``"settings"``), the prior in force and the design model."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "geometry":
                v = None if v is None else v.to_dict()
            elif f.name == "prior":
                v = self.prior_values
            out[f.name] = v
        m = self.design_model
        out.update(samples=self.samples, design_model={"eps": m.eps, "substep": m.h, "substeps_per_sample": m.n_sub},
                   min_level=MIN_LEVEL)
        return out


class SolverStatus(str, enum.Enum):
    """How an IPOPT start ended (the value is what JSON carries; ``ipopt_status`` keeps IPOPT's own)."""

    CONVERGED = "converged"               #: Solve_Succeeded
    ACCEPTABLE = "acceptable"             #: Solved_To_Acceptable_Level (IPOPT's acceptable tolerances)
    MAX_ITERATIONS = "max_iterations"     #: Maximum_Iterations_Exceeded
    INFEASIBLE = "infeasible"             #: Infeasible_Problem_Detected, restoration failed
    INTERRUPTED = "interrupted"           #: User_Requested_Stop (SIGINT/SIGTERM): never a result
    FAILED = "failed"                     #: any other end (numerical trouble, evaluation errors, ...)

    @property
    def converged(self) -> bool:
        return self in (SolverStatus.CONVERGED, SolverStatus.ACCEPTABLE)

    @classmethod
    def from_ipopt(cls, status: str) -> "SolverStatus":
        return {"Solve_Succeeded": cls.CONVERGED, "Solved_To_Acceptable_Level": cls.ACCEPTABLE,
                "Maximum_Iterations_Exceeded": cls.MAX_ITERATIONS,
                "Infeasible_Problem_Detected": cls.INFEASIBLE, "Restoration_Failed": cls.INFEASIBLE,
                "User_Requested_Stop": cls.INTERRUPTED}.get(str(status), cls.FAILED)


@dataclass(frozen=True)
class StartReport:
    """One IPOPT start: its status, IPOPT's own status string, iterations, the design model's
    ``log det`` at its end, its worst constraint value (``<= 1e-6``: feasible) and its time."""

    start: int
    status: SolverStatus
    ipopt_status: str
    iterations: int
    log_det: float
    max_constraint: float
    seconds: float

    @property
    def feasible(self) -> bool:
        return self.max_constraint <= 1e-6

    def to_dict(self) -> dict:
        return {"start": self.start, "status": self.status.value, "ipopt_status": self.ipopt_status,
                "iterations": self.iterations, "log_det": _finite_or_none(self.log_det),
                "max_constraint": _finite_or_none(self.max_constraint), "feasible": self.feasible,
                "seconds": round(self.seconds, 3)}


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class Prediction:
    """Predicted standard errors and correlation of the parameters for one experiment set."""

    names: tuple
    values: tuple
    std_error: dict
    correlation: tuple
    log_det: float

    @property
    def max_abs_correlation(self) -> float:
        c = np.array(self.correlation)
        off = np.abs(c[~np.eye(len(c), dtype=bool)])
        return float(off.max()) if off.size else 0.0

    def to_dict(self) -> dict:
        return {"names": list(self.names), "std_error": {n: _finite_or_none(v) for n, v in self.std_error.items()},
                "correlation": [list(r) for r in self.correlation]}

    def __repr__(self) -> str:
        from workbench.results import format_number

        se = ", ".join(f"{n} {format_number(self.std_error.get(n), '.3g')}" for n in self.names)
        return (f"Prediction: standard errors {se}; max |correlation| {self.max_abs_correlation:.3f}; "
                f"log det {format_number(self.log_det)}")


@dataclass(frozen=True)
class DesignResult:
    """The designed schedule, its prediction and the baseline's, and how the optimiser ended:
    every start (:class:`StartReport`) and the one whose levels were kept (``chosen``)."""

    schedule: Schedule
    predicted: Prediction
    baseline: Prediction
    baseline_experiments: tuple
    options: DesignOptions
    starts: tuple
    chosen: int

    @property
    def status(self) -> SolverStatus:
        """The overall status: that of the start whose levels were kept."""
        return self.starts[self.chosen].status

    def _rows(self) -> list:
        from workbench.results import format_number as f

        o, s = self.options, self.starts[self.chosen]
        rows = [("model", o.model), ("status", f"{self.status.value} ({s.ipopt_status}, {s.iterations} iterations; "
                                               f"start {s.start + 1} of {len(self.starts)})"),
                ("schedule", f"{len(self.schedule.levels)} levels over {self.schedule.duration:g} s, "
                             f"|U| ≤ {o.u_max:g} V, {o.rate:g} Hz"),
                ("log det (design / baseline)", f"{f(self.predicted.log_det)} / {f(self.baseline.log_det)}"),
                ("max |correlation| (design / baseline)", f"{self.predicted.max_abs_correlation:.3f} / "
                                                          f"{self.baseline.max_abs_correlation:.3f}")]
        rows += [(f"std error {n} (design / baseline)", f"{f(self.predicted.std_error.get(n), '.3g')} / "
                                                        f"{f(self.baseline.std_error.get(n), '.3g')}")
                 for n in self.predicted.names]
        return rows

    def __repr__(self) -> str:
        from workbench.results import text_summary

        rows = self._rows()
        return text_summary(f"DesignResult {rows[0][1]}: {rows[1][1]}", [f"{k}: {v}" for k, v in rows[2:]]
                            + [f"{len(self.warnings)} warning(s); schedule.rows(), to_dict()"])

    def _repr_html_(self) -> str:
        from workbench.results import html_table

        return html_table(self._rows(), caption="designed experiment (D-optimal)")

    @property
    def solver_status(self) -> str:
        """IPOPT's own status string of the kept start."""
        return self.starts[self.chosen].ipopt_status

    @property
    def warnings(self) -> tuple:
        """A :data:`~workbench.run_warnings.WarningCode.SOLVER_NOT_CONVERGED` warning when the kept
        levels are not a converged optimum."""
        if self.status.converged:
            return ()
        s = self.starts[self.chosen]
        return (RunWarning(WarningCode.SOLVER_NOT_CONVERGED,
                           f"IPOPT did not converge on any of {len(self.starts)} start(s): the schedule is the "
                           f"end of start {s.start + 1} (JSON start {s.start}), feasible but not shown optimal "
                           f"({s.ipopt_status} after {s.iterations} iterations, max_iter {self.options.max_iter})"),)

    def to_dict(self) -> dict:
        """The ``--json`` document: schedule, predictions, the criterion, the solver, every setting
        and the warnings."""
        from workbench.run_warnings import warnings_document

        def pred(p):
            return {**p.to_dict(), "log_det": _finite_or_none(p.log_det)}

        crit = {"name": "log_det", "definition": "log det of the nuisance-reduced Fisher information of the relative "
                "parameters p/|p_prior| (identification model, sigma_c-weighted), per unit noise as given",
                "design": _finite_or_none(self.predicted.log_det), "baseline": _finite_or_none(self.baseline.log_det)}
        solver = {"status": self.status.value, "converged": self.status.converged, "ipopt_status": self.solver_status,
                  "iterations": self.starts[self.chosen].iterations, "chosen_start": self.starts[self.chosen].start,
                  "starts": [s.to_dict() for s in self.starts]}
        return {"schedule": self.schedule.rows(), "predicted": pred(self.predicted), "baseline": pred(self.baseline),
                "criterion": crit, "solver": solver, "settings": self.options.to_dict(),
                "warnings": warnings_document(self.warnings)}


def _prior(opts: DesignOptions) -> np.ndarray:
    truth = opts.prior_values
    return np.array([truth[k] for k in SPECS[opts.model].param_names], float)


def _scale(p: np.ndarray) -> np.ndarray:
    """The relative parameters' scale ``|p|`` (1 where the prior is 0)."""
    a = np.abs(p)
    return np.where(a > 0, a, 1.0)


def _sigmas(opts) -> np.ndarray:
    if opts.model == "servo":
        return np.array([opts.noise])
    return np.array([opts.noise, opts.noise, opts.noise if opts.noise_theta is None else opts.noise_theta])


def _geometry(opts):
    return opts.geometry.as_list() if opts.model == "wmr" else []


def _fisher_function(opts: DesignOptions, n: int):
    """``Fisher(U (nu, n), p, q) -> F`` for one experiment of ``n`` samples from rest."""
    output = "angle" if opts.model == "servo" else "pose"
    m = opts.design_model
    F = trajectory_function(opts.model, output, n, m.n_sub)
    spec = SPECS[opts.model]
    U = ca.MX.sym("U", spec.nu, n)
    p = ca.MX.sym("p", spec.np)
    q = ca.MX.sym("q", len(nuisance_names(opts.model, output)))
    _, S = F(p, q, _geometry(opts), m.eps, U, ca.DM.ones(1, n) / opts.rate)
    w = np.tile(1.0 / _sigmas(opts), n)
    Sw = S * ca.repmat(ca.DM(w), 1, S.shape[1])   # rows scaled by 1/sigma_c (S rows are sample-major)
    return ca.Function("fisher", [U, p, q], [Sw.T @ Sw])


def _chol(M, k):
    """Explicit Cholesky factor (list of rows) of a symmetric positive definite ``k x k`` MX."""
    L = [[0] * k for _ in range(k)]
    for j in range(k):
        s = M[j, j] - sum(L[j][m] ** 2 for m in range(j))
        L[j][j] = ca.sqrt(ca.fmax(s, 1e-300))
        for i in range(j + 1, k):
            L[i][j] = (M[i, j] - sum(L[i][m] * L[j][m] for m in range(j))) / L[j][j]
    return L


def _logdet_chol(M, k):
    """log det by the explicit Cholesky factorisation (differentiable, SX-expandable)."""
    L = _chol(M, k)
    return sum(2 * ca.log(L[j][j]) for j in range(k))


def _sym_inv(M, k):
    """Inverse of a symmetric positive definite ``k x k`` MX via its Cholesky factor."""
    L = _chol(M, k)
    Li = [[0] * k for _ in range(k)]
    for i in range(k):
        Li[i][i] = 1 / L[i][i]
        for j in range(i):
            Li[i][j] = -sum(L[i][m] * Li[m][j] for m in range(j, i)) / L[i][i]
    return ca.vertcat(*[ca.horzcat(*[sum(Li[m][i] * Li[m][j] for m in range(max(i, j), k)) for j in range(k)])
                        for i in range(k)])


def reduced_information(F: np.ndarray, k: int) -> np.ndarray:
    """Schur complement of the nuisance block: the parameters' information."""
    Fpp, Fpq, Fqq = F[:k, :k], F[:k, k:], F[k:, k:]
    if Fqq.size == 0:
        return Fpp
    return Fpp - Fpq @ np.linalg.solve(Fqq, Fpq.T)


def predict(opts: DesignOptions, experiments) -> Prediction:
    """Predicted standard errors of a set of experiments ``[(schedule, duration), ...]``, each from
    rest with its own nuisances, by the identification's own model (sign smoothed over 1e-3 rad/s,
    refined grids) and Jacobian: ``cov = (J^T J)^-1`` of the residuals weighted by ``1/sigma_c``."""
    from workbench.identification.data import Experiment
    from workbench.identification.fitting import accurate_grids, make_problem
    from workbench.identification.options import DEFAULT_EPS, EPS_START
    from workbench.identification.output_error import substeps_for

    p = _prior(opts)
    names = SPECS[opts.model].param_names
    k = len(names)
    output = "angle" if opts.model == "servo" else "pose"
    ny = 1 if opts.model == "servo" else 3
    exps = []
    for j, (e, dur) in enumerate(experiments):
        n = int(round(dur * opts.rate)) + 1
        t = np.arange(n) / opts.rate
        exps.append(Experiment(str(j), t, e.inputs(t), np.zeros((ny, n))))

    class _Data:  # the few Dataset fields make_problem reads
        model, experiments = opts.model, tuple(exps)
    _Data.output = output
    n_sub = substeps_for([e.dt for e in exps], p, opts.model, EPS_START)
    args = (_Data, opts.geometry, DEFAULT_EPS, n_sub, np.ones(k, bool), np.full(k, -np.inf), np.full(k, np.inf),
            1.0 / _sigmas(opts))
    prob = make_problem(*args, accurate_grids(make_problem(*args), p))
    nq = len(nuisance_names(opts.model, output))
    _, J = prob.residuals(p, [np.zeros(nq) for _ in exps])
    info = J.T @ J
    from workbench.identification.statistics import covariance

    n_rows = J.shape[0]
    dof = max(n_rows - J.shape[1], 1)
    cov = covariance(J, np.full(n_rows, np.sqrt(dof / n_rows)))[0][:k, :k]   # s^2 = 1; null directions: inf
    se = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, 1.0)
    np.fill_diagonal(corr, 1.0)
    red = reduced_information(info, k) * np.outer(_scale(p), _scale(p))
    sign, ld = np.linalg.slogdet(red)
    return Prediction(tuple(names), tuple(map(float, p)), {n: float(s) for n, s in zip(names, se)},
                      tuple(tuple(float(c) for c in row) for row in np.clip(corr, -1, 1)),
                      float(ld) if sign > 0 else -math.inf)


def baseline_experiments(opts: DesignOptions):
    """The thesis's +/-0.5 V step pair of the same total length (see the module docstring)."""
    from workbench.identification.experiments import EXPERIMENTS

    half = opts.duration / 2
    a = min(0.5, opts.u_max)
    pair = ("IC1", "IC2") if opts.model == "servo" else ("IC4", "IC5")
    out = []
    for name in pair:
        amps = tuple(np.clip(EXPERIMENTS[name].amplitudes, -a, a))
        on = half / 3
        out.append((Schedule(f"{name}-like", opts.model, (0.0, on, half), ((0.0,) * len(amps), amps)), half))
    return tuple(out)


def _segments(n: int, K: int) -> np.ndarray:
    """Segment of each sample: ``floor(k K / (n - 1))`` (the last sample repeats the last level)."""
    return np.minimum((np.arange(n) * K) // (n - 1), K - 1)


def design_solver(opts: DesignOptions, seg: np.ndarray):
    """IPOPT over the levels ``x[i + nu j] = L[i, j]`` (input ``i``, segment ``j``): minimise
    ``-log det`` of the design model's reduced information subject to the correlation cap and
    ``|L| >= MIN_LEVEL u_max``."""
    spec = SPECS[opts.model]
    n, K, nu, k = opts.samples, opts.segments, spec.nu, spec.np
    p = _prior(opts)
    Lv = ca.MX.sym("L", nu * K)
    L = ca.reshape(Lv, nu, K)
    U = L[:, [int(j) for j in seg]]                 # the held level of each sample (no K x n matrix)
    q = np.zeros(len(nuisance_names(opts.model, "angle" if opts.model == "servo" else "pose")))
    F = _fisher_function(opts, n)(U, p, q)
    D = ca.DM(np.r_[_scale(p), np.ones(q.size)])
    Fs = ca.diag(D) @ F @ ca.diag(D)
    Fpp, Fpq, Fqq = Fs[:k, :k], Fs[:k, k:], Fs[k:, k:]
    R = Fpp - Fpq @ _sym_inv(Fqq, q.size) @ Fpq.T if q.size else Fpp
    obj = -_logdet_chol(R, k)
    C = _sym_inv(R, k)
    rho2 = opts.max_correlation ** 2
    g = ca.vertcat(*[C[i, j] ** 2 / (C[i, i] * C[j, j]) - rho2 for i in range(k) for j in range(i + 1, k)],
                   MIN_LEVEL ** 2 - (Lv / opts.u_max) ** 2)
    return ca.nlpsol("design", "ipopt", {"x": Lv, "f": obj, "g": g},
                     {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                      "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": opts.max_iter,
                      "ipopt.tol": 1e-6, "show_eval_warnings": False, "expand": True})


#: what CasADi writes on Python's stderr when an interrupt ends IPOPT (the stop is reported once,
#: by the caller: the CLI's one line)
_CASADI_INTERRUPT_WARNING = 'WARNING("KeyboardInterruptException")'


@contextlib.contextmanager
def _without_casadis_interrupt_warning():
    """CasADi's output during the block (it writes through Python's ``sys.stderr``) passed on
    after it, less its warning line about the interrupt."""
    buffer = io.StringIO()
    try:
        with contextlib.redirect_stderr(buffer):
            yield
    finally:
        kept = [ln for ln in buffer.getvalue().splitlines(keepends=True) if _CASADI_INTERRUPT_WARNING not in ln]
        sys.stderr.write("".join(kept))


def design_experiment(opts: DesignOptions, progress=None) -> DesignResult:
    """See :func:`_design`.  SIGINT and SIGTERM raise :class:`KeyboardInterrupt` while it runs,
    even outside the CLI (:class:`workbench.interrupts.StopRequest`): CasADi ends IPOPT
    *normally* on the exception and swallows it, so the request's record is how an interrupted
    start is told from a finished one.

    ``progress(done, total, note)``, if given, is called as each IPOPT start begins and ends
    (``total`` = ``opts.starts``; the run stops at the first start that converges)."""
    with StopRequest().installed() as stop:
        result = _design(opts, stop, progress)
    if stop.requested:
        raise KeyboardInterrupt
    return result


def _design(opts: DesignOptions, stop: StopRequest, progress=None) -> DesignResult:
    """Maximise log det of the parameters' Fisher information over the input levels.

    Starts run in order until one converges (:class:`SolverStatus`) to a feasible design; if none
    does, the feasible end with the largest ``log det`` is kept and the result carries a
    ``solver_not_converged`` warning.  A start IPOPT ended because of SIGINT/SIGTERM raises
    :class:`KeyboardInterrupt` (an interrupted optimisation is never a result)."""
    spec = SPECS[opts.model]
    n, K, nu = opts.samples, opts.segments, spec.nu
    seg = _segments(n, K)
    solver = design_solver(opts, seg)
    reports, xs = [], []
    for s in range(opts.starts):
        if progress is not None:
            progress(s, opts.starts, f"IPOPT start {s + 1} of at most {opts.starts}")
        t0 = time.perf_counter()
        with _without_casadis_interrupt_warning():
            sol = solver(x0=_start(nu, K, opts.u_max, s), lbx=-opts.u_max, ubx=opts.u_max, lbg=-np.inf, ubg=0)
        stats = solver.stats()
        ipopt_status = str(stats.get("return_status", ""))
        status = SolverStatus.from_ipopt(ipopt_status)
        if stop.requested or status is SolverStatus.INTERRUPTED:
            raise KeyboardInterrupt   # never a result
        f = float(sol["f"])
        rep = StartReport(s, status, ipopt_status, int(stats.get("iter_count", 0)), -f if math.isfinite(f) else -math.inf,
                          float(np.max(np.asarray(sol["g"]), initial=-1.0)), time.perf_counter() - t0)
        reports.append(rep)
        xs.append(np.asarray(sol["x"]).ravel())
        if rep.status.converged and rep.feasible and math.isfinite(rep.log_det):
            break
    if progress is not None:
        progress(opts.starts, opts.starts, f"{len(reports)} start(s) run")
    usable = [i for i, r in enumerate(reports) if r.feasible and math.isfinite(r.log_det)]
    if not usable:
        raise InputError("max_correlation", f"no schedule of {K} segments found with every |correlation| <= "
                         f"{opts.max_correlation:g} at these prior parameters; allow more segments or a larger "
                         f"max_correlation")
    converged = [i for i in usable if reports[i].status.converged]
    chosen = converged[0] if converged else max(usable, key=lambda i: reports[i].log_det)
    levels = np.clip(xs[chosen].reshape((nu, K), order="F").T, -opts.u_max, opts.u_max)
    bounds = np.r_[[np.flatnonzero(seg == j)[0] for j in range(K)], n - 1] / opts.rate
    sched = Schedule("design", opts.model, tuple(map(float, bounds)), tuple(tuple(map(float, r)) for r in levels))
    pred = predict(opts, [(sched, opts.duration)])
    base = baseline_experiments(opts)
    return DesignResult(sched, pred, predict(opts, base), tuple(e for e, _ in base), opts, tuple(reports), chosen)


def _start(nu: int, K: int, u_max: float, s: int) -> np.ndarray:
    """Deterministic multi-level starts: alternating signs with several amplitudes."""
    amps = np.array([1.0, -0.35, 0.6, -0.8, 0.2, -0.5])
    j = np.arange(K)
    rows = []
    for i in range(nu):
        a = np.roll(amps, s + 2 * i)[j % amps.size] * (1 if (s + i) % 2 == 0 else -1)
        rows.append(0.9 * u_max * a)
    return np.column_stack(rows).T.ravel(order="F")


def parse_prior(text, model: str, key: str = "prior") -> dict | None:
    """``prior``: values in the model's order (``a1,a2,a3``), or a JSON result file
    (``identify --json`` / ``result.json``: ``{"parameters": {name: {"value": x} or x}}``), read by
    :func:`workbench.readers.read_json` (regular files only, size and depth capped).  Values must
    be JSON numbers (not booleans or strings); the physical limits are :class:`DesignOptions`'s."""
    if text is None:
        return None
    from workbench.readers import read_json

    names = SPECS[model].param_names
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


def write_schedule(schedule: Schedule, path) -> None:
    """The schedule as CSV (``t,U`` or ``t,U_R,U_L``), the last row ending it with the input off."""
    import pandas as pd

    from workbench.identification.experiments import SCHEDULE_COLUMNS
    from workbench.io import atomic_write_csv

    cols = ("t",) + SCHEDULE_COLUMNS[schedule.model]
    atomic_write_csv(path, pd.DataFrame(schedule.rows(), columns=list(cols)))
