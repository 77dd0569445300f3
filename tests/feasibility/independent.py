"""An independent closed loop of Sections 3.1-3.5 in plain numpy (no CasADi, no workbench allocation).

Written from the thesis's closed forms with the ERRATA: dynamics (88) with u_in of (91)-(94)
(ERRATA 2 sign), virtual controllers (112), (122), (131) with gains (111), (121), (130) taken
with equality, effectiveness rows (134), (136), (138).  Integration: classical RK4 with u held
over the step and d(t), u_in evaluated inside.  Allocation (146) for W = I by a semi-smooth
Newton method on its dual (u = clip(Bᵀλ, -U, U)), so nothing is shared with qpOASES or the
workbench's allocator; (145) in closed form.  Only the scenario's numbers are read from it.
"""

from __future__ import annotations

import math

import numpy as np


class IndependentSwarm:
    def __init__(self, scenario):
        ag, sl = scenario.agents, scenario.sliding
        self.x0 = np.asarray(ag.x0, float)
        self.v0 = np.asarray(ag.v0, float)
        self.M, self.n = self.x0.shape
        self.m, self.h, self.b = (np.asarray(getattr(ag, k), float) for k in ("m", "h", "b"))
        self.wb, self.wt, self.al = (np.asarray(getattr(ag, k), float) for k in ("omega_bar", "omega_tilde", "alpha"))
        self.beta = np.asarray(ag.beta, float)
        p = scenario.interaction.parameters
        self.A, self.Bp = p["A"], p["B"]
        self.lc, self.ec = np.asarray(sl.lambda_c, float), np.asarray(sl.eps_c, float)
        self.eta_c, self.eta_T, self.eps_T = sl.eta_c, sl.eta_T, sl.eps_T
        self.lJ, self.eta_J, self.eps_J = sl.lambda_J, sl.eta_J, sl.eps_J
        self.T_des = float(scenario.targets.temperature(0.0))
        self.J_des = float(scenario.targets.potential(0.0))
        self.dt = scenario.simulation.dt
        self.t_final = scenario.simulation.t_final
        self.t_ss = scenario.simulation.steady_state_start

    # thesis-3.4 specifics: d_i = [2 sin t, 2 sin t]; x_des = [5 cos t, 5 sin t]
    @staticmethod
    def d(t):
        return np.array([2.0 * math.sin(t), 2.0 * math.sin(t)])

    @staticmethod
    def centre_des(t):
        return (np.array([5 * math.cos(t), 5 * math.sin(t)]), np.array([-5 * math.sin(t), 5 * math.cos(t)]),
                np.array([-5 * math.cos(t), -5 * math.sin(t)]))

    def u_in(self, x):
        y = x[:, None, :] - x[None, :, :]
        r = np.linalg.norm(y, axis=2)
        np.fill_diagonal(r, 1.0)
        f = self.A / r - self.Bp / r**2
        np.fill_diagonal(f, 0.0)
        return -(y * f[:, :, None]).sum(axis=1)

    def acc(self, x, v, u, t):
        return ((self.h[:, None] * (self.u_in(x) + u) - self.b[:, None] * v + self.d(t)[None, :]) / self.m[:, None])

    def step(self, x, v, u, t):
        dt = self.dt
        k1x, k1v = v, self.acc(x, v, u, t)
        k2x, k2v = v + dt / 2 * k1v, self.acc(x + dt / 2 * k1x, v + dt / 2 * k1v, u, t + dt / 2)
        k3x, k3v = v + dt / 2 * k2v, self.acc(x + dt / 2 * k2x, v + dt / 2 * k2v, u, t + dt / 2)
        k4x, k4v = v + dt * k3v, self.acc(x + dt * k3x, v + dt * k3v, u, t + dt)
        return (x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x), v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))

    def controller(self, x, v, t):
        """(B, ν) of (139)-(142)."""
        M, n = self.M, self.n
        m, h, b, wb, wt, al, beta = self.m, self.h, self.b, self.wb, self.wt, self.al, self.beta
        Wb = wb.sum()
        xb, vb = wb @ x / Wb, wb @ v / Wb
        uin = self.u_in(x)
        xd, vd, ad = self.centre_des(t)
        sat = lambda s: np.clip(s, -1.0, 1.0)  # noqa: E731
        # centre (105), (111), (112), (134)
        zeta = ((wb / m)[:, None] * (h[:, None] * uin - b[:, None] * v)).sum(axis=0) / Wb
        e, ed = xb - xd, vb - vd
        s = ed + self.lc * e
        kc = (wb * beta / m).sum() / Wb + self.eta_c
        nu_c = -(zeta + self.lc * ed - ad) - kc * sat(s / self.ec)
        Bc = np.kron((h * wb / m)[None, :], np.eye(n)) / Wb
        # temperature (97), (115), (116), (121), (122), (136)
        varpi = wt.sum() / wb.sum()
        T = (0.5 * (wt * (v**2).sum(axis=1)).sum() - 0.5 * wt.sum() * vb @ vb) / M
        sigma = (h * wt / m * (uin * v).sum(axis=1)).sum() - varpi * vb @ ((h * wb / m)[:, None] * uin).sum(axis=0)
        psi = varpi * vb @ ((wb / m * b)[:, None] * v).sum(axis=0) - (wt / m * b * (v**2).sum(axis=1)).sum()
        kT = ((beta * wt / m * np.linalg.norm(v, axis=1)).sum() + varpi * np.linalg.norm(vb) * (beta * wb / m).sum()) / M + self.eta_T
        nu_T = -(sigma + psi) / M - kT * sat((T - self.T_des) / self.eps_T)
        BT = ((h / m)[:, None] * (wt[:, None] * v - varpi * wb[:, None] * vb[None, :])).ravel() / M
        # potential (101), (123), (125), (126), (130), (131), (138)
        dx, dv = x - xb, v - vb
        J = 0.5 * (al * (dx**2).sum(axis=1)).sum()
        Jd = (al * (dx * dv).sum(axis=1)).sum()
        chi = (al[:, None] * dx).sum(axis=0) / Wb
        gu = (al * h / m)[:, None] * dx - (wb * h / m)[:, None] * chi[None, :]
        gv = (al * b / m)[:, None] * dx - (wb * b / m)[:, None] * chi[None, :]
        xi = (al * (dv**2).sum(axis=1)).sum() + (gu * uin).sum() - (gv * v).sum()
        sJ = Jd + self.lJ * (J - self.J_des)
        rn = np.linalg.norm(dx, axis=1)
        kJ = (beta * (al / m * rn + wb / m * (al * rn).sum() / Wb)).sum() + self.eta_J
        nu_J = -(xi + self.lJ * Jd) - kJ * sat(sJ / self.eps_J)
        BJ = gu.ravel()
        return np.vstack([Bc, BT, BJ]), np.r_[nu_c, nu_T, nu_J]


