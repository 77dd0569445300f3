"""Safety diagnostics of a run: how close the swarm members came to each other.

The sliding controllers regulate the centre, T (97) and J (101); nothing in them bounds the
distance between two members, and the repulsion (94) only makes a collision costly.  These
diagnostics report it: the minimum pairwise distance, when it occurred, and every pair that came
closer than a threshold (the scenario's ``[safety] threshold``, by default half the balance
distance δ of the interaction family, g_a(δ) = g_r(δ)).

Distances are evaluated at the stored rows of a run (every ``output_every`` steps), so a closer
pass between two rows is not seen; with the thesis's dt = 1e-3 and output_every = 10 the rows are
0.01 s apart.  Numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClosePair:
    """Members ``i`` and ``j`` (1-based) came within ``min_distance`` of each other at ``t``."""

    i: int
    j: int
    min_distance: float
    t: float

    def to_dict(self) -> dict:
        return {"agents": [self.i, self.j], "min_distance": self.min_distance, "t": self.t}


@dataclass(frozen=True)
class SafetyReport:
    """Minimum pairwise distance over a run and the pairs below ``threshold``."""

    min_distance: float
    t_min_distance: float
    agents: tuple[int, int]
    threshold: float | None
    pairs_below: tuple[ClosePair, ...]

    #: pairs listed in ``summary.json`` (closest first); ``n_pairs_below`` counts them all
    LISTED = 20

    def to_dict(self) -> dict:
        """The ``"safety"`` entry of ``summary.json`` (at most :attr:`LISTED` pairs listed)."""
        return {"min_distance": self.min_distance, "t_min_distance": self.t_min_distance,
                "agents": list(self.agents), "threshold": self.threshold,
                "n_pairs_below": len(self.pairs_below),
                "pairs_below": [p.to_dict() for p in self.pairs_below[: self.LISTED]]}


def pairwise_distances(x: np.ndarray) -> np.ndarray:
    """‖x_i − x_j‖ for every pair i < j: shape (K, M(M−1)/2) for positions ``x`` of shape (K, M, n)."""
    x = np.asarray(x, float)
    i, j = np.triu_indices(x.shape[1], k=1)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.linalg.norm(x[:, i, :] - x[:, j, :], axis=-1)


#: pair distances held in memory at once (rows × pairs)
_BLOCK = 2_000_000


def safety_report(t, x, threshold: float | None = None, chunk_rows: int | None = None) -> SafetyReport:
    """Safety diagnostics of positions ``x`` (K, M, n) at times ``t`` (K,).

    Parameters
    ----------
    t : array (K,)
    x : array (K, M, n)
    threshold : float, optional
        Pairs whose distance ever falls below it are listed (closest first).
    chunk_rows : int, optional
        Rows per block; by default as many as keep about 2e6 pair distances in memory.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    K, M = x.shape[0], x.shape[1]
    if K == 0 or M < 2:
        raise ValueError("need at least one row of at least two members")
    iu, ju = np.triu_indices(M, k=1)
    chunk_rows = chunk_rows or max(1, _BLOCK // iu.size)
    best = np.full(iu.size, np.inf)
    best_t = np.full(iu.size, np.nan)
    for start in range(0, K, chunk_rows):
        d = pairwise_distances(x[start : start + chunk_rows])
        d = np.where(np.isfinite(d), d, np.inf)
        k = np.argmin(d, axis=0)
        dmin = d[k, np.arange(iu.size)]
        better = dmin < best
        best[better] = dmin[better]
        best_t[better] = t[start + k[better]]
    p = int(np.argmin(best))
    pairs = ()
    if threshold is not None:
        below = np.flatnonzero(best < threshold)
        below = below[np.argsort(best[below])]
        pairs = tuple(ClosePair(int(iu[q]) + 1, int(ju[q]) + 1, float(best[q]), float(best_t[q])) for q in below)
    return SafetyReport(float(best[p]), float(best_t[p]), (int(iu[p]) + 1, int(ju[p]) + 1),
                        None if threshold is None else float(threshold), pairs)
