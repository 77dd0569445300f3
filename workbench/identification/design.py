"""D-optimal experiment design for the servo (157) and the WMR (156).

A single experiment of ``duration`` seconds from rest, sampled by a camera at ``rate`` Hz, with a
piecewise-constant input of ``segments`` levels (each held over a whole number of camera frames,
``|U| <= u_max``, zero-order held like the data).  The Fisher information of the parameters at the
prior ``p`` for white camera noise of standard deviation ``sigma_c`` per channel is

    F = sum_k  S_k^T diag(1/sigma_c^2) S_k,      S_k = d y_k / d [p; q]

(``q``: the nuisance initial angle or pose), from CasADi's exact sensitivities of the RK4
simulation of :mod:`.simulate`.  The design maximises ``log det`` of the Schur complement of the
nuisance block, for the relative parameters ``p / |p_prior|`` (D-optimality, invariant to that
scaling), by IPOPT over the levels (limited-memory Hessian; several deterministic starts, the
best kept).  Predicted standard errors are ``sqrt(diag(F^-1))`` of the parameter block.

The baseline is the thesis's step pair of the same total length: two experiments of
``duration/2``, the input off for the first third and then +0.5 V / -0.5 V (servo, Table 1) or
IC#4 (0.5, 0.5) / IC#5 (0.5, -0.5) (WMR, Tables 6, 7), clipped to ``u_max``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.errors import InputError
from workbench.identification.experiments import Schedule
from workbench.identification.simulate import SPECS, nuisance_names, trajectory_function
from workbench.identification.synthetic import true_parameters

DESIGN_EPS = 0.05        # rad/s: sign smoothing of the design model (sensitivities only)
DESIGN_SUBSTEP = 0.01    # s: RK4 substep of the design model
MAX_DESIGN_SAMPLES = 20_000


@dataclass(frozen=True)
class DesignOptions:
    """Settings of :func:`design_experiment` (see the module docstring)."""

    model: str = "servo"
    duration: float = 15.0
    rate: float = 25.0
    u_max: float = 1.0
    noise: float = 0.01
    noise_theta: float | None = None
    prior: dict | None = None
    segments: int = 15
    geometry: object = None
    starts: int = 2
    max_iter: int = 150

    def __post_init__(self):
        if self.model not in SPECS:
            raise InputError("model", f"unknown model {self.model!r}; expected servo or wmr")
        for key, v in (("--duration", self.duration), ("--rate", self.rate), ("--u-max", self.u_max),
                       ("--noise", self.noise)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(key, f"must be a positive number, got {v!r}")
        if self.noise_theta is not None and not (math.isfinite(self.noise_theta) and self.noise_theta > 0):
            raise InputError("--noise-theta", f"must be a positive number, got {self.noise_theta!r}")
        if isinstance(self.segments, bool) or not isinstance(self.segments, int) or self.segments < 1:
            raise InputError("--segments", f"must be a positive integer, got {self.segments!r}")
        n = self.samples
        if n > MAX_DESIGN_SAMPLES:
            raise InputError("--duration", f"{self.duration:g} s at {self.rate:g} Hz is {n} samples; at most "
                             f"{MAX_DESIGN_SAMPLES} are supported")
        if n < 10:
            raise InputError("--duration", f"{self.duration:g} s at {self.rate:g} Hz gives {n} samples; at least 10")
        if self.segments > n - 1:
            raise InputError("--segments", f"{self.segments} segments need at least one camera frame each; "
                             f"{self.duration:g} s at {self.rate:g} Hz has {n - 1} frames")
        if self.model == "wmr" and self.geometry is None:
            raise InputError("geometry", "a WMR design needs --wheel-radius and --axle-length (or --geometry)")

    @property
    def samples(self) -> int:
        return int(round(self.duration * self.rate)) + 1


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
        return {"names": list(self.names), "std_error": dict(self.std_error),
                "correlation": [list(r) for r in self.correlation]}


@dataclass(frozen=True)
class DesignResult:
    """The designed schedule, its prediction and the baseline's."""

    schedule: Schedule
    predicted: Prediction
    baseline: Prediction
    baseline_experiments: tuple
    options: DesignOptions
    solver_status: str

    def to_dict(self) -> dict:
        return {"schedule": self.schedule.rows(), "predicted": self.predicted.to_dict(),
                "baseline": self.baseline.to_dict()}


def _prior(opts: DesignOptions) -> np.ndarray:
    truth = true_parameters(opts.model, opts.prior)
    return np.array([truth[k] for k in SPECS[opts.model].param_names], float)


def _sigmas(opts) -> np.ndarray:
    if opts.model == "servo":
        return np.array([opts.noise])
    return np.array([opts.noise, opts.noise, opts.noise if opts.noise_theta is None else opts.noise_theta])


def _geometry(opts):
    return opts.geometry.as_list() if opts.model == "wmr" else []


def _fisher_function(opts: DesignOptions, n: int):
    """``Fisher(U (nu, n), p, q) -> F`` for one experiment of ``n`` samples from rest."""
    output = "angle" if opts.model == "servo" else "pose"
    n_sub = max(1, math.ceil(1.0 / opts.rate / DESIGN_SUBSTEP))
    F = trajectory_function(opts.model, output, n, n_sub, smooth=False)
    spec = SPECS[opts.model]
    U = ca.MX.sym("U", spec.nu, n)
    p = ca.MX.sym("p", spec.np)
    q = ca.MX.sym("q", len(nuisance_names(opts.model, output)))
    _, S = F(p, q, _geometry(opts), DESIGN_EPS, U, ca.DM.ones(1, n) / opts.rate)
    w = np.tile(1.0 / _sigmas(opts), n)
    Sw = S * ca.repmat(ca.DM(w), 1, S.shape[1])   # rows scaled by 1/sigma_c (S rows are sample-major)
    return ca.Function("fisher", [U, p, q], [Sw.T @ Sw])


