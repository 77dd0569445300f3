"""Output error by multiple shooting through CasADi ``nlpsol`` (IPOPT, Gauss-Newton Hessian).

The transcription of CasADi's ``sysid.py`` example: the states at nodes every ``interval``
seconds of each experiment become variables (scaled by the trajectory's magnitude); each segment
is simulated from its node by RK4 on the experiment's (refined) grid; the gaps
``x_end(segment k) - node(k+1)`` are equality constraints; the objective is ``1/2 |r|^2`` of the
weighted output residuals; the Hessian of the Lagrangian given to IPOPT is the Gauss-Newton
matrix ``sigma J^T J`` (the constraint curvature is dropped).  Each experiment is at rest until
its input first acts; the first segment starts there from rest.  Nodes start from the
simulation at the initial guess.

Derivatives: the objective and constraints are the plain segment simulations of
:func:`~.simulate.segment_function`; their derivatives (the residual Jacobian ``J``, the gap
Jacobian, ``grad f = J^T r`` and ``J^T J``) are given to ``nlpsol`` as its ``grad_f``, ``jac_g``
and ``hess_lag`` functions, assembled from the exact per-segment sensitivities of
:func:`~.simulate.segment_sensitivity_function` (propagated with the state in one SX step)
instead of CasADi's algorithmic differentiation of the MX graph -- the same derivatives, with no
symbolic Jacobian to build.  The three are callbacks sharing one sweep per point
(:class:`_SharedSweep`): IPOPT asks for all three at each new iterate.

The result is not polished: the caller takes the covariance from the single-shooting Jacobian at
the solution (equal to the reduced multiple-shooting one once the gaps are closed).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.identification.simulate import output_map, segment_function, segment_sensitivity_function

IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                 "ipopt.acceptable_tol": 1e-6, "ipopt.mu_strategy": "adaptive",
                 "show_eval_warnings": False}


@dataclass(frozen=True)
class MultipleShootingResult:
    """Parameters and nuisances at the solution, with the solver's statistics."""

    p: np.ndarray
    Q: list
    iterations: int
    converged: bool
    status: str
    nodes: int
    max_gap: float


class _SharedSweep:
    """The residual, its Jacobian, the gaps and their Jacobian from one sensitivity sweep, kept
    for the last point: IPOPT asks ``grad_f``, ``jac_g`` and ``hess_lag`` at the same point, and
    each would otherwise repeat the sweep."""

    def __init__(self, fn: ca.Function):
        self.fn, self.key, self.values = fn, None, None

    def at(self, x) -> list:
        x = np.asarray(ca.DM(x)).ravel()
        key = x.tobytes()
        if key != self.key:
            self.values, self.key = self.fn.call([x]), key
        return self.values


class _Oracle(ca.Callback):
    """One of ``nlpsol``'s derivative functions, computed from :class:`_SharedSweep`."""

    def __init__(self, name, shared, names_in, sp_in, names_out, sp_out, compute):
        ca.Callback.__init__(self)
        self.shared, self.names_in, self.sp_in, self.names_out, self.sp_out = shared, names_in, sp_in, names_out, sp_out
        self.compute = compute
        self.construct(name, {})

    def get_n_in(self):
        return len(self.sp_in)

    def get_n_out(self):
        return len(self.sp_out)

    def get_name_in(self, i):
        return self.names_in[i]

    def get_name_out(self, i):
        return self.names_out[i]

    def get_sparsity_in(self, i):
        return self.sp_in[i]

    def get_sparsity_out(self, i):
        return self.sp_out[i]

    def eval(self, args):
        return self.compute(self.shared.at(args[0]), args)


def _selector(rows: int, cols, n: int, values) -> ca.DM:
    """A sparse ``rows x n`` matrix with ``values[i]`` at ``(i, cols[i])`` (zero columns: ``-1``)."""
    keep = [i for i, c in enumerate(cols) if c >= 0]
    sp = ca.Sparsity.triplet(rows, n, keep, [int(cols[i]) for i in keep])
    return ca.DM(sp, [float(values[i]) for i in keep])


@dataclass(frozen=True)
class _Nodes:
    """One experiment's share of the decision vector: the sample ``on`` where its input first acts
    (the first segment starts there from rest), the grid indices bounding its segments, the
    states' scale, the column of its nuisances ``q`` and the first column of each node after the
    first segment."""

    on: int
    bounds: list
    xscale: np.ndarray
    qcol: int
    nodes: list


