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
best kept).  The design is D-optimal under a cap on the predicted correlations (``|corr_ij| <= max_correlation``,
default 0.85, as nonlinear constraints): unconstrained, a D-optimal 15 s servo experiment holds
long constant levels whose ramps fix a1/a2 very precisely but leave corr(a1, a2) at 0.998.  The
design model uses the exact sign (the smoothed sign lets the optimiser exploit the smoothed,
unstable rest state of Table 4's negative a3).  Predicted standard errors are those the
identification itself would report: ``sqrt(diag((J^T J)^-1))`` of its own model (sign smoothed over
1e-3 rad/s, refined grids, nuisances included) at the prior (:func:`predict`).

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
DESIGN_SUBSTEP = 0.005   # s: RK4 substep of the design model
MAX_DESIGN_SAMPLES = 20_000
MIN_LEVEL = 0.1          # |U| >= MIN_LEVEL u_max on every segment (see the module docstring)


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
    segments: int = 75
    max_correlation: float = 0.85
    geometry: object = None
    starts: int = 3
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
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise InputError("--max-iter", f"must be a positive integer, got {self.max_iter!r}")
        if not (isinstance(self.max_correlation, (int, float)) and 0 < self.max_correlation <= 1):
            raise InputError("--max-correlation", f"must be in (0, 1], got {self.max_correlation!r}")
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
    F = trajectory_function(opts.model, output, n, n_sub)
    spec = SPECS[opts.model]
    U = ca.MX.sym("U", spec.nu, n)
    p = ca.MX.sym("p", spec.np)
    q = ca.MX.sym("q", len(nuisance_names(opts.model, output)))
    _, S = F(p, q, _geometry(opts), DESIGN_EPS, U, ca.DM.ones(1, n) / opts.rate)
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
    red = reduced_information(info, k) * np.outer(np.abs(p), np.abs(p))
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
    R = Fpp - Fpq @ _sym_inv(Fqq, q.size) @ Fpq.T if q.size else Fpp
    obj = -_logdet_chol(R, k)
    C = _sym_inv(R, k)
    g = ca.vertcat(*[C[i, j] ** 2 / (C[i, i] * C[j, j]) - opts.max_correlation ** 2
                     for i in range(k) for j in range(i + 1, k)],
                   ((MIN_LEVEL * opts.u_max) ** 2 - Lv ** 2) / opts.u_max ** 2)
    solver = ca.nlpsol("design", "ipopt", {"x": Lv, "f": obj, "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": opts.max_iter,
                        "ipopt.tol": 1e-6, "show_eval_warnings": False, "expand": True})
    best = None
    for s in range(opts.starts):
        x0 = _start(nu, K, opts.u_max, s)
        sol = solver(x0=x0, lbx=-opts.u_max, ubx=opts.u_max, lbg=-np.inf, ubg=0)
        f = float(sol["f"])
        feasible = float(np.max(np.asarray(sol["g"]), initial=-1.0)) <= 1e-6
        if np.isfinite(f) and feasible and (best is None or f < best[0]):
            best = (f, np.asarray(sol["x"]).ravel(), solver.stats().get("return_status", ""))
        if best is not None:
            break
    if best is None:
        raise InputError("--max-correlation", f"no schedule of {K} segments found with every |correlation| <= "
                         f"{opts.max_correlation:g} at these prior parameters; allow more segments or a larger "
                         f"--max-correlation")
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


def parse_prior(text, model: str) -> dict | None:
    """``--prior``: ``a1,a2,a3`` values in the model's order, or a JSON result file
    (``identify --json`` / ``result.json``)."""
    if text is None:
        return None
    names = SPECS[model].param_names
    parts = [x.strip() for x in str(text).split(",")]
    if len(parts) == len(names):
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            vals = None
        if vals is not None:
            if not all(math.isfinite(v) for v in vals):
                raise InputError("--prior", f"values must be finite, got {text!r}")
            return dict(zip(names, vals))
    import json
    from pathlib import Path

    path = Path(text)
    if not path.is_file():
        raise InputError("--prior", f"{text!r} is neither {len(names)} comma-separated values "
                         f"({','.join(names)}) nor an existing JSON file")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        params = doc["parameters"]
        out = {n: float(params[n]["value"] if isinstance(params[n], dict) else params[n]) for n in names}
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise InputError("--prior", f"{text}: not an identification result with {', '.join(names)} ({exc})") from None
    if not all(math.isfinite(v) for v in out.values()):
        raise InputError("--prior", f"{text}: parameter values must be finite")
    return out


def write_schedule(schedule: Schedule, path) -> None:
    """The schedule as CSV (``t,U`` or ``t,U_R,U_L``), the last row ending it with the input off."""
    import pandas as pd

    from workbench.identification.experiments import SCHEDULE_COLUMNS
    from workbench.io import atomic_write_csv

    cols = ("t",) + SCHEDULE_COLUMNS[schedule.model]
    atomic_write_csv(path, pd.DataFrame(schedule.rows(), columns=list(cols)))
