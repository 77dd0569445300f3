"""Covariance, confidence intervals, identifiability diagnostics and goodness of fit.

With the weighted residual ``r`` and its Jacobian ``J`` with respect to the free parameters
(nuisances included), the Gauss-Newton covariance is ``s^2 (J^T J)^+`` with
``s^2 = r^T r / (N - n)``.  The parameter block of it already accounts for the nuisances (the
initial angles/poses).  Correlations come from that block; the condition number is that of the
nuisance-reduced Jacobian with columns scaled by the parameter values (a dimensionless,
relative sensitivity).  Standard errors assume white residuals (see the residual
autocorrelation plot of ``--report``).

With Huber's loss the covariance is the M-estimator sandwich
``(J^T D J)^-1 (J^T diag(psi^2) J) (J^T D J)^-1 * N/(N - n)`` on the standardised residuals
``u`` (``psi(u) = clip(u, -delta, delta)``, ``D = diag(|u| <= delta)``) -- Huber (1981), Sec. 7.6.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

CORRELATION_LIMIT = 0.99
RELATIVE_SE_LIMIT = 0.5
SAMPLES_PER_TIME_CONSTANT = 5.0
WELL_DETERMINED = 0.1  # relative standard error below which a correlated pair is still 'determined'


def covariance(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, int]:
    """Gauss-Newton covariance ``s^2 (J^T J)^+`` and the degrees of freedom.

    Directions of ``J``'s numerical null space get an infinite variance.
    """
    n, k = J.shape
    dof = max(n - k, 1)
    s2 = float(r @ r) / dof
    if not (np.all(np.isfinite(J)) and np.isfinite(s2)):
        return np.full((k, k), np.inf), dof
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    tol = (sv.max() if sv.size else 0.0) * max(n, k) * np.finfo(float).eps
    good = sv > tol
    cov = (Vt[good].T / sv[good] ** 2) @ Vt[good]
    if (~good).any():
        null = np.abs(Vt[~good]).max(0) > 1e-8
        cov[np.diag_indices(k)] = np.where(null, np.inf, np.diag(cov))
    return s2 * cov, dof


def _pinv_sym(A: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh((A + A.T) / 2)
    tol = max(float(np.max(np.abs(w), initial=0.0)), 1e-300) * A.shape[0] * np.finfo(float).eps * 10
    good = w > tol
    return (V[:, good] / w[good]) @ V[:, good].T


def huber_covariance(J: np.ndarray, u: np.ndarray, delta: float) -> tuple[np.ndarray, int]:
    """Sandwich covariance of Huber's M-estimate; ``J`` is the Jacobian of the standardised
    residual ``u`` (unit robust scale), so the result is in the parameters' units."""
    n, k = J.shape
    dof = max(n - k, 1)
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(u))):
        return np.full((k, k), np.inf), dof
    psi = np.clip(u, -delta, delta)
    inside = (np.abs(u) <= delta).astype(float)
    Ainv = _pinv_sym(J.T @ (inside[:, None] * J))
    B = J.T @ ((psi ** 2)[:, None] * J)
    cov = Ainv @ B @ Ainv * n / dof
    null = np.diag(Ainv) <= 0
    cov[np.diag_indices(k)] = np.where(null, np.inf, np.diag(cov))
    return cov, dof


def confidence(value: float, se: float, dof: int) -> tuple[float, float]:
    """Two-sided 95 % interval ``value +/- t_{0.975,dof} se``."""
    h = stats.t.ppf(0.975, dof) * se
    return (value - h, value + h)