def _layout(problem, p0, Q0, interval: float, free, scale) -> tuple:
    """The decision vector ``[p_free / scale; per experiment q_k, then its nodes]``: ``(nodes per
    experiment, start, lower bounds, upper bounds, length)``; nodes start from the simulation at
    ``p0``."""
    nx, nq = problem.spec.nx, problem.nq
    layout, V0, lbv, ubv, n = [], [p0[free] / scale[free]], [problem.lo[free] / scale[free]], \
        [problem.hi[free] / scale[free]], free.size
    for e, grid, q0 in zip(problem.experiments, problem.grids, Q0):
        step = max(2, int(round(interval / float(np.median(np.diff(e.t))))))
        # the state is exactly rest until the input first acts (tanh 0 = 0): the first segment
        # starts there.  Simulating the rest period would overflow the adjoints of reverse-mode
        # derivatives (with Table 4's a3 < 0 the smoothed rest state is unstable), and a node
        # there would be hugely sensitive.
        on = int(np.flatnonzero(np.any(e.u != 0, axis=0))[0])
        starts = [on] + list(range(on + step, e.n, step))
        if e.n - starts[-1] < 2 and len(starts) > 1:
            starts.pop()
        bounds = [int(grid.samples[s]) for s in starts] + [grid.m]
        Xg = np.asarray(segment_function(problem.model, grid.m, problem.n_sub)(
            np.zeros(nx), p0, problem.geometry, problem.eps, grid.u, grid.dt)[0])
        xscale = np.maximum(np.abs(Xg).max(axis=1), 1.0)
        qcol = n
        V0.append(np.asarray(q0, float))
        n += nq
        nodes = []
        for a in bounds[1:-1]:
            nodes.append(n)
            V0.append(Xg[:, a] / xscale)
            n += nx
        layout.append(_Nodes(on, bounds, xscale, qcol, nodes))
    lbv += [np.full(n - free.size, -np.inf)]
    ubv += [np.full(n - free.size, np.inf)]
    return layout, V0, lbv, ubv, n


def _experiment_terms(problem, k: int, lay: _Nodes, V, p, Mp, n: int, out: dict) -> None:
    """Experiment ``k``'s residuals (plain and from the sensitivity sweep), their Jacobian, the
    gaps between its segments and their Jacobian, appended to the lists of ``out``."""
    nx, nq, np_ = problem.spec.nx, problem.nq, problem.spec.np
    e, grid, g = problem.experiments[k], problem.grids[k], problem.geometry
    q = V[lay.qcol:lay.qcol + nq]
    Mq = _selector(nq, np.arange(lay.qcol, lay.qcol + nq), n, np.ones(nq))
    w = problem.channel_weights(k, e.n).reshape(e.n, -1).T   # (ny, n)
    ny = w.shape[0]
    if lay.on > 0:
        Yr = output_map(problem.model, problem.output, ca.MX.zeros(nx, lay.on), q)
        r0 = ca.vec(ca.DM(w[:, :lay.on]) * (ca.DM(e.y[:, :lay.on]) - Yr))
        out["res"].append(r0)
        out["res_s"].append(r0)
        out["jac_r"].append(ca.jacobian(r0, V))
    prev = None
    for j, (a, b) in enumerate(zip(lay.bounds[:-1], lay.bounds[1:])):
        if j > 0:
            node = lay.nodes[j - 1]
            x_start = V[node:node + nx] * lay.xscale
            Mx = _selector(nx, np.arange(node, node + nx), n, lay.xscale)
        else:
            x_start, Mx = ca.DM.zeros(nx), ca.DM(nx, n)
        M = ca.vertcat(Mx, Mp, Mq)     # d[x0; p; q]/dV
        idx = np.flatnonzero((grid.samples >= a) & (grid.samples < b))
        cols = (grid.samples[idx] - a).tolist()
        rows = [c * ny + i for c in cols for i in range(ny)]
        wv = ca.DM(w[:, idx].flatten(order="F"))
        yv = ca.DM(e.y[:, idx].flatten(order="F"))
        X, x_end = segment_function(problem.model, b - a, problem.n_sub)(
            x_start, p, g, problem.eps, grid.u[:, a:b], grid.dt[:, a:b])
        out["res"].append(wv * (yv - ca.vec(output_map(problem.model, problem.output, X[:, cols], q))))
        Y, DT, xe, dxe = segment_sensitivity_function(problem.model, problem.output, b - a, problem.n_sub)(
            x_start, p, q, g, problem.eps, grid.u[:, a:b], grid.dt[:, a:b])
        out["res_s"].append(wv * (yv - ca.vec(Y[:, cols])))
        out["jac_r"].append(-ca.mtimes(ca.diag(wv), ca.mtimes(DT[:, rows].T, M)))
        if j > 0:
            node = lay.nodes[j - 1]
            sel = _selector(nx, np.arange(node, node + nx), n, np.ones(nx))
            out["gaps"].append(prev[0] / lay.xscale - V[node:node + nx])
            out["gaps_s"].append(prev[1] / lay.xscale - V[node:node + nx])
            out["jac_g"].append(ca.mtimes(ca.diag(ca.DM(1 / lay.xscale)), ca.mtimes(prev[2], prev[3])) - sel)
        prev = (x_end, xe, dxe, M[:nx + np_, :])


