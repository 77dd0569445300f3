"""Saturated allocation (146), with a best effort when it is infeasible.

(146):  min ½ uᵀWu  s.t.  Bu = ν,  u_min ≤ u ≤ u_max.

When the pseudo-inverse solution (145) lies inside the box it is the optimum of (146) and is
returned without calling a solver.  Otherwise (146) is solved by CasADi ``conic`` with qpOASES (default) or IPOPT (through the ``nlpsol`` conic plugin).
The solvers are built once in :class:`SaturatedAllocator`; each call only passes numbers.

When (146) is infeasible (or a solver fails), the *best effort* is returned and no exception is
raised: the u in the box with the least residual ‖Bu − ν‖₂ and, among those, the least energy
½uᵀWu.  It is computed lexicographically:

1. ``p* = B u₁`` where u₁ solves min ½‖Bu − ν‖² over the box (a QP with a 1e-10·W regulariser).
   ``Bu`` is unique over the minimisers, so every least-residual u has ``Bu = p*``.
2. (146) with ν replaced by p*: the least-energy u among the least-residual ones.

B may be rank deficient (B_T = 0, B_J = 0): both stages stay finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.allocation._quiet import quiet_stdout
from workbench.allocation.pseudo_inverse import pseudo_inverse
from workbench.config.settings import QPSolver

_REGULARISER = 1e-10


@dataclass(frozen=True)
class AllocationResult:
    """One allocation: the inputs and what the log needs.

    Attributes
    ----------
    u : ndarray, shape (N,)
    residual : float
        ‖Bu − ν‖₂.
    u_inf : float
        max |u_i|.
    active_bounds : int
        Number of components at a bound (within 1e-7 relative: IPOPT is an interior-point method).
    feasible : bool
        Whether (146) itself was solved (False: best effort).
    """

    u: np.ndarray
    residual: float
    u_inf: float
    active_bounds: int
    feasible: bool


def _conic(name: str, solver: QPSolver, H_sp, A_sp) -> ca.Function:
    spec = {"h": H_sp, "a": A_sp}
    if solver is QPSolver.QPOASES:
        opts = {"printLevel": "none", "error_on_fail": False, "sparse": False, "CPUtime": 1.0}
        return ca.conic(name, "qpoases", spec, opts)
    opts = {"error_on_fail": False, "nlpsol": "ipopt",
            "nlpsol_options": {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12}}
    return ca.conic(name, "nlpsol", spec, opts)


class SaturatedAllocator:
    """Solver of (146) built once for a fixed size and weighting.

    Parameters
    ----------
    W : ndarray, shape (N, N)
        Weighting (144), symmetric positive definite.
    n_virtual : int
        Number of rows of B (n + 2 for the thesis).
    solver : QPSolver
    feasibility_tolerance : float
        (146) counts as met when ‖Bu − ν‖ ≤ tol · max(1, ‖ν‖).
    """

    def __init__(self, W: np.ndarray, n_virtual: int, solver: QPSolver = QPSolver.QPOASES,
                 feasibility_tolerance: float = 1e-8):
        self.W = np.asarray(W, float)
        self.N = self.W.shape[0]
        self.k = n_virtual
        self.solver = solver
        self.tol = feasibility_tolerance
        dense = lambda r, c: ca.Sparsity.dense(r, c)  # noqa: E731
        with quiet_stdout():
            self._qp = _conic("allocation_146", solver, dense(self.N, self.N), dense(self.k, self.N))
            # stage 1 of the best effort: variables u; H = BᵀB + εW, g = -Bᵀν, no linear constraints
            self._ls = _conic("least_residual", solver, dense(self.N, self.N), ca.Sparsity(0, self.N))
        self._W_inv = np.linalg.inv(self.W)
        self.calls = 0
        self.qp_calls = 0
        self.best_effort_calls = 0

    def _solve(self, fn, **kw):
        with quiet_stdout():
            out = fn(**kw)
        return np.asarray(out["x"], float).ravel(), bool(fn.stats()["success"])

    def allocate(self, B: np.ndarray, nu: np.ndarray, u_min: np.ndarray | float,
                 u_max: np.ndarray | float, warm_start: np.ndarray | None = None,
                 u_free: np.ndarray | None = None) -> AllocationResult:
        """Solve (146) for one instant; fall back to the best effort if it is infeasible.

        ``u_free`` is the pseudo-inverse solution (145) if the caller has it already.
        """
        B = np.asarray(B, float)
        nu = np.asarray(nu, float).ravel()
        lbx = np.full(self.N, u_min, float) if np.isscalar(u_min) else np.asarray(u_min, float)
        ubx = np.full(self.N, u_max, float) if np.isscalar(u_max) else np.asarray(u_max, float)
        self.calls += 1
        # the unconstrained optimum (145), if inside the box, is the optimum of (146)
        if u_free is None:
            u_free = pseudo_inverse(B, nu, self.W, self._W_inv)
        nu_norm = np.sqrt(nu @ nu)
        if (u_free >= lbx).all() and (u_free <= ubx).all() and self._residual(B, u_free, nu) <= self.tol * max(1.0, nu_norm):
            return self._result(B, u_free, nu, lbx, ubx, True)
        self.qp_calls += 1
        x0 = np.zeros(self.N) if warm_start is None else np.clip(warm_start, lbx, ubx)
        u, ok = self._solve(self._qp, h=self.W, g=np.zeros(self.N), a=B, lba=nu, uba=nu, lbx=lbx, ubx=ubx, x0=x0)
        feasible = ok and np.all(np.isfinite(u)) and self._residual(B, u, nu) <= self.tol * max(1.0, np.linalg.norm(nu))
        if not feasible:
            self.best_effort_calls += 1
            u = self._best_effort(B, nu, lbx, ubx)
        u = np.clip(u, lbx, ubx)  # solver round-off only: the bounds hold exactly
        return self._result(B, u, nu, lbx, ubx, feasible)

    def best_effort(self, B, nu, u_min, u_max) -> AllocationResult:
        """The best effort alone (least residual, then least energy)."""
        B = np.asarray(B, float)
        nu = np.asarray(nu, float).ravel()
        lbx = np.broadcast_to(np.asarray(u_min, float), (self.N,)).astype(float)
        ubx = np.broadcast_to(np.asarray(u_max, float), (self.N,)).astype(float)
        u = np.clip(self._best_effort(B, nu, lbx, ubx), lbx, ubx)
        return self._result(B, u, nu, lbx, ubx, False)

    def _best_effort(self, B, nu, lbx, ubx):
        H = B.T @ B + _REGULARISER * max(1.0, np.abs(B).max() ** 2) * self.W
        u1, ok1 = self._solve(self._ls, h=H, g=-(B.T @ nu), lbx=lbx, ubx=ubx, x0=np.clip(np.zeros(self.N), lbx, ubx))
        if not ok1 or not np.all(np.isfinite(u1)):
            u1 = np.clip(np.linalg.lstsq(B, nu, rcond=None)[0], lbx, ubx)
        u1 = np.clip(u1, lbx, ubx)
        p = B @ u1
        u2, ok2 = self._solve(self._qp, h=self.W, g=np.zeros(self.N), a=B, lba=p, uba=p, lbx=lbx, ubx=ubx, x0=u1)
        if ok2 and np.all(np.isfinite(u2)):
            u2 = np.clip(u2, lbx, ubx)
            if self._residual(B, u2, nu) <= self._residual(B, u1, nu) + 1e-9 * max(1.0, np.linalg.norm(nu)):
                return u2
        return u1

    @staticmethod
    def _residual(B, u, nu) -> float:
        r = B @ u - nu
        return float(np.sqrt(r @ r))

    def _result(self, B, u, nu, lbx, ubx, feasible) -> AllocationResult:
        finite = np.isfinite(lbx) & np.isfinite(ubx)
        span = max(1.0, float(np.abs(ubx[finite]).max(initial=0.0)), float(np.abs(lbx[finite]).max(initial=0.0)))
        active = int(np.count_nonzero((u <= lbx + 1e-7 * span) | (u >= ubx - 1e-7 * span)))
        return AllocationResult(u, self._residual(B, u, nu), float(np.abs(u).max()), active, feasible)
