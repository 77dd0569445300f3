"""The Fisher information of a design and the predicted standard errors of the identification.

For white camera noise of standard deviation ``sigma_c`` per channel, the information of the
parameters at the prior ``p`` is

    F = sum_k  S_k^T diag(1/sigma_c^2) S_k,      S_k = d y_k / d [p; q]

(``q``: the nuisance initial angle or pose), from CasADi's exact sensitivities of the RK4
simulation of :mod:`..simulate` (:func:`fisher_function`, on the design model of :mod:`.model`).
The design maximises ``log det`` of the Schur complement of the nuisance block
(:func:`reduced_information`) for the relative parameters ``p / |p_prior|`` (:func:`relative_scale`;
D-optimality, invariant to that scaling; a prior value 0 is scaled by 1), by the explicit Cholesky
factorisation of :func:`logdet_chol` and :func:`sym_inv` (differentiable, SX-expandable).

**Predicted** standard errors and the **criterion** are those of the identification itself at the
prior (:func:`predict`): ``sqrt(diag((J^T J)^-1))`` of its own model (sign smoothed over 1e-3 rad/s,
refined grids, nuisances included) and ``log det`` of the nuisance-reduced information of the
relative parameters, for the design and for the baseline.

The baseline (:func:`baseline_experiments`) is the thesis's step pair of the same total length:
two experiments of ``duration/2``, the input off for the first third and then +0.5 V / -0.5 V
(servo, Table 1) or IC#4 (0.5, 0.5) / IC#5 (0.5, -0.5) (WMR, Tables 6, 7), clipped to ``u_max``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from workbench.identification.design.options import DesignOptions
from workbench.identification.design.results import Prediction
from workbench.identification.experiments import Schedule
from workbench.identification.options import Model
from workbench.identification.simulate import SPECS, nuisance_names, trajectory_function


def relative_scale(p: np.ndarray) -> np.ndarray:
    """The relative parameters' scale ``|p|`` (1 where the prior is 0)."""
    a = np.abs(p)
    return np.where(a > 0, a, 1.0)


def fisher_function(opts: DesignOptions, n: int):
    """``Fisher(U (nu, n), p, q) -> F`` for one experiment of ``n`` samples from rest."""
    m = opts.design_model
    F = trajectory_function(opts.model, opts.output, n, m.n_sub)
    spec = SPECS[opts.model]
    U = ca.MX.sym("U", spec.nu, n)
    p = ca.MX.sym("p", spec.np)
    q = ca.MX.sym("q", len(nuisance_names(opts.model, opts.output)))
    _, S = F(p, q, opts.geometry_values, m.eps, U, ca.DM.ones(1, n) / opts.rate)
    w = np.tile(1.0 / opts.sigmas, n)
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


def logdet_chol(M, k):
    """log det by the explicit Cholesky factorisation (differentiable, SX-expandable)."""
    L = _chol(M, k)
    return sum(2 * ca.log(L[j][j]) for j in range(k))


def sym_inv(M, k):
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
    from workbench.identification.data import Dataset, Experiment
    from workbench.identification.fitting import accurate_grids, make_problem
    from workbench.identification.options import DEFAULT_EPS, EPS_START
    from workbench.identification.output_error import substeps_for
    from workbench.identification.statistics import covariance

    p = opts.prior_vector
    spec = SPECS[opts.model]
    names = spec.param_names
    k = len(names)
    outputs = ("angle",) if opts.model is Model.SERVO else ("x", "y", "theta")
    exps = []
    for j, (e, dur) in enumerate(experiments):
        n = int(round(dur * opts.rate)) + 1
        t = np.arange(n) / opts.rate
        exps.append(Experiment(str(j), t, e.inputs(t), np.zeros((len(outputs), n))))
    data = Dataset(opts.model, opts.output, spec.input_names, outputs, tuple(exps))
    n_sub = substeps_for([e.dt for e in exps], p, opts.model, EPS_START)
    args = (data, opts.geometry, DEFAULT_EPS, n_sub, np.ones(k, bool), np.full(k, -np.inf), np.full(k, np.inf),
            1.0 / opts.sigmas)
    prob = make_problem(*args, accurate_grids(make_problem(*args), p))
    nq = len(nuisance_names(opts.model, opts.output))
    _, J = prob.residuals(p, [np.zeros(nq) for _ in exps])
    info = J.T @ J
    n_rows = J.shape[0]
    dof = max(n_rows - J.shape[1], 1)
    cov = covariance(J, np.full(n_rows, np.sqrt(dof / n_rows)))[0][:k, :k]   # s^2 = 1; null directions: inf
    se = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, 1.0)
    np.fill_diagonal(corr, 1.0)
    red = reduced_information(info, k) * np.outer(relative_scale(p), relative_scale(p))
    sign, ld = np.linalg.slogdet(red)
    return Prediction(tuple(names), tuple(map(float, p)), {n: float(s) for n, s in zip(names, se)},
                      tuple(tuple(float(c) for c in row) for row in np.clip(corr, -1, 1)),
                      float(ld) if sign > 0 else -math.inf)


def baseline_experiments(opts: DesignOptions):
    """The thesis's +/-0.5 V step pair of the same total length (see the module docstring)."""
    from workbench.identification.experiments import EXPERIMENTS

    half = opts.duration / 2
    a = min(0.5, opts.u_max)
    pair = ("IC1", "IC2") if opts.model is Model.SERVO else ("IC4", "IC5")
    out = []
    for name in pair:
        amps = tuple(np.clip(EXPERIMENTS[name].amplitudes, -a, a))
        on = half / 3
        out.append((Schedule(f"{name}-like", opts.model, (0.0, on, half), ((0.0,) * len(amps), amps)), half))
    return tuple(out)