def _derivatives(shared: _SharedSweep, V, n: int, n_gaps: int, Jg, J) -> dict:
    """``nlpsol``'s ``grad_f``, ``jac_g`` and ``hess_lag`` (the Gauss-Newton ``sigma J^T J``),
    each an :class:`_Oracle` on the shared sweep."""
    H = ca.triu(ca.mtimes(J.T, J)).sparsity()
    return {
        "grad_f": _Oracle("nlp_grad_f", shared, ["x", "p"], [V.sparsity(), ca.Sparsity(0, 1)], ["f", "grad_f_x"],
                          [ca.Sparsity.dense(1, 1), ca.Sparsity.dense(n, 1)],
                          lambda v, a: [0.5 * float(ca.dot(v[0], v[0])), ca.densify(ca.mtimes(v[1].T, v[0]))]),
        "jac_g": _Oracle("nlp_jac_g", shared, ["x", "p"], [V.sparsity(), ca.Sparsity(0, 1)], ["g", "jac_g_x"],
                         [ca.Sparsity.dense(n_gaps, 1), Jg.sparsity()], lambda v, a: [v[2], v[3]]),
        "hess_lag": _Oracle("nlp_hess_l", shared, ["x", "p", "lam_f", "lam_g"],
                            [V.sparsity(), ca.Sparsity(0, 1), ca.Sparsity.dense(1, 1),
                             ca.Sparsity.dense(n_gaps, 1)], ["hess_gamma_x_x"], [H],
                            lambda v, a: [ca.project(float(a[2]) * ca.triu(ca.mtimes(v[1].T, v[1])), H)]),
    }


def multiple_shooting(problem, p0, Q0, interval: float, max_iter: int = 200) -> MultipleShootingResult:
    """Fit ``problem`` (:class:`~.output_error.Problem`) by multiple shooting from ``p0, Q0``."""
    np_ = problem.spec.np
    p0 = np.asarray(p0, float)
    free = np.flatnonzero(problem.free)
    scale = np.where(np.abs(p0) > 0, np.abs(p0), 1.0)
    layout, V0, lbv, ubv, n = _layout(problem, p0, Q0, interval, free, scale)
    V = ca.MX.sym("V", n)
    # p = p0 + (scaled free parameters): its Jacobian w.r.t. V is the constant Mp
    pcols = np.full(np_, -1)
    pcols[free] = np.arange(free.size)
    Mp = _selector(np_, pcols, n, scale)
    p = ca.DM(np.where(problem.free, 0.0, p0)) + ca.mtimes(Mp, V)
    terms = {k: [] for k in ("res", "res_s", "jac_r", "gaps", "gaps_s", "jac_g")}
    for k, lay in enumerate(layout):
        _experiment_terms(problem, k, lay, V, p, Mp, n, terms)
    r, r_s, J = ca.vertcat(*terms["res"]), ca.vertcat(*terms["res_s"]), ca.vertcat(*terms["jac_r"])
    gaps = terms["gaps"]
    gvec = ca.vertcat(*gaps) if gaps else ca.MX(0, 1)
    gvec_s = ca.vertcat(*terms["gaps_s"]) if gaps else ca.MX(0, 1)
    Jg = ca.vertcat(*terms["jac_g"]) if gaps else ca.MX(0, n)
    shared = _SharedSweep(ca.Function("sweep", [V], [r_s, J, gvec_s, Jg]))
    opts = dict(IPOPT_OPTIONS, **_derivatives(shared, V, n, gvec.numel(), Jg, J))
    opts["ipopt.max_iter"] = int(max_iter)
    solver = ca.nlpsol("ms", "ipopt", {"x": V, "f": 0.5 * ca.dot(r, r), "g": gvec}, opts)
    sol = solver(x0=np.concatenate(V0), lbx=np.concatenate(lbv), ubx=np.concatenate(ubv), lbg=0, ubg=0)
    stats = solver.stats()
    x = np.asarray(sol["x"]).ravel()
    p_out = p0.copy()
    p_out[free] = x[:free.size] * scale[free]
    Q = [x[lay.qcol:lay.qcol + problem.nq] for lay in layout]
    gap = float(np.max(np.abs(np.asarray(sol["g"])), initial=0.0)) if gaps else 0.0
    return MultipleShootingResult(p_out, Q, int(stats.get("iter_count", 0)), bool(stats.get("success", False)),
                                  str(stats.get("return_status", "")), sum(len(lay.nodes) for lay in layout), gap)
