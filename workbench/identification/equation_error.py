"""Equation-error identification, the thesis's method: (157)-(161), and (162) with ERRATA 6.

Derivatives are central differences (second order, valid on irregular grids):

* servo, angle data: ``omega_k = D1(angle)_k`` and ``omegadot_k = D2(angle)_k``;
* servo, omega data: ``omegadot_k = D1(omega)_k``;
* WMR: ``xdot, ydot, thetadot = D1(x, y, theta)``, ``v = xdot cos(theta) + ydot sin(theta)``
  (ERRATA 6: no division by cos or sin), ``omega_R = (v + L thetadot/2)/R_R``,
  ``omega_L = (v - L thetadot/2)/R_L`` (inverse of (154)), then ``omegadot = D1(omega)``.

The regression (159) ``[U, -omega, -sgn(omega)] [a1 a2 a3]^T = omegadot`` is solved by linear
least squares (161) (``numpy.linalg.lstsq``, or ``scipy.optimize.lsq_linear`` with bounds).  One
choice beyond the thesis, following the ZOH convention: the input column is the held input seen
by the same difference operator (the operator applied to the exact double integral of the held
input), not ``U(t_k)`` -- a plain ``U(t_k)`` misplaces every step by half a sample.  ``sgn`` is the
exact sign, as in (159).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

from workbench.identification.data import Dataset, Experiment, Geometry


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


def servo_regression(e: Experiment, output: str):
    """Rows of (159) for one servo experiment: ``A`` (n, 3) and ``b`` (n,)."""
    t, y = e.t, e.y[0]
    V, W = held_integrals(t, e.u[0])
    if output == "angle":
        w, wd, ub = d1(t, y), d2(t, y), d2(t, W)
    else:
        w, wd, ub = y[1:-1], d1(t, y), d1(t, V)
    return np.column_stack([ub, -w, -_sgn(w)]), wd


def wheel_speeds(e: Experiment, g: Geometry):
    """Interior times and wheel speeds from the pose by (162) with ERRATA 6."""
    t = e.t
    xd, yd, thd = d1(t, e.y[0]), d1(t, e.y[1]), d1(t, e.y[2])
    th = e.y[2][1:-1]
    v = xd * np.cos(th) + yd * np.sin(th)
    return t[1:-1], (v + g.L * thd / 2) / g.R_R, (v - g.L * thd / 2) / g.R_L


def wmr_regression(e: Experiment, g: Geometry):
    """Rows of (159) for each wheel: ``[(A_R, b_R), (A_L, b_L)]``."""
    ti, wR, wL = wheel_speeds(e, g)
    out = []
    for w, u in ((wR, e.u[0]), (wL, e.u[1])):
        V, W = held_integrals(e.t, u)
        ub = d1(ti, d1(e.t, W))
        wi = w[1:-1]
        out.append((np.column_stack([ub, -wi, -_sgn(wi)]), d1(ti, w)))
    return out


def _solve(A, b, fixed: dict, lo, hi, names):
    """Least squares with fixed columns moved to the right-hand side; returns (x, cov, A_free, dof)."""
    free = [i for i, n in enumerate(names) if n not in fixed]
    x = np.array([fixed.get(n, 0.0) for n in names], float)
    rhs = b - A @ x
    Af = A[:, free]
    if free:
        if np.isfinite(lo[free]).any() or np.isfinite(hi[free]).any():
            x[free] = lsq_linear(Af, rhs, bounds=(lo[free], hi[free])).x
        else:
            x[free] = np.linalg.lstsq(Af, rhs, rcond=None)[0]
    res = b - A @ x
    from workbench.identification.statistics import covariance

    cov, dof = covariance(Af, res)
    return x, cov, Af, res, dof


def fit_equation_error(data: Dataset, geometry: Geometry | None, fixed: dict, lo: np.ndarray,
                       hi: np.ndarray, names: tuple):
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
    if data.model == "servo":
        rows = [servo_regression(e, data.output) for e in data.experiments]
        blocks = [(np.vstack([r[0] for r in rows]), np.concatenate([r[1] for r in rows]), list(range(3)))]
    else:
        rows = [wmr_regression(e, geometry) for e in data.experiments]
        blocks = [(np.vstack([r[k][0] for r in rows]), np.concatenate([r[k][1] for r in rows]),
                   list(range(3 * k, 3 * k + 3))) for k in (0, 1)]
    values = np.zeros(len(names))
    free_all, covs, As = [], [], []
    for A, b, idx in blocks:
        sub = [names[i] for i in idx]
        x, cov, Af, _, _ = _solve(A, b, {n: v for n, v in fixed.items() if n in sub}, lo[idx], hi[idx], sub)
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
