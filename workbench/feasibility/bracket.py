"""Bisection for the least feasible bound, as pure functions (no simulation in here).

``probe(U) -> (feasible, witness)`` runs the closed loop with bound U.  When it is feasible the
witness is max|u| actually used over the window, ``witness ≤ U``: the run at any bound in
``[witness, U]`` is the same run (every step's optimum of (146) already lies in the smaller
box), so the witness is feasible too and becomes the new upper end.

Invariant: ``hi`` is feasible (proved by a run); ``lo`` is a lower bound believed infeasible —
either a probe that failed or the floor given by the LP bound u_lp.  The search stops when
``hi - lo ≤ tol`` and returns ``hi``: a bound that was *shown* to work, at most ``tol`` above
the last bound that was shown to fail (or above the floor).

Feasibility is assumed monotone in U.  It is not guaranteed (a different U changes the
trajectory, through the null space of B), so the result is the threshold the bisection finds —
the lower end of the operating interval (149) — not a certificate that every U above it works,
nor that no U below the floor does (see docs/feasibility.md, "Monotonicity").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Bracket:
    """``lo`` believed infeasible, ``hi`` proved feasible."""

    lo: float
    hi: float

    def width(self) -> float:
        return self.hi - self.lo


@dataclass(frozen=True)
class BisectionOutcome:
    """Result of :func:`bisect`.

    Attributes
    ----------
    value : float or None
        The least feasible bound found; None when even the upper end fails (out of reach).
    n_probes : int
        Closed-loop runs made.
    bracket : Bracket or None
        The final bracket (None when out of reach).
    """

    value: float | None
    n_probes: int
    bracket: Bracket | None

    @property
    def out_of_reach(self) -> bool:
        return self.value is None


def next_probe(b: Bracket, tol: float) -> float | None:
    """The next bound to try, or None when the bracket is narrow enough."""
    if b.width() <= tol:
        return None
    return 0.5 * (b.lo + b.hi)


def update(b: Bracket, probe: float, feasible: bool, witness: float | None = None) -> Bracket:
    """The bracket after trying ``probe``."""
    if feasible:
        hi = probe if witness is None else min(probe, witness)
        return Bracket(min(b.lo, hi), hi)
    return Bracket(max(b.lo, probe), b.hi)


def bisect(probe: Callable[[float], tuple[bool, float | None]], floor: float, upper: float, tol: float,
           upper_witness: float | None = None) -> BisectionOutcome:
    """Least U in ``[floor, upper]`` with ``probe(U)`` feasible, to ``tol``.

    Parameters
    ----------
    probe : callable
        ``U -> (feasible, witness)``.
    floor : float
        Lower end (the LP bound); not probed.
    upper : float
        Upper end (``--u-upper``); probed first unless ``upper_witness`` is given.
    tol : float
        Absolute tolerance on U (> 0).
    upper_witness : float, optional
        A bound ≤ ``upper`` already known to be feasible (e.g. max|u| of the pseudo-inverse run).
    """
    if not tol > 0:
        raise ValueError("tol must be > 0")
    n = 0
    if upper_witness is not None and upper_witness <= upper:
        hi = upper_witness
    else:
        ok, witness = probe(upper)
        n += 1
        if not ok:
            return BisectionOutcome(None, n, None)
        hi = upper if witness is None else min(upper, witness)
    b = Bracket(min(max(floor, 0.0), hi), hi)
    while (u := next_probe(b, tol)) is not None:
        ok, witness = probe(u)
        n += 1
        b = update(b, u, ok, witness)
    return BisectionOutcome(b.hi, n, b)
