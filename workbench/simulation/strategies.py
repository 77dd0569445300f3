"""The allocation strategies of the step, as objects (:class:`~workbench.config.settings.AllocationStrategy`).

Each strategy supplies what the engine needs of it, so that the engine never branches on which one
it has:

- :attr:`~Strategy.n_warm`, its warm-start size (the multipliers the dual solver carries from
  step to step, at the tail of the engine state);
- :meth:`~Strategy.step`, the symbolic step, around its branch (:meth:`~Strategy.allocate`);
- :meth:`~Strategy.lane_source`, its parts of the lane-vectorised batch kernel
  (:mod:`workbench.codegen.lanes`);
- :meth:`~Strategy.allocate_numeric`, the Python fallback: (146) solved in Python at each step
  (:class:`Reference` only: the others are compiled, and their step is the run).

:func:`strategy_for` picks one from the options and the system:

- :class:`NoAllocation`: plants without an allocator (Chapter 2's models);
- :class:`Pinv`: (145), symbolic, fused with the controller and the integrator;
- :class:`Dual`: the structured solver of (146) (:mod:`workbench.allocation.dual`), symbolic and
  branch-free, inside the step; (145) is tried first and kept when it lies in the box (it is then
  the optimum of (146)), through a short-circuit ``if_else``;
- :class:`Reference` (``QPOASES`` / ``IPOPT``, and ``DUAL`` with a full SPD W): the same
  Functions, but the allocation is solved in Python by
  :class:`~workbench.allocation.SaturatedAllocator` at each step.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from workbench.allocation import SaturatedAllocator
from workbench.allocation.dual import step_allocators, step_stage_a_unrolled, warm_size
from workbench.codegen import lanes
from workbench.codegen.compile import Optimisation
from workbench.config.settings import AllocationStrategy, QPSolver
from workbench.simulation.step import Allocated, StepBuilder
from workbench.simulation.steplog import allocation_column


class Strategy:
    """What turns ν into u in the step (the base: a compiled strategy without a warm start)."""

    kind: AllocationStrategy
    #: the C compiler's optimisation for the step's row and chunk libraries
    optimisation = Optimisation.FAST_CODE
    #: whether the allocation is solved in Python at every step (the reference path)
    reference = False

    @property
    def n_warm(self) -> int:
        """Entries of the warm start at the tail of the engine state."""
        return 0

    def allocate(self, builder: StepBuilder, M, z, t, p, bounds, warm) -> Allocated:
        """The symbolic branch: u and the log's allocation rows at the reset state z."""
        raise NotImplementedError

    def step(self, builder: StepBuilder, record_virtual: bool) -> ca.Function | None:
        """The step Function (:data:`~workbench.codegen.signatures.STEP`); None where the
        allocation is solved in Python (the reference path)."""
        return builder.fused(self, record_virtual, builder.sym)

    def lane_source(self, builder: StepBuilder, step: ca.Function, layout: lanes.LaneLayout) -> lanes.LaneSource:
        """The batch kernel's C (raises :class:`~workbench.codegen.lanes.Unsupported` where the
        step has an operation the lanes do not cover)."""
        return lanes.sx_step_source(step, layout)

    def allocate_numeric(self, builder: StepBuilder, z, t, p, bounds, warm):
        """The Python fallback: ``(u, log's allocation rows, (B, ν))`` at plant state z."""
        raise NotImplementedError(f"{type(self).__name__} is solved inside the compiled step")


class NoAllocation(Strategy):
    """No allocator: u has size 0, and (146) counts as met."""

    kind = AllocationStrategy.NONE

    def allocate(self, builder, M, z, t, p, bounds, warm) -> Allocated:
        return Allocated(M.zeros(builder.N), builder.no_allocation_log(M), None)


class Pinv(Strategy):
    """(145): u = W⁻¹Bᵀ(BW⁻¹Bᵀ)⁻¹ν, whatever the box."""

    kind = AllocationStrategy.PINV

    def allocate(self, builder, M, z, t, p, bounds, warm) -> Allocated:
        B, nu, u_p, lo, hi = builder.virtual(z, t, p, bounds)
        return Allocated(u_p, builder.log(B, nu, u_p, lo, hi, 1, 0, 1), M.zeros(0), B, nu)


