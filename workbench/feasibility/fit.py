"""Planes (150) over the grid: ``u_sat_min ≤ c0 + c1·T + c2·J``.

- ``tight``: the lowest plane lying at or above u_sat_min at every grid point — the LP
  ``min Σ_i (c0 + c1 T_i + c2 J_i)  s.t.  c0 + c1 T_i + c2 J_i ≥ u_i`` (HiGHS).  "Lowest" is
  the least sum of heights over the grid points (for a regular grid, the least mean height
  over the domain).  After the LP, c0 is raised by any round-off violation, so the plane
  violates no point.
- ``least_squares``: the ordinary least-squares plane (it lies below some points).
- ``thesis``: c0 = 12.0, c1 = 1.45, c2 = -0.20 (Section 3.5), evaluated on the same points.

``max_violation`` is ``max(0, max_i (u_i − plane_i))``: how far the worst point lies above the
plane (0: the plane bounds every point).  Only points with a u_sat_min take part; a fit needs
at least two distinct T and two distinct J.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

THESIS = {"c0": 12.0, "c1": 1.45, "c2": -0.20}


def _plane(c, T, J):
    return c["c0"] + c["c1"] * T + c["c2"] * J


def _describe(c: dict, T, J, u) -> dict:
    gap = u - _plane(c, T, J)
    return {**{k: float(v) for k, v in c.items()},
            "max_violation": float(max(0.0, gap.max())),
            "mean_height_above": float(-gap.mean())}


def tight_plane(T, J, u) -> dict:
    """The lowest plane at or above every (T_i, J_i, u_i) (LP)."""
    T, J, u = (np.asarray(a, float) for a in (T, J, u))
    A = np.c_[np.ones_like(T), T, J]
    res = linprog(A.sum(axis=0), A_ub=-A, b_ub=-u, bounds=[(None, None)] * 3, method="highs")
    if res.status != 0:
        raise RuntimeError(f"tight plane LP failed: {res.message}")
    c = res.x.copy()
    c[0] += max(0.0, float((u - A @ c).max()))
    return {"c0": c[0], "c1": c[1], "c2": c[2]}


def least_squares_plane(T, J, u) -> dict:
    T, J, u = (np.asarray(a, float) for a in (T, J, u))
    c = np.linalg.lstsq(np.c_[np.ones_like(T), T, J], u, rcond=None)[0]
    return {"c0": c[0], "c1": c[1], "c2": c[2]}


def fit_planes(T, J, u, excluded: int = 0) -> dict:
    """``fit.json`` content for points (T_i, J_i, u_i); ``excluded`` counts points without a value."""
    T, J, u = (np.asarray(a, float) for a in (T, J, u))
    out = {"n_points": int(len(u)), "n_excluded": int(excluded)}
    if len(np.unique(T)) >= 2 and len(np.unique(J)) >= 2:
        out["tight"] = _describe(tight_plane(T, J, u), T, J, u)
        out["least_squares"] = _describe(least_squares_plane(T, J, u), T, J, u)
    else:
        out["tight"] = None
        out["least_squares"] = None
        out["note"] = "a plane needs at least two distinct T and two distinct J"
    out["thesis"] = _describe(dict(THESIS), T, J, u) if len(u) else {**THESIS, "max_violation": None, "mean_height_above": None}
    return out
