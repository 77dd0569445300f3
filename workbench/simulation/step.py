"""The symbolic step: ``step(state, t, p, bounds) -> (state⁺, u, log[, B, ν])``
(:data:`~workbench.codegen.signatures.STEP`), built from a :class:`~workbench.simulation.engine.System`.

:class:`StepBuilder` holds the pieces every strategy shares -- the integrator, the controller with
(145) (``control_pinv``), the bound schedule at t, the reset, the closest approach and the log's
allocation rows -- and assembles the step around the allocation an
:mod:`allocation strategy <workbench.simulation.strategies>` supplies:

- :meth:`StepBuilder.fused` -- one Function (SX for a scalar system, MX where the strategy needs
  a short-circuit ``if_else``);
- :meth:`StepBuilder.split` -- the ``dual`` strategy of a scalar system: everything but the
  solver's branches in two SX Functions (:attr:`StepBuilder.split_parts`, ``pre`` and ``post``,
  which the lane kernels vectorise), joined by the branches in MX.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from workbench.allocation import pseudo_inverse_symbolic
from workbench.codegen.signatures import POST, PRE, step_signature
from workbench.simulation import separation
from workbench.simulation.integrators import STRATEGIES
from workbench.simulation.steplog import LogRow, N_ALLOCATION_LOG, allocation_column

if TYPE_CHECKING:
    from workbench.simulation.engine import EngineOptions, System
    from workbench.simulation.strategies import Dual, Strategy


class Weights:
    """The weighting W of (144): its diagonal (N,) or the full SPD matrix (N, N), as given."""

    def __init__(self, W):
        self.given = np.asarray(W, float)
        W = self.given
        #: whether W is diagonal (the dual solver needs it)
        self.diagonal = bool(W.ndim == 1 or np.allclose(W, np.diag(np.diag(W))))
        #: the diagonal of W⁻¹ (N numbers), None for a full W
        self.inverse_diagonal = 1.0 / (W if W.ndim == 1 else np.diag(W)) if self.diagonal else None
        #: W⁻¹ for (145)
        self.inverse = ca.diag(ca.DM(self.inverse_diagonal)) if self.diagonal else ca.DM(np.linalg.inv(W))

    @property
    def matrix(self) -> np.ndarray:
        """W as the N × N matrix (only the reference QP needs it)."""
        return np.diag(self.given) if self.given.ndim == 1 else self.given


@dataclass(frozen=True)
class Allocated:
    """What a strategy's symbolic branch gives the step: u, the log's allocation rows, the next
    warm start, and B, ν (None without an allocation problem)."""

    u: Any
    log: Any
    warm_next: Any
    B: Any = None
    nu: Any = None


class StepBuilder:
    """The symbolic pieces of one system's step (numbers only through p and the options)."""

    def __init__(self, system: "System", options: "EngineOptions"):
        self.system, self.options = system, options
        self.nz, self.N = system.nz, system.n_inputs
        self.n_p = int(np.asarray(system.parameters).size)
        self.k_virtual = system.allocation.n_virtual if system.allocation else 0
        self.sym = system.symbolic_type
        self.weights = Weights(system.allocation.weights) if system.allocation is not None else None
        self.integrate = self._integrator()
        self.control_pinv = self._control_pinv() if system.allocation is not None else None

    @property
    def n_bounds(self) -> int:
        """Size of the ``bounds`` input: ``[lower_tr; upper_tr; lower; upper; t_switch]``."""
        return 4 * self.N + 1

    # ------------------------------------------------------------------ shared pieces
    def _integrator(self) -> ca.Function:
        S, sysm = self.sym, self.system
        z, u, t, p = S.sym("z", self.nz), S.sym("u", self.N), S.sym("t"), S.sym("p", self.n_p)
        rhs = lambda zz, uu, tt: sysm.dynamics(zz, uu, tt, p)  # noqa: E731
        z_next = STRATEGIES[self.options.integrator](rhs, z, u, t, self.options.dt)
        if S is ca.SX:
            z_next = ca.cse(z_next)
        return ca.Function("integrate", [z, u, t, p], [z_next], ["z", "u", "t", "p"], ["z_next"], self._inline)

    @property
    def _inline(self) -> dict:
        """MX pieces are inlined into the step (:meth:`fused`), where common subexpressions merge
        what they share: a large swarm's one pair-kernel call at the step's starting state
        (:mod:`workbench.codegen.pairs`)."""
        return {"always_inline": self.sym is ca.MX}

    def _control_pinv(self) -> ca.Function:
        """``(z, t, p) -> (B, ν, u_(145))``: the controller and (145) in one Function."""
        S = self.sym
        z, t, p = S.sym("z", self.nz), S.sym("t"), S.sym("p", self.n_p)
        B, nu = self.system.allocation.virtual(z, t, p)
        u = pseudo_inverse_symbolic(B, nu, self.weights.inverse)
        outs = [B, nu, u]
        if S is ca.SX:
            outs = ca.cse(outs)
        return ca.Function("control_pinv", [z, t, p], outs, ["z", "t", "p"], ["B", "nu", "u"], self._inline)

    def bounds_at(self, bounds, t):
        """The box ``(lower, upper)`` of the bound schedule (as a vector) at t."""
        N = self.N
        lo = ca.if_else(t < bounds[4 * N], bounds[0:N], bounds[2 * N : 3 * N])
        hi = ca.if_else(t < bounds[4 * N], bounds[N : 2 * N], bounds[3 * N : 4 * N])
        return lo, hi

    def virtual(self, z, t, p, bounds):
        """B, ν, (145) and the box at t: what every allocating strategy starts from."""
        B, nu, u_p = self.control_pinv(z, t, p)
        lo, hi = self.bounds_at(bounds, t)
        return B, nu, u_p, lo, hi

    def log(self, B, nu, u, lo, hi, feasible, iterations, kept):
        """The log's allocation rows of one step."""
        r = ca.mtimes(B, u) - nu
        span = ca.fmax(1, ca.fmax(ca.mmax(ca.if_else(ca.fabs(hi) < math.inf, ca.fabs(hi), 0)),
                                  ca.mmax(ca.if_else(ca.fabs(lo) < math.inf, ca.fabs(lo), 0))))
        active = ca.sum1((u <= lo + 1e-9 * span) + (u >= hi - 1e-9 * span))
        return ca.vertcat(*allocation_column(residual=ca.norm_2(r), u_inf=ca.mmax(ca.fabs(u)), active=active,
                                             feasible=feasible, iterations=iterations, nu_norm=ca.norm_2(nu),
                                             kept=kept))

    def no_allocation_log(self, M):
        """The log's allocation rows without an allocator: zeros, and (146) counted as met."""
        log = M.zeros(N_ALLOCATION_LOG)
        log[LogRow.FEASIBLE] = 1
        return log

    def met(self, B, nu, u):
        """Whether u meets (146): ‖Bu − ν‖ ≤ tol·max(1, ‖ν‖)."""
        tol = self.options.feasibility_tolerance
        return ca.norm_2(ca.mtimes(B, u) - nu) <= tol * ca.fmax(1, ca.norm_2(nu))

    def inside(self, B, nu, u_p, lo, hi):
        """Whether (145) lies in the box and meets ν (it is then the optimum of (146))."""
        return ca.logic_and(ca.logic_and(ca.mmin(u_p - lo) >= 0, ca.mmin(hi - u_p) >= 0), self.met(B, nu, u_p))

    def separation_rows(self, z, p):
        """The log's closest-approach rows ``[d_min, i, j]`` per group at plant state z (NaN
        without a ``System.separation``): a reduction inside the step."""
        if self.system.separation is None:
            return ca.DM([math.nan] * separation.SIZE)
        return self.system.separation(z, p)

    def reset(self, z, t, p):
        """The system's reset at every ``sync_every``-th step, else z."""
        if self.system.reset is not None and self.system.sync_every > 0:
            k = ca.floor(t / self.options.dt + 0.5)  # the step index (casadi has no round)
            return ca.if_else(ca.fmod(k, self.system.sync_every) == 0, self.system.reset(z, t, p), z)
        return z

    def _symbols(self, M, n_warm: int):
        state = M.sym("state", self.nz + n_warm)
        return state, M.sym("t"), M.sym("p", self.n_p), M.sym("bounds", self.n_bounds)

    # ------------------------------------------------------------------ the step
    def fused(self, strategy: "Strategy", record_virtual: bool, M) -> ca.Function:
        """The step as one Function of symbols ``M`` around the strategy's branch
        (``strategy.allocate(builder, M, z, t, p, bounds, warm) -> Allocated``)."""
        state, t, p, bounds = self._symbols(M, strategy.n_warm)
        sep = self.separation_rows(state[: self.nz], p)  # at the step's starting state, before its reset
        z = self.reset(state[: self.nz], t, p)
        a = strategy.allocate(self, M, z, t, p, bounds, state[self.nz :])
        log = ca.vertcat(a.log, sep)
        z_next = self.integrate(z, a.u, t, p)
        state_next = z_next if a.warm_next is None else ca.vertcat(z_next, a.warm_next)
        record = record_virtual and a.B is not None
        outs = [state_next, a.u, log] + ([ca.vec(a.B), a.nu] if record else [])
        if M is ca.SX or self.sym is ca.MX:  # MX: the inlined pieces' shared calls merged (_inline)
            outs = ca.cse(outs)
        sig = step_signature(record)
        return ca.Function(sig.name, [state, t, p, bounds], outs, list(sig.args), list(sig.results))

    @cached_property
    def split_parts(self) -> tuple[ca.Function, ca.Function]:
        """``(pre, post)``: the SX Functions before and after the allocation
        (:data:`~workbench.codegen.signatures.PRE`, :data:`~workbench.codegen.signatures.POST`)."""
        k, N, nz, X = self.k_virtual, self.N, self.nz, ca.SX
        zs, ts, ps, bs = X.sym("z", nz), X.sym("t"), X.sym("p", self.n_p), X.sym("bounds", self.n_bounds)
        sep = self.separation_rows(zs, ps)  # at the step's starting state, before its reset
        z_r = self.reset(zs, ts, ps)
        B, nu, u_p, lo, hi = self.virtual(z_r, ts, ps, bs)
        pre = ca.Function(PRE.name, PRE.inputs(dict(z=zs, t=ts, p=ps, bounds=bs)), ca.cse(PRE.outputs(dict(
            z_reset=z_r, B=B, nu=nu, u_pinv=u_p, lower=lo, upper=hi, kept=self.inside(B, nu, u_p, lo, hi),
            separation=ca.densify(X(sep))))))
        args = dict(z=X.sym("z", nz), u=X.sym("u", N), t=ts, p=ps, B=X.sym("B", k, N), nu=X.sym("nu", k),
                    lower=X.sym("lo", N), upper=X.sym("hi", N), iterations=X.sym("iterations"), kept=X.sym("kept"),
                    separation=X.sym("separation", separation.SIZE))
        a = args
        feasible = self.met(a["B"], a["nu"], a["u"])
        log = self.log(a["B"], a["nu"], a["u"], a["lower"], a["upper"], feasible, a["iterations"], a["kept"])
        post = ca.Function(POST.name, POST.inputs(args), ca.cse(POST.outputs(dict(
            z_next=self.integrate(a["z"], a["u"], ts, ps), log=ca.vertcat(log, a["separation"])))))
        return pre, post

    def split(self, strategy: "Dual", record_virtual: bool) -> ca.Function:
        """The step of a scalar system with the dual strategy: :attr:`split_parts` joined in MX by
        ``strategy.solve(B, ν, u_pinv, lower, upper, warm, kept) -> (u, iterations, warm⁺)``."""
        pre, post = self.split_parts
        nz = self.nz
        state, t, p, bounds = self._symbols(ca.MX, strategy.n_warm)
        a = PRE.call(pre, z=state[:nz], t=t, p=p, bounds=bounds)
        u, iterations, warm_next = strategy.solve(a["B"], a["nu"], a["u_pinv"], a["lower"], a["upper"], state[nz:],
                                                  a["kept"])
        b = POST.call(post, z=a["z_reset"], u=u, t=t, p=p, B=a["B"], nu=a["nu"], lower=a["lower"], upper=a["upper"],
                      iterations=iterations, kept=a["kept"], separation=a["separation"])
        sig = step_signature(record_virtual)
        outs = [ca.vertcat(b["z_next"], warm_next), u, b["log"]] + ([ca.vec(a["B"]), a["nu"]] if record_virtual else [])
        return ca.Function(sig.name, [state, t, p, bounds], outs, list(sig.args), list(sig.results))

    # ------------------------------------------------------------------ numbers
    def separation_at(self, z, p) -> np.ndarray:
        """The closest-approach rows of the log at plant state z, evaluated numerically."""
        if self.system.separation is None:
            return np.full(separation.SIZE, np.nan)
        return np.asarray(self.system.separation(np.asarray(z, float)[: self.nz], p), float).ravel()


__all__ = ["Allocated", "StepBuilder", "Weights"]
