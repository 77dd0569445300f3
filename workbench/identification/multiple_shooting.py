"""Output error by multiple shooting through CasADi ``nlpsol`` (IPOPT, Gauss-Newton Hessian).

The transcription of CasADi's ``sysid.py`` example: the states at nodes every ``interval``
seconds of each experiment become variables (scaled by the trajectory's magnitude); each segment
is simulated from its node by the RK4 ``mapaccum`` of :mod:`.simulate` on the experiment's
(refined) grid; the gaps ``x_end(segment k) - node(k+1)`` are equality constraints; the objective
is ``1/2 |r|^2`` of the weighted output residuals; the Hessian of the Lagrangian given to IPOPT is
the Gauss-Newton matrix ``sigma J^T J`` (the constraint curvature is dropped).  Each experiment is
at rest until its input first acts; the first segment starts there from rest.  Nodes start from the simulation at the initial guess.

The result is not polished: the caller takes the covariance from the single-shooting Jacobian at
the solution (equal to the reduced multiple-shooting one once the gaps are closed).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.identification.simulate import output_map, segment_function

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


def multiple_shooting(problem, p0, Q0, interval: float, max_iter: int = 200) -> MultipleShootingResult:
    """Fit ``problem`` (:class:`~.output_error.Problem`) by multiple shooting from ``p0, Q0``."""
    spec = problem.spec
    nx, nq = spec.nx, problem.nq
    p0 = np.asarray(p0, float)
    free = np.flatnonzero(problem.free)
    scale = np.where(np.abs(p0) > 0, np.abs(p0), 1.0)
    zp = ca.MX.sym("zp", free.size)
    p = ca.vertcat(*[zp[list(free).index(i)] * scale[i] if i in free else ca.DM(p0[i]) for i in range(spec.np)])
    V, V0, lbv, ubv = [zp], [p0[free] / scale[free]], [problem.lo[free] / scale[free]], [problem.hi[free] / scale[free]]
    res, gaps, qsyms, nodes = [], [], [], 0
    g = problem.geometry
    for k, (e, grid, q0) in enumerate(zip(problem.experiments, problem.grids, Q0)):
        q = ca.MX.sym(f"q{k}", nq)
        qsyms.append(q)
        V.append(q)
        V0.append(np.asarray(q0, float))
        lbv.append(np.full(nq, -np.inf))
        ubv.append(np.full(nq, np.inf))
        step = max(2, int(round(interval / float(np.median(np.diff(e.t))))))
        # the state is exactly rest until the input first acts (tanh 0 = 0): the first segment
        # starts there.  Simulating the rest period would overflow the adjoints of reverse-mode
        # derivatives (with Table 4's a3 < 0 the smoothed rest state is unstable), and a node
        # there would be hugely sensitive.
        on = int(np.flatnonzero(np.any(e.u != 0, axis=0))[0])
        starts = [on] + list(range(on + step, e.n, step))
        if e.n - starts[-1] < 2 and len(starts) > 1:
            starts.pop()
        w = problem.channel_weights(k, e.n).reshape(e.n, -1).T   # (ny, n)
        if on > 0:
            Yr = output_map(problem.model, problem.output, ca.MX.zeros(nx, on), q)
            res.append(ca.vec(ca.DM(w[:, :on]) * (ca.DM(e.y[:, :on]) - Yr)))
        bounds = [int(grid.samples[s]) for s in starts] + [grid.m]
        Xg = np.asarray(segment_function(problem.model, grid.m, problem.n_sub)(
            np.zeros(nx), p0, g, problem.eps, grid.u, grid.dt)[0])
        xscale = np.maximum(np.abs(Xg).max(axis=1), 1.0)
        x_start, prev_end = ca.DM.zeros(nx), None
        for j, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            if j > 0:
                s = ca.MX.sym(f"s{k}_{j}", nx)
                V.append(s)
                V0.append(Xg[:, a] / xscale)
                lbv.append(np.full(nx, -np.inf))
                ubv.append(np.full(nx, np.inf))
                x_start = s * xscale
                gaps.append(prev_end / xscale - s)
                nodes += 1
            X, x_end = segment_function(problem.model, b - a, problem.n_sub)(
                x_start, p, g, problem.eps, grid.u[:, a:b], grid.dt[:, a:b])
            idx = np.flatnonzero((grid.samples >= a) & (grid.samples < b))
            cols = (grid.samples[idx] - a).tolist()
            Y = output_map(problem.model, problem.output, X[:, cols], q)
            res.append(ca.vec(ca.DM(w[:, idx]) * (ca.DM(e.y[:, idx]) - Y)))
            prev_end = x_end
    Vx = ca.vertcat(*V)
    r = ca.vertcat(*res)
    gvec = ca.vertcat(*gaps) if gaps else ca.MX(0, 1)
    Jr = ca.jacobian(r, Vx)
    sigma = ca.MX.sym("sigma")
    hess = ca.Function("nlp_hess_l", {"x": Vx, "lam_f": sigma, "hess_gamma_x_x": sigma * ca.triu(Jr.T @ Jr)},
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    opts = dict(IPOPT_OPTIONS, hess_lag=hess)
    opts["ipopt.max_iter"] = int(max_iter)
    solver = ca.nlpsol("ms", "ipopt", {"x": Vx, "f": 0.5 * ca.dot(r, r), "g": gvec}, opts)
    sol = solver(x0=np.concatenate(V0), lbx=np.concatenate(lbv), ubx=np.concatenate(ubv), lbg=0, ubg=0)
    stats = solver.stats()
    x = np.asarray(sol["x"]).ravel()
    p_out = p0.copy()
    p_out[free] = x[:free.size] * scale[free]
    Q, col = [], free.size
    for v in V[1:]:
        if v.name().startswith("q"):
            Q.append(x[col:col + v.numel()])
        col += v.numel()
    gap = float(np.max(np.abs(np.asarray(sol["g"])), initial=0.0)) if gaps else 0.0
    return MultipleShootingResult(p_out, Q, int(stats.get("iter_count", 0)), bool(stats.get("success", False)),
                                  str(stats.get("return_status", "")), nodes, gap)
