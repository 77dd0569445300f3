"""The per-instant bound of Section 3.5: the least ∞-norm input that meets the virtual inputs.

.. math:: u_{lp}(B, ν) = \\min_u ‖u‖_∞ \\quad \\text{s.t.} \\quad B u = ν

The saturated allocation (146) with symmetric bounds ±U is feasible at an instant exactly when
``U ≥ u_lp``.  Two exact formulations, both solved by HiGHS through :func:`scipy.optimize.linprog`:

- the primal (:func:`linf_allocation`) in scaled form, N + 1 variables ``(v, s)`` with u = v/s::

      max s   s.t.  B v = s ν,  -1 ≤ v_i ≤ 1       (u_lp = 1/s*)

  (the same LP as min t s.t. Bu = ν, −t ≤ u_i ≤ t, by v = u/t, s = 1/t): k rows and box bounds
  only, so the simplex basis is k × k -- 0.3 s at N = 12 000, where the 2N-row form took minutes

- its dual (:func:`u_lp_many`), k + N variables ``(y, s)`` with k = n + 2 rows of B::

      max νᵀy   s.t.  -s ≤ Bᵀy ≤ s,  Σ s ≤ 1      (i.e. ‖Bᵀy‖₁ ≤ 1)

  Strong duality gives the same value.  Many instants are stacked block-diagonally into one
  linprog call (the objective is separable, so each block is optimal on its own); this is about
  four times cheaper per instant than one call each.

Degenerate B
------------
A row of B whose norm is at most :data:`ROW_TOLERANCE` is a virtual input no u can move (e.g.
B_T = 0 when all velocities are equal).  If its ν_i is also zero (|ν_i| ≤ :data:`NU_TOLERANCE`
· max(1, ‖ν‖)) the row is dropped; otherwise no u meets it and **u_lp = inf** is returned.  Any
other inconsistent system (ν outside the range of a rank-deficient B) also gives ``inf``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

#: rows of B with a norm at most this are treated as zero
ROW_TOLERANCE = 1e-12
#: a virtual input counts as zero when |ν_i| ≤ NU_TOLERANCE · max(1, ‖ν‖)
NU_TOLERANCE = 1e-12
#: instants per stacked linprog call in :func:`u_lp_many`
CHUNK = 256


@dataclass(frozen=True)
class LinfResult:
    """Solution of min ‖u‖∞ s.t. Bu = ν.

    Attributes
    ----------
    value : float
        u_lp; ``inf`` when Bu = ν has no solution.
    u : ndarray or None
        A minimiser (None when infeasible).
    """

    value: float
    u: np.ndarray | None


def _reduce(B: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Drop zero rows; None when a zero row carries a nonzero demand."""
    norms = np.linalg.norm(B, axis=1)
    zero = norms <= ROW_TOLERANCE
    if np.any(np.abs(nu[zero]) > NU_TOLERANCE * max(1.0, float(np.linalg.norm(nu)))):
        return None
    return B[~zero], nu[~zero]


def linf_allocation(B, nu) -> LinfResult:
    """Exact ``min ‖u‖∞ s.t. Bu = ν`` for one instant (primal LP, HiGHS).

    Parameters
    ----------
    B : array (k, N)
    nu : array (k,)
    """
    B = np.atleast_2d(np.asarray(B, float))
    nu = np.asarray(nu, float).reshape(-1)
    k, N = B.shape
    reduced = _reduce(B, nu)
    if reduced is None:
        return LinfResult(float("inf"), None)
    Br, nur = reduced
    if Br.shape[0] == 0:
        return LinfResult(0.0, np.zeros(N))
    if not np.any(nur):
        return LinfResult(0.0, np.zeros(N))
    c = np.r_[np.zeros(N), -1.0]  # max s
    A_eq = sp.hstack([sp.csr_matrix(Br), sp.csr_matrix(-nur[:, None])]).tocsr()
    res = linprog(c, A_eq=A_eq, b_eq=np.zeros(Br.shape[0]), bounds=[(-1.0, 1.0)] * N + [(0, None)],
                  method="highs")
    if res.status != 0:
        raise RuntimeError(f"HiGHS failed on min ||u||inf: {res.message}")
    s_max = float(res.x[-1])
    if not s_max > 0:  # only s = 0 meets B v = s ν: ν is not in the range of B
        return LinfResult(float("inf"), None)
    u = res.x[:N] / s_max
    return LinfResult(float(np.abs(u).max()), u)


