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
from functools import lru_cache
from math import comb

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


#: largest number of facets C(N, k-1) for which :func:`u_lp_facets` is used
MAX_FACETS = 4096
#: a facet counts when its support exceeds this fraction of the instant's largest (else: degenerate)
FACET_TOLERANCE = 1e-12


@lru_cache(maxsize=16)
def _subset_index(n: int, r: int) -> dict[tuple[int, ...], int]:
    """Position of every r-subset of range(n) in lexicographic order."""
    from itertools import combinations

    return {c: i for i, c in enumerate(combinations(range(n), r))}


@lru_cache(maxsize=16)
def _laplace_plan(n: int) -> tuple[np.ndarray, ...]:
    """For the 4-subsets (a, b, c, d) of n columns: the column pairs of the 2 × 2 minors and, per
    subset, the six (top pair, bottom pair, sign) terms of the Laplace expansion along rows (0, 1)."""
    pairs = _subset_index(n, 2)
    pa, pb = (np.array(x) for x in zip(*pairs))
    terms = (((0, 1), (2, 3), 1.0), ((0, 2), (1, 3), -1.0), ((0, 3), (1, 2), 1.0),
             ((1, 2), (0, 3), 1.0), ((1, 3), (0, 2), -1.0), ((2, 3), (0, 1), 1.0))
    subsets = list(_subset_index(n, 4))
    top = np.array([[pairs[(s[i], s[j])] for (i, j), _, _ in terms] for s in subsets]).T  # (6, S)
    bot = np.array([[pairs[(s[i], s[j])] for _, (i, j), _ in terms] for s in subsets]).T
    sign = np.array([sg for _, _, sg in terms])
    return pa, pb, top, bot, sign


def _maximal_minors(C: np.ndarray) -> np.ndarray:
    """det C[:, s] for every k-subset s of the columns of C (k = rows of C), lexicographic order,
    batched: ``C`` (K, k, n) -> (S, K), one row per subset.

    For k = 4 by Laplace expansion along rows (0, 1): each 4 × 4 determinant is a signed sum of
    six products of 2 × 2 minors, computed once per column pair (far cheaper than batched LU);
    other k through :func:`numpy.linalg.det`.
    """
    K, k, n = C.shape
    if k != 4:
        subsets = np.array(list(_subset_index(n, k)))
        return np.linalg.det(np.transpose(C[:, :, subsets], (0, 2, 1, 3))).T
    pa, pb, top_i, bot_i, sign = _laplace_plan(n)
    Ct = np.transpose(C, (1, 2, 0))  # (4, n, K): instants contiguous, so every gather copies rows
    top = Ct[0, pa] * Ct[1, pb] - Ct[1, pa] * Ct[0, pb]  # (pairs, K)
    bot = Ct[2, pa] * Ct[3, pb] - Ct[3, pa] * Ct[2, pb]
    D = top[top_i[0]] * bot[bot_i[0]]
    for t in range(1, 6):
        prod = top[top_i[t]] * bot[bot_i[t]]
        D = D + prod if sign[t] > 0 else D - prod
    return D


