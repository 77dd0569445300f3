"""The scan of U: the whole feasible set of a window at resolution δ, as pure functions.

Closed-loop feasibility is not monotone in the bound U (each bound gives a different trajectory,
through the null space of B), so one bisection's answer depends on where its midpoints fall.  The
scan runs every ``U_j = floor + j·δ`` below ``top`` and refines each boundary between a feasible
and an infeasible neighbour to ``tolerance`` by bisection inside that gap of width δ.  Its record
(every U run, its verdict and first violation time) is the certificate.

``probe(Us) -> [Verdict, ...]`` runs many closed loops at once (the engine's batch window); no
simulation happens in here.

``top`` is a bound known to work from a run that used at most ``top`` (the pseudo-inverse run of
the steady window, or the run at ``--u-upper`` of the transient): the run at any U in
``[top, upper]`` *is* that run (each step's optimum of (146) already lies in the smaller box), so
every U there works and needs no run.

Readings (Section 3.5, (149)):

- ``u_sat_min``: the least U that was shown to work;
- ``u_sat_robust``: the least U from which every probed U up to ``upper`` works (the lower end of
  the last feasible interval, which reaches ``upper``);
- ``intervals``: the disjoint feasible intervals, each ``(lo, hi)`` from the least to the largest
  probe shown to work inside it (the last one has ``hi = upper``).

The floor is the LP bound along the (145) run; another bound's run may need less.  When the probe
at the floor works, the scan therefore extends below it, δ at a time, until a probe fails (nothing
is claimed below the lowest failing probe).

Between two neighbouring probes nothing is claimed: an interval narrower than the resolution can
be missed, and a refined boundary is the bisection's (it assumes one crossing inside the gap).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

#: values per batch when the scan extends below a floor that works
EXTEND = 10


@dataclass(frozen=True)
class Verdict:
    """One closed-loop run at bound U.

    ``t_violation`` is the time of the first step that did not meet ν (None if none);
    ``u_used`` is max|u| over the steps run before it.  ``source`` is ``scan``, ``refine`` or
    ``witness`` (not run: implied by the run at ``top``).
    """

    U: float
    feasible: bool
    t_violation: float | None
    u_used: float | None
    source: str = "scan"


@dataclass(frozen=True)
class ScanResult:
    """The feasible set of U of one window.

    ``verdicts`` sorted by U; ``intervals`` tuple of (lo, hi); ``u_sat_min`` / ``u_sat_robust``
    None when nothing up to ``upper`` works (out of reach); ``t_binding`` the first violation
    time of the largest failing probe below ``u_sat_robust`` (the instant that sets it); ``n_runs``
    closed-loop runs made.
    """

    verdicts: tuple[Verdict, ...]
    intervals: tuple[tuple[float, float], ...]
    u_sat_min: float | None
    u_sat_robust: float | None
    t_binding: float | None
    n_runs: int

    @property
    def n_intervals(self) -> int:
        return len(self.intervals)

    def __repr__(self) -> str:
        from workbench.results import format_number as f

        shown = ", ".join(f"[{f(lo)}, {f(hi)}]" for lo, hi in self.intervals[:4])
        more = f" and {len(self.intervals) - 4} more" if len(self.intervals) > 4 else ""
        return (f"ScanResult: u_sat_min {f(self.u_sat_min)}, u_sat_robust {f(self.u_sat_robust)}, t_binding "
                f"{f(self.t_binding)}; feasible {shown or 'nowhere'}{more}; {len(self.verdicts)} verdicts, "
                f"{self.n_runs} runs")


def scan_values(floor: float, top: float, resolution: float) -> list[float]:
    """``floor + j·δ`` for every j with value < ``top`` (at least the floor itself if < top)."""
    if not resolution > 0:
        raise ValueError("resolution must be > 0")
    n = max(0, int(math.ceil((top - floor) / resolution - 1e-9)))
    return [floor + j * resolution for j in range(n)]


def intervals_of(verdicts: Sequence[Verdict], upper: float) -> tuple[tuple[float, float], ...]:
    """Maximal runs of consecutive feasible verdicts (sorted by U); the run that ends with the
    largest probe reaches ``upper`` when that probe is feasible."""
    vs = sorted(verdicts, key=lambda v: v.U)
    out: list[tuple[float, float]] = []
    lo = None
    for i, v in enumerate(vs):
        if v.feasible and lo is None:
            lo = v.U
        if not v.feasible and lo is not None:
            out.append((lo, vs[i - 1].U))
            lo = None
    if lo is not None:
        out.append((lo, max(upper, vs[-1].U)))
    return tuple(out)


def _gaps(verdicts: Sequence[Verdict], tol: float) -> list[tuple[Verdict, Verdict]]:
    """Neighbouring probes with different verdicts, farther apart than ``tol`` (beyond rounding:
    a gap of δ halved once is tol = δ/2 up to the last bit, and needs no second round)."""
    vs = sorted(verdicts, key=lambda v: v.U)
    return [(a, b) for a, b in zip(vs, vs[1:]) if a.feasible != b.feasible and b.U - a.U > tol * (1 + 1e-9)]


def scan(probe: Callable[[list[float]], list[Verdict]], floor: float, top: float | None, upper: float,
         resolution: float, tolerance: float) -> ScanResult:
    """The scan of ``[floor, upper]`` (see the module docstring).

    Parameters
    ----------
    probe : callable
        ``[U, ...] -> [Verdict, ...]`` (one batch of closed loops).
    floor : float
        The LP bound of the window (first scanned value).
    top : float or None
        max|u| of a run known to work (every U in [top, upper] is that run); None if none is known:
        ``upper`` is then probed first, and the point is out of reach if it fails.
    upper : float
        ``--u-upper``.
    resolution, tolerance : float
        δ of the scan, and the width to which each boundary is refined.
    """
    if not tolerance > 0:
        raise ValueError("tolerance must be > 0")
    verdicts: list[Verdict] = []
    n_runs = 0
    floor = max(0.0, float(floor))
    if top is None or top > upper:
        (v,) = probe([upper])
        n_runs += 1
        if not v.feasible:
            return ScanResult((v,), (), None, None, v.t_violation, n_runs)
        verdicts.append(v)
        top = upper if v.u_used is None else min(upper, v.u_used)
        if top < upper:
            verdicts.append(Verdict(top, True, None, top, "witness"))
    else:
        verdicts.append(Verdict(top, True, None, top, "witness"))
        if upper > top:
            verdicts.append(Verdict(upper, True, None, top, "witness"))
    values = scan_values(min(floor, top), top, resolution)
    if values:
        verdicts.extend(probe(values))
        n_runs += len(values)
    # the floor is a bound along the (145) run, not along every run: while the lowest probe works,
    # extend the scan below it (EXTEND values a batch) until a probe fails or U reaches 0
    while (low := min(verdicts, key=lambda v: v.U)).feasible and low.U > resolution:
        more = [low.U - j * resolution for j in range(1, EXTEND + 1) if low.U - j * resolution > 0]
        verdicts.extend(probe(more))
        n_runs += len(more)
    while gaps := _gaps(verdicts, tolerance):
        mids = [0.5 * (a.U + b.U) for a, b in gaps]
        new = probe(mids)
        n_runs += len(mids)
        verdicts.extend(Verdict(v.U, v.feasible, v.t_violation, v.u_used, "refine") for v in new)
    verdicts.sort(key=lambda v: v.U)
    iv = intervals_of(verdicts, upper)
    u_min = iv[0][0] if iv else None
    u_rob = iv[-1][0] if iv else None
    below = [v for v in verdicts if not v.feasible and u_rob is not None and v.U < u_rob]
    t_bind = below[-1].t_violation if below else None
    return ScanResult(tuple(verdicts), iv, u_min, u_rob, t_bind, n_runs)