def _logdet_chol(M, k):
    """log det of a symmetric positive definite ``k x k`` MX by an explicit Cholesky factorisation."""
    L = [[None] * k for _ in range(k)]
    out = 0
    for j in range(k):
        s = M[j, j] - sum(L[j][m] ** 2 for m in range(j))
        L[j][j] = ca.sqrt(ca.fmax(s, 1e-300))
        out += 2 * ca.log(L[j][j])
        for i in range(j + 1, k):
            L[i][j] = (M[i, j] - sum(L[i][m] * L[j][m] for m in range(j))) / L[j][j]
    return out


def reduced_information(F: np.ndarray, k: int) -> np.ndarray:
    """Schur complement of the nuisance block: the parameters' information."""
    Fpp, Fpq, Fqq = F[:k, :k], F[:k, k:], F[k:, k:]
    if Fqq.size == 0:
        return Fpp
    return Fpp - Fpq @ np.linalg.solve(Fqq, Fpq.T)


def predict(opts: DesignOptions, experiments) -> Prediction:
    """Predicted standard errors of one set of experiments (:class:`Schedule` or ``ExperimentDef``
    with a duration), each from rest, nuisances fitted per experiment."""
    p = _prior(opts)
    names = SPECS[opts.model].param_names
    k = len(names)
    info = np.zeros((k, k))
    for e, dur in experiments:
        n = int(round(dur * opts.rate)) + 1
        t = np.arange(n) / opts.rate
        u = e.inputs(t)
        q = np.zeros(len(nuisance_names(opts.model, "angle" if opts.model == "servo" else "pose")))
        F = np.asarray(_fisher_function(opts, n)(u, p, q))
        info += reduced_information(F, k)
    cov = np.linalg.pinv(info)
    se = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, 1.0)
    np.fill_diagonal(corr, 1.0)
    scaled = info * np.outer(np.abs(p), np.abs(p))
    sign, ld = np.linalg.slogdet(scaled)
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


def _segment_matrix(n: int, K: int) -> np.ndarray:
    """One-hot (K, n): sample k belongs to segment floor(k K / (n - 1)) (the last sample repeats)."""
    seg = np.minimum((np.arange(n) * K) // (n - 1), K - 1)
    S = np.zeros((K, n))
    S[seg, np.arange(n)] = 1.0
    return S, seg


def design_experiment(opts: DesignOptions) -> DesignResult:
    """Maximise log det of the parameters' Fisher information over the input levels."""
    spec = SPECS[opts.model]
    n, K, nu, k = opts.samples, opts.segments, spec.nu, spec.np
    p = _prior(opts)
    Smat, seg = _segment_matrix(n, K)
    Lv = ca.MX.sym("L", nu * K)
    L = ca.reshape(Lv, nu, K)
    U = L @ ca.DM(Smat)
    q = np.zeros(len(nuisance_names(opts.model, "angle" if opts.model == "servo" else "pose")))
    F = _fisher_function(opts, n)(U, p, q)
    D = ca.DM(np.r_[np.abs(p), np.ones(q.size)])
    Fs = ca.diag(D) @ F @ ca.diag(D)
    Fpp, Fpq, Fqq = Fs[:k, :k], Fs[:k, k:], Fs[k:, k:]
    R = Fpp - Fpq @ ca.solve(Fqq, Fpq.T) if q.size else Fpp
    obj = -_logdet_chol(R, k)
    solver = ca.nlpsol("design", "ipopt", {"x": Lv, "f": obj},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": opts.max_iter,
                        "ipopt.tol": 1e-6, "show_eval_warnings": False, "expand": True})
    best = None
    for s in range(opts.starts):
        x0 = _start(nu, K, opts.u_max, s)
        sol = solver(x0=x0, lbx=-opts.u_max, ubx=opts.u_max)
        f = float(sol["f"])
        if np.isfinite(f) and (best is None or f < best[0]):
            best = (f, np.asarray(sol["x"]).ravel(), solver.stats().get("return_status", ""))
    if best is None:
        raise InputError("--prior", "the design problem could not be solved at these prior parameters")
    levels = np.clip(best[1].reshape((nu, K), order="F").T, -opts.u_max, opts.u_max)  # x[i + nu j] = L[i, j]
    bounds = np.r_[[np.flatnonzero(seg == j)[0] for j in range(K)], n - 1] / opts.rate
    sched = Schedule("design", opts.model, tuple(map(float, bounds)), tuple(tuple(map(float, r)) for r in levels))
    pred = predict(opts, [(sched, opts.duration)])
    base = baseline_experiments(opts)
    return DesignResult(sched, pred, predict(opts, base), tuple(e for e, _ in base), opts, str(best[2]))


def _start(nu: int, K: int, u_max: float, s: int) -> np.ndarray:
    """Deterministic multi-level starts: alternating signs with several amplitudes."""
    amps = np.array([1.0, -0.35, 0.6, -0.8, 0.2, -0.5])
    j = np.arange(K)
    rows = []
    for i in range(nu):
        a = np.roll(amps, s + 2 * i)[j % amps.size] * (1 if (s + i) % 2 == 0 else -1)
        rows.append(0.9 * u_max * a)
    return np.column_stack(rows).T.ravel(order="F")
