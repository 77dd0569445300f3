"""A hand-written numpy + DAQP closed loop of thesis-3.4, the baseline of the engine benchmark.

The same model and controller formulas as the library, written directly in numpy from the
thesis's closed forms (tests/core/reference.py has them one by one; here they are vectorised):
u^in (91)-(94) with ERRATA 2, B_c (134), B_T (136), B_J (138), ζ (105), σ+ψ (116), ξ̃ (125),
gains (111), (121), (130), the boundary-layer laws (112), (122), (131); (146) solved by DAQP
through its own Python API at every step; RK4 with u held, d(t) = [2 sin t, 2 sin t].

Run alone: python benchmarks/reference_loop.py [--t-final 20] [--u-max 40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


class ReferenceLoop:
    """thesis-3.4 (Table 11, Table 12, A = B = 0.2, β = 3, W = I) in plain numpy + DAQP."""

    def __init__(self, u_max: float):
        self.M, self.n = 6, 2
        self.x0 = np.array([[0, 0], [5, 5], [1, 1], [3, -3], [-2, -2], [4, 2]], float).T
        self.v0 = np.array([[2, 2], [1, 1], [3, -3], [-2, 0], [-5, 5], [8, 8]], float).T
        self.A = self.B = 0.2
        self.beta = 3.0
        self.lam_c, self.eta_c, self.eps_c = 2.0, 2.0, 1.0
        self.eta_T, self.eps_T = 3.0, 0.5
        self.lam_J, self.eta_J, self.eps_J = 2.0, 3.0, 0.5
        self.T_des = self.J_des = 5.0
        self.U = u_max
        import daqp  # its own Python API

        self.daqp = daqp
        N = self.n * self.M
        self.H = np.eye(N)
        self.f = np.zeros(N)
        self.sense = np.r_[np.zeros(N, dtype=np.int32), np.full(4, 5, dtype=np.int32)]  # 5: equality rows
        self.Bmat = np.zeros((4, N))
        self.Bmat[:2] = np.kron(np.ones(self.M), np.eye(2)) / self.M  # (134): constant here
        self.up, self.lo = np.full(N + 4, u_max), np.full(N + 4, -u_max)

    def u_in(self, x):
        d = x[:, :, None] - x[:, None, :]  # d[:, i, j] = x_i - x_j
        r2 = (d**2).sum(axis=0)
        np.fill_diagonal(r2, 1.0)
        r = np.sqrt(r2)
        g = self.A / r - self.B / r2
        np.fill_diagonal(g, 0.0)
        return -(d * g).sum(axis=2)

    def accel(self, x, v, u, t, ui=None):
        return (self.u_in(x) if ui is None else ui) + u - v + 2.0 * np.sin(t)

    def control(self, x, v, t, ui=None):
        """B (4 × 12) and ν (4,) at (x, v, t), all agents with m = h = b = ω̄ = ω̃ = α = 1."""
        M = self.M
        ui = self.u_in(x) if ui is None else ui
        xb, vb = x.mean(axis=1), v.mean(axis=1)
        dev, vdev = x - xb[:, None], v - vb[:, None]
        # centre (103)-(112)
        xd = 5 * np.array([np.cos(t), np.sin(t)])
        vd = 5 * np.array([-np.sin(t), np.cos(t)])
        ad = -xd
        zeta = (ui.sum(axis=1) - v.sum(axis=1)) / M  # (105)
        s_c = (vb - vd) + self.lam_c * (xb - xd)
        k_c = self.beta + self.eta_c  # (111)
        nu_c = -(zeta + self.lam_c * (vb - vd)) + ad - k_c * np.minimum(1.0, np.maximum(-1.0, s_c / self.eps_c))
        # temperature (113)-(122)
        T = 0.5 * (np.sum(v**2) - M * vb @ vb) / M
        sp = np.sum(ui * v) - vb @ ui.sum(axis=1) + vb @ v.sum(axis=1) - np.sum(v * v)  # σ + ψ (116)
        k_T = self.beta * (np.linalg.norm(v, axis=0).sum() + np.linalg.norm(vb) * M) / M + self.eta_T  # (121)
        nu_T = -sp / M - k_T * min(1.0, max(-1.0, (T - self.T_des) / self.eps_T))
        # potential (123)-(131)
        J = 0.5 * np.sum(dev**2)
        chi = dev.sum(axis=1) / M  # (126): zero for equal weights
        Jdot = np.sum((dev - chi[:, None]) * v)
        xi = np.sum(vdev**2) + np.sum((dev - chi[:, None]) * (ui - v))  # (125)
        dist = np.linalg.norm(dev, axis=0)
        k_J = self.beta * (dist.sum() + dist.sum()) + self.eta_J  # (130) with Σα|x_i - x̄|/Σω̄ · M
        s_J = Jdot + self.lam_J * (J - self.J_des)
        nu_J = -(xi + self.lam_J * Jdot) - k_J * min(1.0, max(-1.0, s_J / self.eps_J))
        B = self.Bmat.copy()
        B[2] = vdev.T.ravel() / M  # (136)
        B[3] = (dev - chi[:, None]).T.ravel()  # (138)
        return B, np.array([nu_c[0], nu_c[1], nu_T, nu_J])

    def allocate(self, B, nu):
        N = B.shape[1]
        self.up[N:] = nu
        self.lo[N:] = nu
        x, _, flag, _ = self.daqp.solve(self.H, self.f, B, self.up, self.lo, self.sense)
        return np.asarray(x)

    def run(self, t_final: float, dt: float = 1e-3):
        x, v = self.x0.copy(), self.v0.copy()
        n_steps = int(round(t_final / dt))
        for k in range(n_steps):
            t = k * dt
            ui = self.u_in(x)
            B, nu = self.control(x, v, t, ui)
            u = self.allocate(B, nu).reshape(self.M, self.n).T
            # RK4 with u held
            k1x, k1v = v, self.accel(x, v, u, t, ui)
            k2x, k2v = v + dt / 2 * k1v, self.accel(x + dt / 2 * k1x, v + dt / 2 * k1v, u, t + dt / 2)
            k3x, k3v = v + dt / 2 * k2v, self.accel(x + dt / 2 * k2x, v + dt / 2 * k2v, u, t + dt / 2)
            k4x, k4v = v + dt * k3v, self.accel(x + dt * k3x, v + dt * k3v, u, t + dt)
            x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
            v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        return x, v


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--u-max", type=float, default=40.0)
    args = ap.parse_args()
    loop = ReferenceLoop(args.u_max)
    t0 = time.perf_counter()
    x, _ = loop.run(args.t_final)
    print(f"numpy + DAQP loop: {time.perf_counter() - t0:.3f} s for {args.t_final:g} s; x_1(t_f) = {x[:, 0]}")


if __name__ == "__main__":
    main()
