"""Safety and regulation diagnostics of a run: how close the bodies came to each other, and
whether the controllers met their targets -- the causes of :mod:`workbench.run_warnings`.

The sliding controllers regulate the centre, T (97) and J (101); nothing in them bounds the
distance between two members, and the repulsion (94) only makes a collision costly.  These
diagnostics report it: the minimum pairwise distance, when it occurred, which pair, and the pairs
that came closer than a threshold (the scenario's ``[safety] threshold``, by default half the
balance distance δ of the interaction family, g_a(δ) = g_r(δ)).

**Measured at every step.**  The minimum is the engine's own: every step Function reduces the
pair distances at the state it starts from to ``[d_min, i, j]`` and logs it
(:mod:`workbench.simulation.separation`, the ``min_*`` rows of
:data:`~workbench.simulation.steplog.LOG_FIELDS`); with the run's end state (its last row) this
covers every ``t_k = k·dt`` of the run, so the value does not depend on ``output_every``
(:func:`full_rate_safety`).  Which pairs came below the threshold is assembled from the same log
(every step names its closest pair) and from the stored rows (each pair's minimum over them): a
pair that dips below the threshold only while another pair is closer still, and between two rows,
is not listed.  :func:`safety_report` is the rows-only measurement (any positions).

With neighbour lists (an interaction cut-off r_c) the step's minimum is exact whenever it is
below r_c (``exact_below``), see :mod:`workbench.simulation.separation`.

**Limits of the warnings** (chosen from what the thesis's runs achieve; measured with this
workbench, steady window):

- :data:`REGULATION_LIMIT` = 5 % RMS relative error of T or J (thesis-3.4: 0.009 % / 0.003 %, at
  most 0.05 % for T_des, J_des up to 40; thesis-3.4-heterogeneous: 0.53 % / 0.41 %; thesis-5.2:
  0.014 % / 0.026 %; thesis-5.4: 0.021 % / 0.0016 %, with the 25 Hz camera at most 4.7 %; the
  actuated thesis-5.4 with identified servos, robots at their voltage limit 99.6 % of the run:
  37 % / 28 %, the robots' own 89 % / 43 %; thesis-5.4-lab actuated: 0.086 % / 0.005 %,
  reports/chapter_5/report.md).  5 % is also what Section 5.4 asks of
  T and J.
- :data:`TRACKING_LIMIT` = 0.5 (length units; m in Chapter 5) RMS of ‖x̄ − x̄_des‖, and of each
  robot's tracking error (thesis-3.4: 0.171 for every T_des, J_des of Figs. 6-11;
  thesis-3.4-heterogeneous: 0.026; thesis-5.2: 0.108; thesis-5.4: 0.056, the robots' centre 0.096,
  the robots' tracking at most 0.08, with the point-ahead law 0.196, with the camera and
  T_swarm = 2 s 0.27; the actuated thesis-5.4: tracking 2.2 m RMS over the whole run;
  thesis-5.4-lab actuated: 0.023 m).

So the thesis's runs at their defaults warn only of the near collisions they have (and thesis-5.2
of its 15 best-effort steps).

Numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

#: the steady-state RMS relative error of T (97) or J (101) above which a run warns (REGULATION_MISSED)
REGULATION_LIMIT = 0.05
#: the steady-state RMS error of the centre (and of each robot's tracking) above which a run warns
#: (TRACKING_MISSED), in the scenario's length unit
TRACKING_LIMIT = 0.5
#: above this many pairs the closest pair of one row comes from a k-d tree, not from every pair's distance
ROW_SCAN_PAIRS = 1_000_000


@dataclass(frozen=True)
class ClosePair:
    """Members ``i`` and ``j`` (1-based) came within ``min_distance`` of each other at ``t``."""

    i: int
    j: int
    min_distance: float
    t: float

    def to_dict(self) -> dict:
        return {"agents": [self.i, self.j], "min_distance": self.min_distance, "t": self.t}


class Measured(str, Enum):
    """Where a closest approach was measured."""

    EVERY_STEP = "every step"  # the step log's reduction (and the end state)
    STORED_ROWS = "stored rows"  # the trajectory's rows only (every output_every steps)


@dataclass(frozen=True)
class SafetyReport:
    """Minimum pairwise distance over a run and the pairs below ``threshold``.

    ``agents`` is the closest pair (1-based), at ``t_min_distance``; ``measured`` says whether at
    every step or at the stored rows; ``exact_below`` (neighbour lists) the distance below which
    the minimum is exact (None: always exact).
    """

    min_distance: float
    t_min_distance: float
    agents: tuple[int, int]
    threshold: float | None
    pairs_below: tuple[ClosePair, ...]
    measured: Measured = Measured.STORED_ROWS
    exact_below: float | None = None

    #: pairs listed in ``summary.json`` (closest first); ``n_pairs_below`` counts them all
    LISTED = 20

    @property
    def below_threshold(self) -> bool:
        return self.threshold is not None and self.min_distance < self.threshold

    def to_dict(self) -> dict:
        """The ``"safety"`` entry of ``summary.json``: ``min_distance``, ``t``, ``pair``,
        ``threshold``, ``pairs_below`` (at most :attr:`LISTED`, closest first) and
        ``n_pairs_below``, ``measured``, ``exact_below``; ``t_min_distance`` and ``agents`` repeat
        ``t`` and ``pair`` (their names before the full-rate measurement)."""
        return {"min_distance": self.min_distance, "t": self.t_min_distance, "pair": list(self.agents),
                "threshold": self.threshold, "n_pairs_below": len(self.pairs_below),
                "pairs_below": [p.to_dict() for p in self.pairs_below[: self.LISTED]],
                "measured": self.measured.value, "exact_below": self.exact_below,
                "t_min_distance": self.t_min_distance, "agents": list(self.agents)}

    def warning(self, who: str = "members"):
        """A NEAR_COLLISION :class:`~workbench.run_warnings.RunWarning` if the closest approach is
        under the threshold, else None."""
        if not self.below_threshold:
            return None
        from workbench.run_warnings import RunWarning, WarningCode

        i, j = self.agents
        more = len(self.pairs_below)
        return RunWarning(WarningCode.NEAR_COLLISION,
                          f"{who} {i} and {j} came within {self.min_distance:.3g} of each other at "
                          f"t = {self.t_min_distance:.6g} s, under the safety threshold {self.threshold:g} "
                          f"({more} pair{'s' if more != 1 else ''} below it, measured at {self.measured.value})")


def pairwise_distances(x: np.ndarray) -> np.ndarray:
    """‖x_i − x_j‖ for every pair i < j: shape (K, M(M−1)/2) for positions ``x`` of shape (K, M, n)."""
    x = np.asarray(x, float)
    i, j = np.triu_indices(x.shape[1], k=1)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.linalg.norm(x[:, i, :] - x[:, j, :], axis=-1)


#: pair distances held in memory at once (rows × pairs)
_BLOCK = 2_000_000


def _pair_minima(t, x, chunk_rows: int | None = None):
    """Each pair's minimum distance over rows ``x`` (K, M, n) and its time: (best, best_t, i, j)."""
    K, M = x.shape[0], x.shape[1]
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
    return best, best_t, iu, ju