def box_qp(B, nu, U, lam0=None, tol=1e-10, iters=60):
    """min ½‖u‖² s.t. Bu = ν, |u| ≤ U by semi-smooth Newton on the dual; (u, λ, ok)."""
    lam = np.zeros(B.shape[0]) if lam0 is None else lam0.copy()
    nrm = max(np.linalg.norm(nu), 1e-300)

    def dual(l):  # concave dual g(λ) = νᵀλ − Σ huber_U(bᵢᵀλ)
        s = B.T @ l
        a = np.abs(s)
        return nu @ l - np.where(a <= U, 0.5 * s**2, U * a - 0.5 * U**2).sum()

    for _ in range(iters):
        s = B.T @ lam
        u = np.clip(s, -U, U)
        g = nu - B @ u
        if np.linalg.norm(g) <= tol * nrm:
            return u, lam, True
        D = (np.abs(s) < U).astype(float)
        H = (B * D) @ B.T + 1e-12 * np.eye(B.shape[0]) * max(1.0, np.abs(B).max() ** 2)
        step = np.linalg.solve(H, g)
        f0, a = dual(lam), 1.0
        while a > 1e-8 and dual(lam + a * step) < f0 + 1e-4 * a * (g @ step):
            a *= 0.5
        lam = lam + a * step
    s = B.T @ lam
    u = np.clip(s, -U, U)
    return u, lam, bool(np.linalg.norm(nu - B @ u) <= tol * nrm)


def pinv(B, nu):
    return B.T @ np.linalg.solve(B @ B.T, nu)


def run(sw: IndependentSwarm, x, v, k0, k1, U, rtol=1e-6, record=False):
    """Steps k0..k1-1 with bound ±U (inf: (145)); stops at the first unmet step.

    Returns ``Run``: ok, max|u| over the steps run, the first violation step (or None), the end
    state, and with ``record`` the (B, ν, max|u|) of every step run.
    """
    umax, lam = 0.0, None
    rec = []
    for k in range(k0, k1):
        t = k * sw.dt
        B, nu = sw.controller(x, v, t)
        if math.isinf(U):
            u = pinv(B, nu)
        else:
            u, lam, _ = box_qp(B, nu, U, lam)
        if np.linalg.norm(B @ u - nu) > rtol * np.linalg.norm(nu):
            return Run(False, umax, k, x, v, rec)
        umax = max(umax, float(np.abs(u).max()))
        if record:
            rec.append((B, nu, float(np.abs(u).max())))
        x, v = sw.step(x, v, u.reshape(sw.M, sw.n), t)
    return Run(True, umax, None, x, v, rec)


class Run:
    def __init__(self, ok, umax, violation, x, v, rec):
        self.ok, self.umax, self.violation, self.x, self.v, self.rec = ok, umax, violation, x, v, rec


def u_lp_primal(B, nu):
    """min ‖u‖∞ s.t. Bu = ν as the primal LP in (u, t), written here (HiGHS via scipy, not linf.py)."""
    from scipy.optimize import linprog

    k, N = B.shape
    c = np.r_[np.zeros(N), 1.0]
    A_ub = np.r_[np.c_[np.eye(N), -np.ones((N, 1))], np.c_[-np.eye(N), -np.ones((N, 1))]]
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(2 * N), A_eq=np.c_[B, np.zeros((k, 1))], b_eq=nu,
                  bounds=[(None, None)] * N + [(0, None)], method="highs")
    assert res.status == 0, res.message
    return float(res.x[-1])


def lp_max(rec, every=1):
    """max u_lp over recorded steps, exact: an LP only where max|u| (an upper bound of u_lp at a step
    that met ν) exceeds the running maximum, largest bounds first."""
    order = sorted(range(0, len(rec), every), key=lambda i: -rec[i][2])
    best = 0.0
    for i in order:
        if rec[i][2] * (1 + 1e-6) <= best:
            break
        best = max(best, u_lp_primal(rec[i][0], rec[i][1]))
    return best


def steady_start(sw: IndependentSwarm):
    """The state at t_ss after the transient with (145) (the workbench's transient at ±200 is that
    run on this scenario: its max|u| stays below 200), and the step indices (k_ss, n)."""
    k_ss = int(math.ceil(sw.t_ss / sw.dt - 1e-9))
    n = int(round(sw.t_final / sw.dt))
    r = run(sw, sw.x0, sw.v0, 0, k_ss, math.inf)
    assert r.ok and r.umax < 200
    return r.x, r.v, k_ss, n