def u_lp_facets(Bs, nus, return_facet: bool = False):
    r"""Exact u_lp at many instants of full-row-rank B, vectorised: the gauge of ν with respect to
    the zonotope Z = B[-1, 1]^N.

    Every facet of Z has a normal w orthogonal to k-1 columns B_F of B, and the support of Z in
    direction w is h(w) = Σ_j |b_jᵀw|, so ``u_lp = max_F |wᵀν| / h(w)`` over those C(N, k-1)
    column sets.  With w the generalised cross product of B_F, ``b_jᵀw = det[b_j, B_F]`` and
    ``νᵀw = det[ν, B_F]``: the ratio is one of maximal minors of ``[ν, B]`` only,

    .. math:: u_{lp} = \max_F \frac{|\det[ν, B_F]|}{\sum_{j \notin F} |\det[b_j, B_F]|}

    (the scale of w cancels).  For the thesis's swarm (k = 4, N = 12) that is the 715 4 × 4 minors
    of a 4 × 13 matrix and 220 ratios per instant.  Instants where every facet is degenerate
    (rank-deficient B) get nan.  With ``return_facet`` also the index of the maximising facet in
    ``itertools.combinations(range(N), k - 1)`` order (-1 where nan).
    """
    Bs = np.asarray(Bs, float)
    nus = np.asarray(nus, float)
    K, k, N = Bs.shape
    with_nu, others = _facet_plan(N, k)
    out = np.full(K, np.nan)
    arg = np.full(K, -1)
    step = max(1, int(4e6 // max(1, comb(N + 1, k) * 8 + others.size)))
    for start in range(0, K, step):
        C = np.concatenate([nus[start : start + step, :, None], Bs[start : start + step]], axis=2)
        D = np.abs(_maximal_minors(C))  # (S, K')
        h = D[others].sum(axis=0)  # (F, K'): support of Z along each facet's normal
        num = D[with_nu]
        valid = h > FACET_TOLERANCE * h.max(axis=0, keepdims=True)
        ratio = np.where(valid, num / np.where(valid, h, 1.0), -np.inf)
        best = ratio.max(axis=0)
        good = np.isfinite(best) & valid.any(axis=0)
        out[start : start + step] = np.where(good, best, np.nan)
        arg[start : start + step] = np.where(good, ratio.argmax(axis=0), -1)
    return (out, arg) if return_facet else out


@lru_cache(maxsize=16)
def _facet_plan(N: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """For each facet column set F (k-1 columns of B, i.e. columns 1..N of [ν, B]): the index of
    the subset {ν} ∪ F and of the N-k+1 subsets {b_j} ∪ F among the k-subsets of [ν, B]."""
    from itertools import combinations

    index = _subset_index(N + 1, k)
    facets = list(combinations(range(1, N + 1), k - 1))
    with_nu = np.array([index[(0,) + F] for F in facets])
    others = np.array([[index[tuple(sorted(F + (j,)))] for j in range(1, N + 1) if j not in F]
                       for F in facets]).T  # (N-k+1, F)
    return with_nu, others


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


def face_upper_bounds(Bs, nus, samples) -> np.ndarray:
    """Upper bounds of u_lp at every instant from the optimal faces found at ``samples``.

    At a sample with optimal facet F (k-1 columns) the LP optimum is u_j = u_lp σ_j off F, with
    σ_j = sign(b_jᵀw) sign(wᵀν) (w ⟂ B_F), and u_F free in the box.  At a nearby instant t the
    same pattern gives a k × k system ``[B_F, B_{∉F} σ] (u_F, c) = ν_t``; its solution is an input
    meeting ν_t with ‖u‖∞ = max(‖u_F‖∞, |c|), hence a valid upper bound of u_lp(t) -- and the exact
    value while the face does not change.  Each instant takes the lesser bound of the samples
    just before and after it; ``inf`` where neither gives one.
    """
    from itertools import combinations

    Bs = np.asarray(Bs, float)
    nus = np.asarray(nus, float)
    K, k, N = Bs.shape
    out = np.full(K, np.inf)
    samples = np.asarray(samples, int)
    if K == 0 or samples.size == 0 or k < 2 or comb(N, k - 1) > MAX_FACETS:
        return out
    vals, facet = u_lp_facets(Bs[samples], nus[samples], return_facet=True)
    keep = np.isfinite(vals)
    samples, facet = samples[keep], facet[keep]
    if samples.size == 0:
        return out
    cols = np.array(list(combinations(range(N), k - 1)))[facet]  # (S, k-1)
    BF = np.take_along_axis(Bs[samples], cols[:, None, :], axis=2)  # (S, k, k-1)
    w = np.linalg.svd(np.transpose(BF, (0, 2, 1)))[2][:, -1, :]  # (S, k): the facet normal
    sigma = np.sign(np.einsum("skn,sk->sn", Bs[samples], w)) * np.sign(np.einsum("sk,sk->s", nus[samples], w))[:, None]
    np.put_along_axis(sigma, cols, 0.0, axis=1)
    after = np.searchsorted(samples, np.arange(K))
    for cand in (np.clip(after - 1, 0, samples.size - 1), np.clip(after, 0, samples.size - 1)):
        M = np.concatenate([np.take_along_axis(Bs, cols[cand][:, None, :], axis=2),
                            np.einsum("tkn,tn->tk", Bs, sigma[cand])[:, :, None]], axis=2)
        regular = np.abs(np.linalg.det(M)) > 1e-12 * np.prod(np.linalg.norm(M, axis=1), axis=1)
        M[~regular] = np.eye(k)
        x = np.linalg.solve(M, nus[:, :, None])[..., 0]
        met = np.linalg.norm(np.einsum("tij,tj->ti", M, x) - nus, axis=1) <= 1e-12 * np.maximum(
            1.0, np.linalg.norm(nus, axis=1))
        bound = np.where(regular & met, np.abs(x).max(axis=1) * (1 + 1e-9), np.inf)
        out = np.minimum(out, bound)
    return out


def max_u_lp(Bs, nus, upper, sample_every: int = 25) -> tuple[float, int]:
    """Exact ``max_k u_lp(B_k, ν_k)`` over a window, solving as few LPs as it can.

    ``upper[k]`` must be an upper bound of u_lp at instant k (e.g. ‖u_k‖∞ of an input that meets
    Bu = ν there; ``inf`` where none is known).  Every ``sample_every``-th instant is solved
    first; the optimal faces found there bound u_lp at the other instants too
    (:func:`face_upper_bounds`, usually tight); then instants whose bound exceeds the running
    maximum are solved in decreasing order of that bound until none can exceed it.  Returns ``(max, argmax)``; ``(nan, -1)`` for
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
    upper = np.minimum(upper, face_upper_bounds(Bs, nus, first))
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