def _closest_in_row(x: np.ndarray) -> tuple[float, tuple[int, int]]:
    """The closest pair of one row of positions (M, n): all pairs, or a k-d tree when there are
    more than :data:`ROW_SCAN_PAIRS`."""
    M = x.shape[0]
    if M * (M - 1) // 2 <= ROW_SCAN_PAIRS or not np.isfinite(x).all():
        d = pairwise_distances(x[None])[0]
        d = np.where(np.isfinite(d), d, np.inf)
        q = int(np.argmin(d))
        iu, ju = np.triu_indices(M, k=1)
        return float(d[q]), (int(iu[q]), int(ju[q]))
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(x).query(x, k=2)
    a = int(np.argmin(dist[:, 1]))
    b = int(idx[a, 1])
    return float(np.linalg.norm(x[a] - x[b])), (min(a, b), max(a, b))


def _row_pairs_below(t, x, threshold: float):
    """Every pair (i < j) that some stored row of ``x`` (K, M, n) has under ``threshold``, with its
    least distance over the rows and the first row's time of it: ``[(i, j, d, t), ...]``.

    One k-d tree a row (M points: O(K·M log M) work, instead of the K·M(M−1)/2 pair distances
    of :func:`_pair_minima`; one tree over all rows' points, each row shifted along an extra axis,
    took four times as long at K = 2001, M = 1000).  The distances are ``‖x_i − x_j‖`` as
    :func:`pairwise_distances` computes them, so the values are the same; points with a
    non-finite coordinate never come under a threshold and are left out."""
    from scipy.spatial import cKDTree

    K, M, n = x.shape
    if not threshold > 0:
        return []
    rows, firsts, seconds = [], [], []
    for r in range(K):
        where = np.flatnonzero(np.isfinite(x[r]).all(axis=1))
        if where.size < 2:
            continue
        # a little beyond the threshold: the tree's own distances may round the other way
        q = cKDTree(x[r, where]).query_pairs(threshold * (1 + 1e-9), output_type="ndarray")
        if q.size:
            rows.append(np.full(len(q), r))
            firsts.append(where[q[:, 0]])
            seconds.append(where[q[:, 1]])
    if not rows:
        return []
    row, ia, ib = np.concatenate(rows), np.concatenate(firsts), np.concatenate(seconds)
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.linalg.norm(x[row, ia, :] - x[row, ib, :], axis=-1)
    i, j = np.minimum(ia, ib), np.maximum(ia, ib)
    keep = d < threshold
    i, j, d, row = i[keep], j[keep], d[keep], row[keep]
    order = np.lexsort((row, d, j, i))  # per pair: least distance first, then the earliest row
    i, j, d, row = i[order], j[order], d[order], row[order]
    first = np.r_[True, (np.diff(i) != 0) | (np.diff(j) != 0)] if i.size else np.zeros(0, bool)
    return [(int(a), int(b), float(dd), float(t[r])) for a, b, dd, r in zip(i[first], j[first], d[first], row[first])]


