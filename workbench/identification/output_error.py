"""Output-error identification: simulate (157)/(156) on the sample grid and fit the outputs.

The decision vector is ``z = [p_free / scale; q_1; ...; q_E]``: the free model parameters divided
by the magnitude of their initial values (scaled parameters), and per experiment the nuisance
initial angle or pose.  The weighted residual is ``r = w_c (y - yhat)`` per output channel ``c``.

* **Single shooting** (default): Levenberg-Marquardt (Gauss-Newton with Marquardt's diagonal
  damping), exact Jacobians from the CasADi functions of :mod:`.simulate`; bounds by projecting
  each trial point onto the box.
* **Multiple shooting**: the states at nodes every ``interval`` seconds become variables, with
  continuity constraints; solved by constrained Gauss-Newton (see :func:`multiple_shooting`).
  Nodes are initialised from the simulation at the initial guess (``init="data"`` takes the
  measured states, and wheel speeds from central differences, wherever the input is on).  The
  result is then polished by single shooting, whose Jacobian at the solution gives the
  covariance (equal to the reduced multiple-shooting one once the trajectory is continuous).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.identification.simulate import (SPECS, nuisance_names, relative_states, segment_function,
                                               trajectory_function)


@dataclass
class Problem:
    """A configured output-error problem (functions built once, here)."""

    model: str
    output: str
    experiments: tuple
    geometry: list
    eps: float
    n_sub: int
    free: np.ndarray        # bool mask over parameters
    lo: np.ndarray          # parameter bounds
    hi: np.ndarray
    weights: np.ndarray     # per output channel

    def __post_init__(self):
        self.spec = SPECS[self.model]
        self.nq = len(nuisance_names(self.model, self.output))
        self.functions = [trajectory_function(self.model, self.output, e.n, self.n_sub) for e in self.experiments]
        self.dts = [e.dt[None, :] for e in self.experiments]

    def simulate(self, p, Q):
        """Simulated outputs and Jacobians per experiment: list of (Yhat (ny, n), dY)."""
        out = []
        for F, e, dt, q in zip(self.functions, self.experiments, self.dts, Q):
            Y, dY = F(p, q, self.geometry, self.eps, e.u, dt)
            out.append((np.atleast_2d(Y.full()), dY.full()))
        return out

    def residuals(self, p, Q, with_jacobian=True):
        """Stacked weighted residual and Jacobian w.r.t. ``[p (all); q_1; ...; q_E]``."""
        sims = self.simulate(p, Q)
        E, np_, nq = len(sims), self.spec.np, self.nq
        rs, Js = [], []
        for k, ((Y, dY), e) in enumerate(zip(sims, self.experiments)):
            w = np.tile(self.weights, e.n)
            rs.append(w * (e.y - Y).flatten(order="F"))
            if with_jacobian:
                J = np.zeros((dY.shape[0], np_ + E * nq))
                J[:, :np_] = dY[:, :np_]
                J[:, np_ + k * nq: np_ + (k + 1) * nq] = dY[:, np_:]
                Js.append(-w[:, None] * J)
        r = np.concatenate(rs)
        return (r, np.vstack(Js)) if with_jacobian else r


def levenberg_marquardt(fun, z0, lo, hi, max_iter=100, rtol=1e-10):
    """Minimise ``|r(z)|^2`` with ``fun(z) -> (r, J)``, box ``lo <= z <= hi`` by projection.

    Returns ``(z, r, J, iterations, converged)``.
    """
    z = np.clip(np.asarray(z0, float), lo, hi)
    r, J = fun(z)
    cost = float(r @ r)
    lam = 1e-3
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        g = J.T @ r
        H = J.T @ J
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
    return z, r, J, it, converged


def state_guess(model, output, e, q, geometry):
    """Relative states at every sample of ``e`` from the data (for multiple-shooting nodes)."""
    from workbench.identification.equation_error import d1, wheel_speeds

    spec = SPECS[model]
    X = np.zeros((spec.nx, e.n))
    for i, v in relative_states(model, output, e.y, q).items():
        X[i] = v
    if model == "servo" and output == "angle":
        X[1, 1:-1] = d1(e.t, e.y[0])
    if model == "wmr":
        from workbench.identification.data import Geometry

        _, wR, wL = wheel_speeds(e, Geometry(*geometry))
        X[3, 1:-1], X[4, 1:-1] = wR, wL
    return X


def multiple_shooting(problem: Problem, p0, Q0, scale, interval: float, max_iter=100, init="simulation"):
    """Fit by multiple shooting with a constrained Gauss-Newton method (Bock's).

    Variables: scaled free parameters, nuisances, and the (scaled) states at nodes every
    ``interval`` seconds of each experiment (the first node of each experiment is rest).  Each
    iteration solves the KKT system of ``min |r + J d|^2 + lam |D d|^2  s.t.  c + C d = 0`` with
    exact CasADi Jacobians ``J, C`` (one mapped CasADi call per segment length), and accepts a
    step by a simple filter: less misfit with bounded infeasibility (max |c| <= 1e-2),
    or halved infeasibility (Levenberg-Marquardt damping otherwise).

    Returns ``(p, Q, iterations, converged)``.
    """
    from workbench.identification.simulate import segment_residual_function

    spec = problem.spec
    nx, nq = spec.nx, problem.nq
    free = np.flatnonzero(problem.free)
    nf = free.size
    w0 = [np.asarray(p0, float)[free] / scale[free]]
    layout, col = [], nf          # per experiment: (e, q column, [(start, end, node column or None)], xscale)
    for e, q0 in zip(problem.experiments, Q0):
        qcol = col
        w0.append(np.asarray(q0, float))
        col += nq
        m = max(2, int(round(interval / float(np.median(np.diff(e.t))))))
        starts = list(range(0, e.n, m))
        if e.n - starts[-1] < 2 and len(starts) > 1:
            starts.pop()
        Xg = np.asarray(segment_function(problem.model, e.n, problem.n_sub)(
            np.zeros(nx), p0, problem.geometry, problem.eps, e.u, e.dt[None, :])[0])
        if init == "data":
            Xd = state_guess(problem.model, problem.output, e, q0, problem.geometry)
            Xg = np.where(np.abs(e.u).max(axis=0) > 0, Xd, Xg)
        xscale = np.maximum(np.abs(Xg).max(axis=1), 1.0)
        segs = []
        for k, s in enumerate(starts):
            end = starts[k + 1] if k + 1 < len(starts) else e.n
            if k > 0:
                segs.append((s, end, col))
                w0.append(Xg[:, s] / xscale)
                col += nx
            else:
                segs.append((s, end, None))
        layout.append((e, qcol, segs, xscale))
    nz = col
    nc = sum(len(segs) - 1 for _, _, segs, _ in layout) * nx
    wts = np.asarray(problem.weights, float)

    # group the segments by length: one mapped CasADi call per group and iteration
    groups = {}
    for ei, (e, qcol, segs, xscale) in enumerate(layout):
        for si, (s, end, ncol) in enumerate(segs):
            groups.setdefault(end - s, []).append((ei, si))
    mapped = {L: (segment_residual_function(problem.model, problem.output, L, problem.n_sub).map(len(idx)), idx)
              for L, idx in groups.items()}
    nzs = nx + spec.np + nq

    def ev(x):
        p = np.array(p0, float)
        p[free] = x[:nf] * scale[free]
        out = {}
        for L, (Gm, idx) in mapped.items():
            X0, Qs, Us, Ds = [], [], [], []
            for ei, si in idx:
                e, qcol, segs, xscale = layout[ei]
                s, end, ncol = segs[si]
                X0.append(np.zeros(nx) if ncol is None else x[ncol:ncol + nx] * xscale)
                Qs.append(x[qcol:qcol + nq])
                Us.append(e.u[:, s:end])
                Ds.append(e.dt[None, s:end])
            Y, xe, dY, dxe = (v.full() for v in Gm(np.column_stack(X0), p, np.column_stack(Qs) if nq else
                                                   np.zeros((0, len(idx))), problem.geometry, problem.eps,
                                                   np.hstack(Us), np.hstack(Ds)))
            for k, key in enumerate(idx):
                out[key] = (Y[:, k * L:(k + 1) * L], xe[:, k], dY[:, k * nzs:(k + 1) * nzs],
                            dxe[:, k * nzs:(k + 1) * nzs])
        rs, Js, cs, Cs = [], [], [], []
        for ei, (e, qcol, segs, xscale) in enumerate(layout):
            prev = None
            for si, (s, end, ncol) in enumerate(segs):
                Y, xe, dY, dxe = out[(ei, si)]
                wv = np.tile(wts, end - s)
                rs.append(wv * (e.y[:, s:end] - Y).flatten(order="F"))
                J = np.zeros((wv.size, nz))
                J[:, :nf] = -wv[:, None] * dY[:, nx + free] * scale[free]
                J[:, qcol:qcol + nq] = -wv[:, None] * dY[:, nx + spec.np:]
                if ncol is not None:
                    J[:, ncol:ncol + nx] = -wv[:, None] * dY[:, :nx] * xscale
                    # continuity of the previous segment's end with this node
                    pe, pdx, pcol = prev
                    cs.append(pe / xscale - x[ncol:ncol + nx])
                    C = np.zeros((nx, nz))
                    C[:, :nf] = pdx[:, nx + free] * scale[free] / xscale[:, None]
                    if pcol is not None:
                        C[:, pcol:pcol + nx] = pdx[:, :nx] * xscale / xscale[:, None]
                    C[:, ncol:ncol + nx] -= np.eye(nx)
                    Cs.append(C)
                Js.append(J)
                prev = (xe.ravel(), dxe, ncol)
        return (np.concatenate(rs), np.concatenate(cs) if cs else np.zeros(0), np.vstack(Js),
                np.vstack(Cs) if Cs else np.zeros((0, nz)))

    lo = np.full(nz, -np.inf)
    hi = np.full(nz, np.inf)
    lo[:nf], hi[:nf] = problem.lo[free] / scale[free], problem.hi[free] / scale[free]
    x = np.clip(np.concatenate(w0), lo, hi)

    rv, cv, J, C = ev(x)
    lam, converged, it, htol, hcap = 1e-3, False, 0, 1e-7, 1e-2
    for it in range(1, max_iter + 1):
        H = J.T @ J
        D = np.maximum(np.diag(H), 1e-12 * max(np.diag(H).max(), 1e-300))
        grad = J.T @ rv
        f, h = 0.5 * rv @ rv, np.abs(cv).max(initial=0.0)
        accepted = False
        while lam < 1e14:
            K = np.block([[H + lam * np.diag(D), C.T], [C, np.zeros((nc, nc))]])
            try:
                dx = np.linalg.solve(K, -np.concatenate([grad, cv]))[:nz]
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            xn = np.clip(x + dx, lo, hi)
            with np.errstate(all="ignore"):
                rn, cn, Jn, Cn = ev(xn)
                fn, hn = 0.5 * rn @ rn, np.abs(cn).max(initial=0.0)
            # filter acceptance: less misfit with bounded infeasibility, or much more feasible
            if np.isfinite(fn) and np.isfinite(hn) and ((fn <= f and hn <= max(hcap, h)) or
                                                        (hn <= 0.5 * h and fn <= f + 0.5 * abs(f) + 1e-12)):
                step = np.max(np.abs(xn - x) / (1 + np.abs(x)))
                decrease = f - fn
                x, rv, cv, J, C = xn, rn, cn, Jn, Cn
                lam = max(lam / 3, 1e-12)
                accepted = True
                break
            lam *= 4
        if not accepted:
            converged = h < htol
            break
        if (step < 1e-10 or 0 <= decrease <= 1e-10 * f) and np.abs(cv).max(initial=0.0) < htol:
            converged = True
            break
    p_out = np.array(p0, float)
    p_out[free] = x[:nf] * scale[free]
    Q = [x[qcol:qcol + nq] for _, qcol, _, _ in layout]
    return p_out, Q, it, bool(converged)


def substeps_for(dts, p0, model, eps, h_max=0.01):
    """Default RK4 substeps per hold interval: ``h <= min(h_max, 0.5 / lambda)`` with ``lambda``
    the fastest rate of the initial model, ``a2 + |a3|/eps`` (at most 16 substeps)."""
    names = SPECS[model].param_names
    rate = max([abs(p0[i]) + abs(p0[i + 1]) / eps for i, n in enumerate(names) if n.startswith("a2")] + [1e-9])
    h = min(h_max, 0.5 / rate)
    return min(16, max(1, math.ceil(max(float(np.max(d)) for d in dts) / h - 1e-9)))