def u_lp(B, nu) -> float:
    """u_lp = min ‖u‖∞ s.t. Bu = ν (``inf`` if infeasible); see :func:`linf_allocation`."""
    return linf_allocation(B, nu).value


def _dual_block(Bs: np.ndarray, nus: np.ndarray) -> np.ndarray | None:
    """Stacked dual LPs for instants of equal row count; None if HiGHS does not solve them."""
    K, k, N = Bs.shape
    nv = k + N
    c = np.c_[-nus, np.zeros((K, N))].ravel()
    # one block, rows: [Bᵀ  -I] (N), [-Bᵀ  -I] (N), [0  1ᵀ] (1); assembled for all K at once
    block = np.zeros((K, 2 * N + 1, nv))
    BT = np.transpose(Bs, (0, 2, 1))
    block[:, :N, :k] = BT
    block[:, N : 2 * N, :k] = -BT
    block[:, :N, k:] = -np.eye(N)
    block[:, N : 2 * N, k:] = -np.eye(N)
    block[:, 2 * N, k:] = 1.0
    rows = (np.arange(K)[:, None, None] * (2 * N + 1) + np.arange(2 * N + 1)[None, :, None]) * np.ones((1, 1, nv))
    cols = (np.arange(K)[:, None, None] * nv + np.arange(nv)[None, None, :]) * np.ones((1, 2 * N + 1, 1))
    nz = block != 0
    A = sp.csr_matrix((block[nz], (rows[nz].astype(int), cols[nz].astype(int))), shape=(K * (2 * N + 1), K * nv))
    b = np.tile(np.r_[np.zeros(2 * N), 1.0], K)
    bounds = np.tile(np.array([[-np.inf, np.inf]] * k + [[0.0, np.inf]] * N), (K, 1))
    res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    y = res.x.reshape(K, nv)[:, :k]
    # a y within HiGHS's feasibility tolerance of ‖Bᵀy‖₁ ≤ 1: scale it onto the ball
    l1 = np.abs(np.einsum("kij,ki->kj", Bs, y)).sum(axis=1)
    return np.einsum("ki,ki->k", nus, y) / np.maximum(1.0, l1)


#: largest number of facet normals C(N, k-1) for which :func:`u_lp_facets` is used
MAX_FACETS = 4096


def _facet_normals(Bs: np.ndarray, combos: np.ndarray) -> np.ndarray:
    """Normals of the hyperplanes spanned by k-1 columns of each B: generalised cross products.

    ``Bs`` (K, k, N), ``combos`` (F, k-1) column indices -> (K, F, k), the i-th entry
    (-1)^i det(G without row i), G the k × (k-1) matrix of the chosen columns.
    """
    K, k, _ = Bs.shape
    G = Bs[:, :, combos]  # (K, k, F, k-1)
    G = np.transpose(G, (0, 2, 1, 3))  # (K, F, k, k-1)
    normals = np.empty(G.shape[:2] + (k,))
    for i in range(k):
        rows = [r for r in range(k) if r != i]
        if k == 4:  # 3 × 3 minors as triple products (much faster than batched LU)
            a, b, c = G[:, :, rows[0]], G[:, :, rows[1]], G[:, :, rows[2]]
            det = (a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
                   - a[..., 1] * (b[..., 0] * c[..., 2] - b[..., 2] * c[..., 0])
                   + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0]))
        else:
            det = np.linalg.det(G[:, :, rows])
        normals[..., i] = (-1) ** i * det
    return normals


