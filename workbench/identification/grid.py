"""Simulation grids: the sample grid, refined where the sign of a speed switches.

The Coulomb term ``a3 sgn(omega)`` of (157) is discontinuous at ``omega = 0``.  A fixed-step RK4
step that starts at rest (or lets a speed cross zero) evaluates the sign at the wrong stages and
makes an error of first order in the step: on 25 Hz servo data with 10 ms steps it biases a1 and
a2 by about +0.02 %, which does not shrink with the noise.  The sound fix used here: the hold
intervals where the sign can switch are split into pieces of at most ``piece`` seconds (the input
stays held, so this is exact ZOH), and only there.  Those intervals are

* the interval at and after every input change (a start from rest, a reversal), and
* any interval over which a simulated speed changes sign or starts from zero while the input is on
  (found from a simulation at the current estimate, see :func:`speed_switch_flags`).

Together with a continuation of the smoothing width ``eps`` from 0.05 to 1e-3 rad/s this removes
the bias (measured: model error at the truth 2.2e-4 rad -> 5.8e-6 rad on ``servo-multi`` data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: refined pieces are at most this long (s)
REFINED_PIECE = 1e-3
#: intervals refined after each input change
INTERVALS_AFTER_CHANGE = 2


@dataclass(frozen=True)
class SimulationGrid:
    """Held inputs ``u`` (nu, m) and interval lengths ``dt`` (1, m) of a (refined) grid, and the
    indices ``samples`` (n,) of the measured samples among its m points."""

    u: np.ndarray
    dt: np.ndarray
    samples: np.ndarray

    @property
    def m(self) -> int:
        return int(self.dt.shape[1])

    @property
    def refined(self) -> bool:
        return self.m != self.samples.size


def sample_grid(e) -> SimulationGrid:
    return SimulationGrid(e.u, e.dt[None, :], np.arange(e.n))


def change_flags(e) -> np.ndarray:
    """Intervals ``k`` at and just after an input change (or the first sample)."""
    ch = np.r_[np.any(e.u[:, 0] != 0), np.any(np.diff(e.u, axis=1) != 0, axis=0)]
    flag = ch.copy()
    for k in range(1, INTERVALS_AFTER_CHANGE):
        flag[k:] |= ch[:-k]
    flag[-1] = False
    return flag


def speed_switch_flags(speeds: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Intervals over which a simulated speed (rows of ``speeds`` at the samples) changes sign,
    or leaves zero while the input is on."""
    s = np.sign(speeds)
    flag = np.any((s[:, :-1] != s[:, 1:]) & np.any(u[:, :-1] != 0, axis=0), axis=0)
    return np.r_[flag, False]


def refined_grid(e, flags: np.ndarray, piece: float = REFINED_PIECE) -> SimulationGrid:
    """Split every flagged interval of ``e`` into equal pieces of at most ``piece`` seconds."""
    dt = e.dt
    m = np.where(flags, np.maximum(1, np.ceil(dt / piece - 1e-9)).astype(int), 1)
    m[-1] = 1
    samples = np.r_[0, np.cumsum(m)[:-1]]
    rep = np.repeat(np.arange(e.n), m)
    return SimulationGrid(e.u[:, rep], (dt / m)[rep][None, :], samples)


def piece_for(dt_max: float, n_sub: int, h_fine: float = 2.5e-4) -> float:
    """Piece length so that a refined RK4 substep is at most ``h_fine`` (0.25 ms)."""
    return max(min(REFINED_PIECE, n_sub * h_fine), dt_max / 10000) if math.isfinite(dt_max) else REFINED_PIECE
