"""Output-error identification: simulate (157)/(156) on the sample grid and fit the outputs.

The decision vector is ``z = [p_free / scale; q_1; ...; q_E]``: the free model parameters divided
by the magnitude of their initial values (scaled parameters), and per experiment the nuisance
initial angle or pose.  The weighted residual is ``r = w_c f_k (y - yhat)`` per output channel
``c`` and frame ``k`` (``f_k`` are the Huber weights of iteratively reweighted least squares, 1
for least squares).

* **Single shooting** (default): Levenberg-Marquardt (Gauss-Newton with Marquardt's diagonal
  damping), exact Jacobians from the CasADi functions of :mod:`.simulate`; bounds by projecting
  each trial point onto the box (:func:`levenberg_marquardt`).
* **Multiple shooting**: :mod:`.multiple_shooting` (CasADi ``nlpsol``, gap constraints,
  Gauss-Newton Hessian).

Simulations run on the (possibly refined) grids of :mod:`.grid`; long experiments (at least
``JIT_MIN_POINTS`` grid points) use the compiled sensitivity function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.codegen.compile import jit
from workbench.identification.grid import SimulationGrid, sample_grid
from workbench.identification.options import Model
from workbench.identification.simulate import (SPECS, evaluate, jacobian_rows, nuisance_names, segment_function,
                                               sensitivity_function)

SPEED_STATES = {Model.SERVO: (1,), Model.WMR: (3, 4)}
#: experiments simulated on at least this many grid points get their sensitivity function compiled
#: (:func:`workbench.codegen.compile.jit`, disk-cached): measured 8x faster evaluation against a
#: cold compile of about 4 s, which pays off from about 1e4 points; shorter files stay interpreted
JIT_MIN_POINTS = 20_000


@dataclass
class Problem:
    """A configured output-error problem (functions built once, here)."""

    model: Model
    output: str
    experiments: tuple
    geometry: list
    eps: float
    n_sub: int
    free: np.ndarray        # bool mask over parameters
    lo: np.ndarray          # parameter bounds
    hi: np.ndarray
    weights: np.ndarray     # per output channel
    grids: tuple = None     # SimulationGrid per experiment (default: the sample grids)
    frame_weights: list = field(default=None)  # per experiment (ny, n) IRLS weights, or None

    def __post_init__(self):
        self.spec = SPECS[self.model]
        self.nq = len(nuisance_names(self.model, self.output))
        if self.grids is None:
            self.grids = tuple(sample_grid(e) for e in self.experiments)
        ny = self.experiments[0].y.shape[0]
        # each experiment is exactly at rest until its input first acts (tanh 0 = 0): simulate from there
        self._on, self._sim, self._rows, self.functions = [], [], [], []
        for e, g in zip(self.experiments, self.grids):
            on = int(np.flatnonzero(np.any(e.u != 0, axis=0))[0])
            a = int(g.samples[on])
            sim = SimulationGrid(g.u[:, a:], g.dt[:, a:], g.samples[on:] - a)
            self._on.append(on)
            self._sim.append(sim)
            self._rows.append((sim.samples[:, None] * ny + np.arange(ny)).ravel())
            F = sensitivity_function(self.model, self.output, sim.m, self.n_sub)
            self.functions.append(jit(F) if sim.m >= JIT_MIN_POINTS else F)

    def simulate(self, p, Q):
        """Simulated outputs and Jacobians per experiment: list of (Yhat (ny, n), dY)."""
        out = []
        for F, g, q, rows, on in zip(self.functions, self._sim, Q, self._rows, self._on):
            Y, H = evaluate(F, p, q, self.geometry, self.eps, g.u, g.dt)
            dY = jacobian_rows(H, Y.shape[0], g.m)
            if g.refined:
                Y, dY = Y[:, g.samples], dY[rows]
            if on:
                ny = Y.shape[0]
                rest = np.tile(np.asarray(q, float).reshape(-1, 1)[:ny], (1, on)) if self.nq else np.zeros((ny, on))
                drest = np.zeros((ny * on, dY.shape[1]))
                if self.nq:
                    drest[:, self.spec.np:] = np.tile(np.eye(ny, self.nq), (on, 1))
                Y, dY = np.hstack([rest, Y]), np.vstack([drest, dY])
            out.append((Y, dY))
        return out

    def speeds(self, p) -> list:
        """Simulated motor speeds (rows) at the samples of each experiment, from rest."""
        out = []
        for g in self.grids:
            S = segment_function(self.model, g.m, self.n_sub)
            X = evaluate(S, np.zeros(self.spec.nx), p, self.geometry, self.eps, g.u, g.dt)[0]
            out.append(X[list(SPEED_STATES[self.model])][:, g.samples])
        return out

    def channel_weights(self, k: int, n: int) -> np.ndarray:
        w = np.tile(self.weights, n)
        if self.frame_weights is not None:
            w = w * self.frame_weights[k].flatten(order="F")
        return w

    def residuals(self, p, Q, with_jacobian=True):
        """Stacked weighted residual and Jacobian w.r.t. ``[p (all); q_1; ...; q_E]``."""
        sims = self.simulate(p, Q)
        E, np_, nq = len(sims), self.spec.np, self.nq
        rs, Js = [], []
        for k, ((Y, dY), e) in enumerate(zip(sims, self.experiments)):
            w = self.channel_weights(k, e.n)
            rs.append(w * (e.y - Y).flatten(order="F"))
            if with_jacobian:
                J = np.zeros((dY.shape[0], np_ + E * nq))
                J[:, :np_] = dY[:, :np_]
                J[:, np_ + k * nq: np_ + (k + 1) * nq] = dY[:, np_:]
                Js.append(-w[:, None] * J)
        r = np.concatenate(rs)
        return (r, np.vstack(Js)) if with_jacobian else r

    def raw_residuals(self, p, Q) -> list:
        """Unweighted ``y - yhat`` (ny, n) per experiment."""
        return [e.y - Y for (Y, _), e in zip(self.simulate(p, Q), self.experiments)]


@dataclass(frozen=True)
class LMResult:
    """Outcome of :func:`levenberg_marquardt`."""

    z: np.ndarray
    r: np.ndarray
    J: np.ndarray
    iterations: int
    converged: bool


def levenberg_marquardt(fun, z0, lo, hi, max_iter=100, rtol=1e-10) -> LMResult:
    """Minimise ``|r(z)|^2`` with ``fun(z) -> (r, J)``, box ``lo <= z <= hi`` by projection."""
    z = np.clip(np.asarray(z0, float), lo, hi)
    r, J = fun(z)
    cost = float(r @ r)
    lam = 1e-3
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        g = J.T @ r
        H = J.T @ J
        if not (np.isfinite(cost) and np.all(np.isfinite(H))):
            break
        D = np.maximum(np.diag(H), 1e-12 * max(np.diag(H).max(), 1e-300))
        improved = False
        while lam < 1e14:
            try:
                dz = np.linalg.solve(H + lam * np.diag(D), -g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            zn = np.clip(z + dz, lo, hi)
            with np.errstate(all="ignore"):  # a trial step may blow up the simulation: it is rejected
                rn, Jn = fun(zn)
                cn = float(rn @ rn)
            if np.isfinite(cn) and cn <= cost:
                step = np.max(np.abs(zn - z) / (1.0 + np.abs(z)))
                decrease = cost - cn
                z, r, J, cost = zn, rn, Jn, cn
                lam = max(lam / 3, 1e-12)
                improved = True
                break
            lam *= 4
        if not improved:
            converged = True  # no descent left at this damping: a (local) minimum to precision
            break
        if decrease <= rtol * max(cost, 1e-300) or step < 1e-12:
            converged = True
            break
    return LMResult(z, r, J, it, converged)


def substeps_for(dts, p0, model, eps, h_max=0.01):
    """Default RK4 substeps per hold interval: ``h <= min(h_max, 0.5 / lambda)`` with ``lambda``
    the fastest rate of the initial model, ``a2 + |a3|/eps`` (at most 16 substeps)."""
    names = SPECS[model].param_names
    rate = max([abs(p0[i]) + abs(p0[i + 1]) / eps for i, n in enumerate(names) if n.startswith("a2")] + [1e-9])
    h = min(h_max, 0.5 / rate)
    return min(16, max(1, math.ceil(max(float(np.max(d)) for d in dts) / h - 1e-9)))