def reduced_condition(Jp: np.ndarray, Jq: np.ndarray, values: np.ndarray) -> float:
    """Condition number of the parameter columns after projecting out the nuisance columns,
    each column scaled by its parameter's magnitude."""
    A = Jp * np.where(np.abs(values) > 0, np.abs(values), 1.0)
    if Jq.shape[1]:
        Q, _ = np.linalg.qr(Jq)
        A = A - Q @ (Q.T @ A)
    if A.shape[1] == 0:
        return 1.0
    sv = np.linalg.svd(A, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def correlation(cov: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov / np.outer(d, d)
    inf = ~np.isfinite(d)
    c = np.where(np.isfinite(c) & ~inf[:, None] & ~inf[None, :], c, 1.0)  # an unbounded direction: undetermined
    np.fill_diagonal(c, 1.0)
    return np.clip(c, -1.0, 1.0)


def _pct(x: float) -> str:
    return f"{100 * x:.3g}%" if np.isfinite(x) else "unbounded"


def _pair_message(a: str, b: str, r: float, rel_a: float, rel_b: float) -> str:
    base_a, _, wa = a.partition("_")
    base_b, _, wb = b.partition("_")
    errs = f"relative standard errors {_pct(rel_a)} and {_pct(rel_b)}"
    if max(rel_a, rel_b) < WELL_DETERMINED:
        return (f"{a} and {b} are strongly correlated (correlation {r:+.4f}): the data fix mainly a combination "
                f"of them, though each is still determined ({errs})")
    if {base_a, base_b} == {"a1", "a3"} and wa == wb:
        return (f"{a} and {b} cannot be separated from these experiments (correlation {r:+.4f}, {errs}): steps "
                f"of one input amplitude only fix a1*|U| - a3*sgn(omega); add inputs of other amplitudes")
    return (f"{a} and {b} are strongly correlated (correlation {r:+.4f}, {errs}): these experiments determine "
            f"mainly a combination of them; add experiments that excite them differently")


def warnings_for(names, values, se, corr, dt: float, method: str, at_bounds=()) -> list[str]:
    """The identifiability warnings described in the issue (correlation, relative error,
    camera rate against 1/a2, estimates on a bound)."""
    out = []
    names = list(names)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = [abs(s) / abs(v) if v != 0 else np.inf for v, s in zip(values, se)]
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(corr[i, j]) > CORRELATION_LIMIT:
                out.append(_pair_message(names[i], names[j], corr[i, j], rel[i], rel[j]))
    for n, v, s in zip(names, values, se):
        rel = abs(s) / abs(v) if v != 0 else np.inf
        if not np.isfinite(s) or rel > RELATIVE_SE_LIMIT:
            shown = f"{100 * rel:.0f}%" if np.isfinite(rel) else "unbounded"
            out.append(f"{n}: relative standard error {shown} (> {100 * RELATIVE_SE_LIMIT:.0f}%): "
                       f"not determined by these experiments")
    for n, v in zip(names, values):
        if n.split("_")[0] != "a2":
            continue
        if v <= 0:
            out.append(f"{n} = {v:.4g} <= 0: no stable time constant 1/{n}; the model or the data are inadequate")
            continue
        tau = 1.0 / v
        if tau < SAMPLES_PER_TIME_CONSTANT * dt:
            extra = (" and the central differences of the equation-error method smear every transient, "
                     "biasing it") if method != "output-error" else ""
            out.append(f"camera rate {1 / dt:.3g} Hz (sample time {dt:.3g} s) is too slow for the fitted time "
                       f"constant 1/{n} = {tau:.3g} s ({tau / dt:.2g} samples per time constant, fewer than "
                       f"{SAMPLES_PER_TIME_CONSTANT:g}): {n} rests on the few samples of each transient{extra}")
    for n in at_bounds:
        out.append(f"{n} is on its bound: its standard error and interval ignore the bound")
    return out


def nrmse(y: np.ndarray, yhat: np.ndarray) -> float:
    """Normalised RMS error ``|y - yhat| / |y - mean(y)|`` (channel means removed row by row
    when ``y`` has several channels); 0 is a perfect fit, 1 no better than the mean."""
    y, yhat = np.atleast_2d(y), np.atleast_2d(yhat)
    den = float(np.sqrt(np.sum((y - y.mean(axis=1, keepdims=True)) ** 2)))
    e = float(np.sqrt(np.sum((y - yhat) ** 2)))
    return e / den if den > 0 else (0.0 if e == 0 else float("inf"))
