"""Equation-error identification: (157)-(161), and (162) with ERRATA 6.

Two variants (:class:`~.options.Method`):

* ``thesis`` -- the thesis's literal method.  Rows of (159) ``[U(t_k), -omega_k, -sgn(omega_k)]``
  with ``omega_k``, ``omegadot_k`` central differences of the measured angle at the interior
  samples (Section 4.4.1): ``(theta_{k+1} - theta_{k-1}) / 2h`` and
  ``(theta_{k+1} - 2 theta_k + theta_{k-1}) / h^2`` (their non-uniform-grid forms :func:`d1`,
  :func:`d2`); omega data: ``omegadot = D1(omega)``; the WMR: (162) with ERRATA 6, then
  ``omegadot = D1(omega)`` (a first difference of a first difference, as (162) implies).  The
  exact sign.  *Choice*: the servo's ``omegadot`` is the second central difference, not the
  first difference nested twice (which spans 4h and gives a1 = 200.3 instead of 227.7 on
  ``data/identification/servo_multi.csv``).
* ``equation-error`` -- this project's improvement (not the thesis's method): the input column is
  the held input seen by the same difference operator (the operator applied to the exact double
  integral of the zero-order-held input); a plain ``U(t_k)`` misplaces every step by half a
  sample.  ``sgn`` counts round-off at rest as 0.

The regression is solved by linear least squares (161) (``numpy.linalg.lstsq``, or
``scipy.optimize.lsq_linear`` with bounds), or with the Huber loss by iteratively reweighted least
squares (:func:`solve_rows`); the output-error start always uses the Huber loss, so that
mis-detected camera frames do not spoil it.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

from workbench.identification.data import Dataset, Experiment, Geometry
from workbench.identification.options import Model


def d1(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Central first derivative at the interior samples ``t[1:-1]`` (non-uniform grid)."""
    hm, hp = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    return (hm ** 2 * f[2:] - hp ** 2 * f[:-2] + (hp ** 2 - hm ** 2) * f[1:-1]) / (hp * hm * (hp + hm))