class Dual(Strategy):
    """(146) by the structured dual solver inside the step (W diagonal).  The dual step's row and
    chunk libraries are built with ``FAST_BUILD`` (-O1: less than half the cold build, 3-8 %
    slower a step)."""

    kind = AllocationStrategy.DUAL
    optimisation = Optimisation.FAST_BUILD

    def __init__(self, k_virtual: int, N: int, w_inv: np.ndarray, options):
        self.k, self.N, self.w_inv, self.options = k_virtual, N, w_inv, options

    @property
    def n_warm(self) -> int:
        return warm_size(self.k)

    @cached_property
    def allocators(self):
        """``(short, full, keep)`` of :func:`~workbench.allocation.dual.step_allocators`
        (:data:`~workbench.codegen.signatures.ALLOCATOR`)."""
        o = self.options
        return step_allocators(self.k, self.N, self.w_inv, o.feasibility_tolerance, o.dual_short_iterations,
                               o.dual_iterations)

    def step(self, builder, record_virtual):
        if builder.sym is ca.SX:
            return builder.split(self, record_virtual)
        return builder.fused(self, record_virtual, ca.MX)  # the short-circuit if_else is MX

    def allocate(self, builder, M, z, t, p, bounds, warm) -> Allocated:
        B, nu, u_p, lo, hi = builder.virtual(z, t, p, bounds)
        kept = builder.inside(B, nu, u_p, lo, hi)
        u, iterations, warm_next = self.solve(B, nu, u_p, lo, hi, warm, kept)
        return Allocated(u, builder.log(B, nu, u, lo, hi, builder.met(B, nu, u), iterations, kept), warm_next, B, nu)

    def solve(self, B, nu, u_p, lo, hi, warm, kept):
        """(146) in the step, paying only for what the instant needs (short-circuit ``if_else``):

        1. (145) if it lies in the box and meets ν (``kept``): it is then the optimum of (146);
        2. else a few warm-started Newton iterations of the dual solver on (146) (stage A of
           :mod:`workbench.allocation.dual`) -- enough while the active set moves little;
        3. else the full solver (more iterations, and the best effort when (146) is infeasible).

        The solver's iterations are loops (``Loop.LOOPED``: one Newton iteration Function, called
        per iteration and skipped once converged), not unrolled, so the step's graph -- and its
        compile time -- stays small.  Returns ``(u, iterations, warm⁺)``.
        """
        short, full, keep = self.allocators
        first = ca.Function.conditional("try_short", [short], keep)  # index 0: dual_short, 1: keep (145)
        u1, w1, it1, ok1 = first(kept, B, nu, u_p, lo, hi, warm)
        second = ca.Function.conditional("try_full", [full], keep)
        u2, w2, it2, _ = second(ok1, B, nu, u1, lo, hi, w1)
        return u2, it1 + it2, w2

    def lane_source(self, builder, step, layout):
        """``pre``, stage A (UNROLLED: bit for bit the step's LOOPED one) and ``post`` vectorised;
        the full solver per lane (the step's own Function: one copy in a library with the step)."""
        pre, post = builder.split_parts
        o = self.options
        short = step_stage_a_unrolled(self.k, self.N, self.w_inv, o.feasibility_tolerance, o.dual_short_iterations)
        return lanes.dual_step_source(pre, short, self.allocators[1], post, layout)


class Reference(Strategy):
    """(146) solved in Python at every step by qpOASES or IPOPT (:class:`SaturatedAllocator`)."""

    reference = True

    def __init__(self, kind: AllocationStrategy, weights, k_virtual: int, tolerance: float):
        self.kind = kind
        solver = QPSolver.QPOASES if kind is AllocationStrategy.QPOASES else QPSolver.IPOPT
        self.allocator = SaturatedAllocator(weights.matrix, k_virtual, solver, tolerance)

    def step(self, builder, record_virtual):
        return None

    def lane_source(self, builder, step, layout):
        raise lanes.Unsupported("the reference path solves (146) in Python")

    def allocate_numeric(self, builder, z, t, p, bounds, warm):
        B, nu, u_p = builder.control_pinv(z, t, p)
        B, nu, u_p = B.full(), nu.full().ravel(), u_p.full().ravel()
        lo, hi = bounds.at(t)
        r = self.allocator.allocate(B, nu, lo, hi, warm, u_free=u_p)
        span = max(1.0, float(np.abs(hi[np.isfinite(hi)]).max(initial=0)),
                   float(np.abs(lo[np.isfinite(lo)]).max(initial=0)))
        active = int(np.count_nonzero((r.u <= lo + 1e-9 * span) | (r.u >= hi - 1e-9 * span)))
        log = np.array(allocation_column(residual=r.residual, u_inf=r.u_inf, active=active, feasible=float(r.feasible),
                                         iterations=0.0, nu_norm=float(np.linalg.norm(nu)),
                                         kept=float(np.array_equal(r.u, u_p))))
        return r.u, log, (B, nu)


def strategy_for(kind: AllocationStrategy, builder: StepBuilder) -> Strategy:
    """The strategy the options ask for, on the system of ``builder``: :class:`NoAllocation`
    without an allocation problem; the reference path for ``DUAL`` with a full SPD W (the dual
    solver needs W diagonal)."""
    if builder.weights is None:
        return NoAllocation()
    if kind is AllocationStrategy.DUAL and not builder.weights.diagonal:
        kind = AllocationStrategy.QPOASES
    b, tol = builder, builder.options.feasibility_tolerance
    reference = lambda: Reference(kind, b.weights, b.k_virtual, tol)  # noqa: E731
    make = {AllocationStrategy.NONE: NoAllocation, AllocationStrategy.PINV: Pinv,
            AllocationStrategy.DUAL: lambda: Dual(b.k_virtual, b.N, b.weights.inverse_diagonal, b.options),
            AllocationStrategy.QPOASES: reference, AllocationStrategy.IPOPT: reference}
    return make[kind]()


__all__ = ["Dual", "NoAllocation", "Pinv", "Reference", "Strategy", "strategy_for"]