def full_rate_safety(step_t, step_d, step_pair, t, x, threshold: float | None = None,
                     exact_below: float | None = None) -> SafetyReport:
    """The closest approach of a run from its step log, at every step.

    Parameters
    ----------
    step_t, step_d : array (S,)
        Each step's time and its minimum pair distance (the log's ``min_distance``; NaN where the
        run did not get to).
    step_pair : array (S, 2)
        The pair of each step (0-based).
    t, x : array (K,), (K, M, n)
        The stored rows (the last one the run's end state, which no step's log covers).
    threshold : float, optional
    exact_below : float, optional
        Neighbour lists' cut-off (the minimum is exact below it).

    The pairs below the threshold are those some step names as its closest while under it, and
    those the rows see under it (each with its least distance over both).
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    step_t, step_d = np.asarray(step_t, float), np.asarray(step_d, float)
    step_pair = np.asarray(step_pair, float).reshape(-1, 2)
    K, M = x.shape[0], x.shape[1]
    if M < 2:
        raise ValueError("need at least two members")
    ok = np.isfinite(step_d)
    cand = []  # (distance, t, i, j) candidates of the minimum
    if ok.any():
        k = int(np.flatnonzero(ok)[np.argmin(step_d[ok])])
        cand.append((float(step_d[k]), float(step_t[k]), int(step_pair[k, 0]), int(step_pair[k, 1])))
    if K:  # the end row, which no step's log covers
        dd, (a, b) = _closest_in_row(x[-1])
        cand.append((dd, float(t[-1]), a, b))
    if not cand:
        raise ValueError("need at least one step or row")
    d, tm, i, j = min(cand, key=lambda c: c[0])
    pairs = ()
    if threshold is not None:
        found: dict[tuple[int, int], tuple[float, float]] = {}

        def offer(pi, pj, dd, tt):
            key = (int(pi), int(pj))
            if key not in found or dd < found[key][0]:
                found[key] = (float(dd), float(tt))

        below = np.flatnonzero(ok & (step_d < threshold))
        if below.size:
            code = step_pair[below, 0] * M + step_pair[below, 1]
            order = np.lexsort((step_d[below], code))
            first = np.r_[True, np.diff(code[order]) != 0]
            for s_ in below[order][first]:
                offer(step_pair[s_, 0], step_pair[s_, 1], step_d[s_], step_t[s_])
        if K:  # each pair's least distance over the stored rows, where it is under the threshold
            for a, b, dd, tt in _row_pairs_below(t, x, threshold):
                offer(a, b, dd, tt)
        ranked = sorted(found.items(), key=lambda kv: kv[1][0])
        pairs = tuple(ClosePair(a + 1, b + 1, dd, tt) for (a, b), (dd, tt) in ranked)
    return SafetyReport(d, tm, (i + 1, j + 1), None if threshold is None else float(threshold), pairs,
                        Measured.EVERY_STEP, exact_below)


def regulation_warnings(steady: dict | None, who: str = "the swarm") -> list:
    """REGULATION_MISSED / TRACKING_MISSED warnings of a steady-state error table
    (``T_rms_rel_error``, ``J_rms_rel_error``, ``centre_rms_error``) against
    :data:`REGULATION_LIMIT` and :data:`TRACKING_LIMIT`."""
    from workbench.run_warnings import RunWarning, WarningCode

    out = []
    if not steady:
        return out
    for key, name in (("T_rms_rel_error", "T (97)"), ("J_rms_rel_error", "J (101)")):
        v = steady.get(key)
        if v is not None and not (np.isfinite(v) and v <= REGULATION_LIMIT):
            out.append(RunWarning(WarningCode.REGULATION_MISSED,
                                  f"{who}: {name} missed its target by {100 * v:.3g} % RMS in the steady window "
                                  f"(limit {100 * REGULATION_LIMIT:g} %)"))
    c = steady.get("centre_rms_error")
    if c is not None and not (np.isfinite(c) and c <= TRACKING_LIMIT):
        out.append(RunWarning(WarningCode.TRACKING_MISSED,
                              f"{who}: the centre is {c:.3g} RMS off its path in the steady window "
                              f"(limit {TRACKING_LIMIT:g})"))
    return out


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
    best, best_t, iu, ju = _pair_minima(t, x, chunk_rows)
    p = int(np.argmin(best))
    pairs = ()
    if threshold is not None:
        below = np.flatnonzero(best < threshold)
        below = below[np.argsort(best[below])]
        pairs = tuple(ClosePair(int(iu[q]) + 1, int(ju[q]) + 1, float(best[q]), float(best_t[q])) for q in below)
    return SafetyReport(float(best[p]), float(best_t[p]), (int(iu[p]) + 1, int(ju[p]) + 1),
                        None if threshold is None else float(threshold), pairs)