def d2(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Central second derivative at the interior samples ``t[1:-1]`` (non-uniform grid)."""
    hm, hp = t[1:-1] - t[:-2], t[2:] - t[1:-1]
    return 2 * (hm * f[2:] - (hp + hm) * f[1:-1] + hp * f[:-2]) / (hp * hm * (hp + hm))


def held_integrals(t: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact first and second integrals of the zero-order-held input at the samples."""
    h = np.diff(t)
    V = np.concatenate([[0.0], np.cumsum(u[:-1] * h)])
    W = np.concatenate([[0.0], np.cumsum(V[:-1] * h + u[:-1] * h ** 2 / 2)])
    return V, W


def _sgn(w: np.ndarray) -> np.ndarray:
    """Exact sign, with round-off (|w| below 1e-9 of the largest speed) counted as zero."""
    tol = 1e-9 * float(np.max(np.abs(w), initial=0.0))
    return np.where(np.abs(w) > tol, np.sign(w), 0.0)


def servo_regression(e: Experiment, output: str, literal: bool = False):
    """Rows of (159) for one servo experiment: ``A`` (n, 3) and ``b`` (n,).

    ``literal=True``: the thesis's ``U(t_k)`` and exact sign; otherwise the ZOH-consistent input
    column."""
    t, y = e.t, e.y[0]
    if output == "angle":
        w, wd = d1(t, y), d2(t, y)
    else:
        w, wd = y[1:-1], d1(t, y)
    if literal:
        return np.column_stack([e.u[0][1:-1], -w, -np.sign(w)]), wd
    V, W = held_integrals(t, e.u[0])
    ub = d2(t, W) if output == "angle" else d1(t, V)
    return np.column_stack([ub, -w, -_sgn(w)]), wd


def wheel_speeds(e: Experiment, g: Geometry):
    """Interior times and wheel speeds from the pose by (162) with ERRATA 6."""
    t = e.t
    xd, yd, thd = d1(t, e.y[0]), d1(t, e.y[1]), d1(t, e.y[2])
    th = e.y[2][1:-1]
    v = xd * np.cos(th) + yd * np.sin(th)
    return t[1:-1], (v + g.L * thd / 2) / g.R_R, (v - g.L * thd / 2) / g.R_L


def wmr_regression(e: Experiment, g: Geometry, literal: bool = False):
    """Rows of (159) for each wheel: ``[(A_R, b_R), (A_L, b_L)]``."""
    ti, wR, wL = wheel_speeds(e, g)
    out = []
    for w, u in ((wR, e.u[0]), (wL, e.u[1])):
        wi = w[1:-1]
        if literal:
            out.append((np.column_stack([u[2:-2], -wi, -np.sign(wi)]), d1(ti, w)))
            continue
        V, W = held_integrals(e.t, u)
        ub = d1(ti, d1(e.t, W))
        out.append((np.column_stack([ub, -wi, -_sgn(wi)]), d1(ti, w)))
    return out


def huber_weights(u: np.ndarray, delta: float) -> np.ndarray:
    """IRLS weights ``psi(u)/u = min(1, delta/|u|)`` of Huber's loss for standardised residuals."""
    a = np.abs(u)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(a <= delta, 1.0, delta / np.where(a > 0, a, 1.0))


def robust_sigma(r: np.ndarray) -> float:
    """Normal-consistent MAD of residuals (floored)."""
    s = 1.4826 * float(np.median(np.abs(r - np.median(r)))) if r.size else 0.0
    return max(s, 1e-12 * max(float(np.max(np.abs(r), initial=0.0)), 1e-300))


def _lsq(A, b, lo, hi):
    if np.isfinite(lo).any() or np.isfinite(hi).any():
        return lsq_linear(A, b, bounds=(lo, hi)).x
    return np.linalg.lstsq(A, b, rcond=None)[0]


def solve_rows(A, b, lo, hi, delta=None, max_outer=50):
    """Least squares ``A x ~ b`` in the box, or Huber's M-estimate by IRLS when ``delta`` is set.

    Returns ``(x, weights)`` (weights 1 for least squares)."""
    ok = np.all(np.isfinite(A), axis=1) & np.isfinite(b)
    A, b = A[ok], b[ok]
    wts = np.ones(b.size)
    x = _lsq(A, b, lo, hi) if A.shape[1] else np.zeros(0)
    if delta is None or not A.shape[1]:
        return x, wts
    for _ in range(max_outer):
        r = b - A @ x
        s = robust_sigma(r)
        new = huber_weights(r / s, delta)
        sw = np.sqrt(new)
        x_new = _lsq(A * sw[:, None], b * sw, lo, hi)
        done = np.max(np.abs(x_new - x) / (1e-12 + np.abs(x))) < 1e-8
        x, wts = x_new, new
        if done:
            break
    return x, wts


def _solve(A, b, fixed: dict, lo, hi, names, delta=None):
    """Least squares with fixed columns moved to the right-hand side; returns (x, cov, A_free, dof)."""
    from workbench.identification.statistics import covariance, huber_covariance

    ok = np.all(np.isfinite(A), axis=1) & np.isfinite(b)
    A, b = A[ok], b[ok]
    free = [i for i, n in enumerate(names) if n not in fixed]
    x = np.array([fixed.get(n, 0.0) for n in names], float)
    rhs = b - A @ x
    Af = A[:, free]
    if free:
        x[free], _ = solve_rows(Af, rhs, lo[free], hi[free], delta)
    res = b - A @ x
    if delta is None:
        cov, dof = covariance(Af, res)
    else:
        s = robust_sigma(res)
        cov, dof = huber_covariance(Af / s, res / s, delta)
    return x, cov, Af, res, dof


def fit_equation_error(data: Dataset, geometry: Geometry | None, fixed: dict, lo: np.ndarray,
                       hi: np.ndarray, names: tuple, literal: bool = False, delta: float | None = None):
    """Equation-error estimates, per motor, pooled over the experiments of ``data``.

    Returns
    -------
    values : ndarray
        All parameters, in ``names`` order (fixed ones at their value).
    cov : ndarray
        Covariance of the free parameters (block diagonal over the motors).
    free : list of int
        Indices of the free parameters.
    A_blocks : list of ndarray
        Free regressor columns per motor (for the condition number).
    """
    if data.model is Model.SERVO:
        rows = [servo_regression(e, data.output, literal) for e in data.experiments]
        blocks = [(np.vstack([r[0] for r in rows]), np.concatenate([r[1] for r in rows]), list(range(3)))]
    else:
        rows = [wmr_regression(e, geometry, literal) for e in data.experiments]
        blocks = [(np.vstack([r[k][0] for r in rows]), np.concatenate([r[k][1] for r in rows]),
                   list(range(3 * k, 3 * k + 3))) for k in (0, 1)]
    values = np.zeros(len(names))
    free_all, covs, As = [], [], []
    for A, b, idx in blocks:
        sub = [names[i] for i in idx]
        x, cov, Af, _, _ = _solve(A, b, {n: v for n, v in fixed.items() if n in sub}, lo[idx], hi[idx], sub, delta)
        values[idx] = x
        free_all += [i for i in idx if names[i] not in fixed]
        covs.append(cov)
        As.append(Af)
    n = sum(c.shape[0] for c in covs)
    cov = np.zeros((n, n))
    k = 0
    for c in covs:
        cov[k:k + c.shape[0], k:k + c.shape[0]] = c
        k += c.shape[0]
    return values, cov, free_all, As