def u_lp_facets(Bs, nus) -> np.ndarray:
    """Exact u_lp at many instants of full-row-rank B, vectorised: the gauge of ν with respect to
    the zonotope Z = B[-1, 1]^N.

    Every facet of Z has a normal w orthogonal to k-1 columns of B, and the support of Z in
    direction w is h(w) = Σ_j |b_jᵀw|, so ``u_lp = max_w |wᵀν| / h(w)`` over those normals
    (C(N, k-1) of them).  For the thesis's swarm (k = 4, N = 12) that is 220 normals per instant,
    far cheaper than one LP each.  Instants where every normal vanishes (rank-deficient B) get nan.
    """
    from itertools import combinations

    Bs = np.asarray(Bs, float)
    nus = np.asarray(nus, float)
    K, k, N = Bs.shape
    combos = np.array(list(combinations(range(N), k - 1)), dtype=int)
    out = np.full(K, np.nan)
    step = max(1, int(2e6 // max(1, len(combos) * k * k)))
    for start in range(0, K, step):
        B, nu = Bs[start : start + step], nus[start : start + step]
        w = _facet_normals(B, combos)  # (K', F, k)
        scale = np.linalg.norm(w, axis=2, keepdims=True)
        w = w / np.where(scale > 0, scale, 1.0)
        h = np.abs(np.matmul(w, B)).sum(axis=2)  # (K', F)
        num = np.abs(np.matmul(w, nu[:, :, None])[..., 0])
        valid = (scale[..., 0] > 1e-12 * np.linalg.norm(B, axis=(1, 2))[:, None]) & (h > 0)
        ratio = np.where(valid, num / np.where(valid, h, 1.0), -np.inf)
        best = ratio.max(axis=1)
        out[start : start + step] = np.where(np.isfinite(best), best, np.nan)
    return out


def u_lp_many(Bs, nus, chunk: int = CHUNK) -> np.ndarray:
    """u_lp at many instants: ``Bs`` (K, k, N), ``nus`` (K, k) -> (K,) values.

    Instants where B has full row rank are solved by facet enumeration (:func:`u_lp_facets`) when
    B has few columns, else in stacked dual LPs of ``chunk`` instants; the others (zero rows, rank
    deficiency) one by one as in :func:`u_lp`.
    """
    from math import comb

    Bs = np.asarray(Bs, float)
    nus = np.asarray(nus, float)
    K = Bs.shape[0]
    out = np.full(K, np.nan)
    if K == 0:
        return out
    norms = np.linalg.norm(Bs, axis=2)
    k, N = Bs.shape[1], Bs.shape[2]
    ranks = np.linalg.matrix_rank(Bs) if K else np.zeros(0, int)
    full = np.all(norms > ROW_TOLERANCE, axis=1) & (ranks == k)
    for i in np.flatnonzero(~full):
        out[i] = u_lp(Bs[i], nus[i])
    regular = np.flatnonzero(full)
    if regular.size and comb(N, k - 1) <= MAX_FACETS:
        vals = u_lp_facets(Bs[regular], nus[regular])
        out[regular] = vals
        regular = regular[np.isnan(vals)]  # numerically degenerate: the LP decides
    for start in range(0, len(regular), chunk):
        idx = regular[start : start + chunk]
        vals = _dual_block(Bs[idx], nus[idx])
        if vals is None:  # fall back to one primal LP per instant
            vals = np.array([u_lp(Bs[i], nus[i]) for i in idx])
        out[idx] = vals
    return out


def max_u_lp(Bs, nus, upper, sample_every: int = 25) -> tuple[float, int]:
    """Exact ``max_k u_lp(B_k, ν_k)`` over a window, solving as few LPs as it can.

    ``upper[k]`` must be an upper bound of u_lp at instant k (e.g. ‖u_k‖∞ of an input that meets
    Bu = ν there; ``inf`` where none is known).  Every ``sample_every``-th instant is solved
    first; then instants whose upper bound exceeds the running maximum are solved in decreasing
    order of that bound until none can exceed it.  Returns ``(max, argmax)``; ``(nan, -1)`` for
    an empty window.
    """
    Bs = np.asarray(Bs, float)
    nus = np.asarray(nus, float)
    upper = np.asarray(upper, float)
    K = len(Bs)
    if K == 0:
        return float("nan"), -1
    known = np.full(K, np.nan)
    first = np.unique(np.r_[np.arange(0, K, max(1, sample_every)), np.argmax(upper)])
    known[first] = u_lp_many(Bs[first], nus[first])
    best = np.nanmax(known)
    order = np.argsort(-upper, kind="stable")
    order = order[np.isnan(known[order])]
    pos = 0
    while pos < len(order) and upper[order[pos]] > best:
        stop = pos
        while stop < len(order) and stop - pos < CHUNK and upper[order[stop]] > best:
            stop += 1
        idx = order[pos:stop]
        known[idx] = u_lp_many(Bs[idx], nus[idx])
        best = max(best, float(np.nanmax(known[idx])))
        pos = stop
    arg = int(np.nanargmax(known))
    return float(known[arg]), arg
