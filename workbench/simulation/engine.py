"""THE closed-loop engine: one step Function per system, one window API for every loop.

Setup (do-mpc style) happens once in :class:`Engine`: from a :class:`System` -- the symbolic
dynamics, the allocation problem ``Bu = ν`` of (143)/(146) if the system has one, an optional
reset applied every ``sync_every`` steps (the re-synchronisation of Section 5.3) -- it builds

``step(state, t, p, bounds) -> (state⁺, u, log)``

where ``state = [z; warm]`` (the plant state and, for the dual solver, the multipliers that warm
start the next step), ``bounds`` is a :class:`BoundSchedule` as a vector (the bound schedule is
an *input*, so per-agent, asymmetric and two-stage bounds (Fig. 14) need no Python branch), and
``log`` is one column of :data:`~workbench.simulation.steplog.LOG_FIELDS`.

The engine is in parts, each with one job (docs/architecture.md):

- :mod:`.step` -- the step builder (the symbolic step);
- :mod:`.strategies` -- the allocation strategies (``NoAllocation``, ``Pinv``, ``Dual``,
  ``Reference``), picked from :class:`~workbench.config.settings.AllocationStrategy`;
- :mod:`.kernels` -- the step, rows, chunks and batch kernels, built once each (typed keys);
- :mod:`.runner` -- the one cut-and-record and the one stop; the loops :mod:`.loops` (a window,
  compiled or the reference path) and :mod:`.batch` (many windows side by side);
- :mod:`.steplog` and :mod:`.trajectory` -- what a run gives.

:meth:`Engine.run_window` runs steps ``[k0, k1)`` in compiled chunks (``mapaccum`` of rows of
``output_every`` steps), checks finiteness and the allocation log once per chunk, and returns a
:class:`~workbench.simulation.trajectory.Trajectory`.  The input is sampled at the start of each
step and held over it (ZOH); ``t_k = k·dt``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import casadi as ca
import numpy as np

from workbench.codegen.signatures import STEP
from workbench.config.settings import AllocationStrategy, Compile, Integrator
from workbench.simulation.batch import run_batch
from workbench.simulation.kernels import Family, Kernels
from workbench.simulation.loops import run_compiled, run_reference
from workbench.simulation.runner import AuxiliaryFull, Member  # noqa: F401 (AuxiliaryFull: Auxiliary's)
from workbench.simulation.step import StepBuilder
from workbench.simulation.strategies import strategy_for
from workbench.simulation.trajectory import Layout, Trajectory


# ----------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class BoundSchedule:
    """Input bounds ``lower ≤ u ≤ upper`` of (146), with an optional transient pair used for
    ``t < t_switch`` (the two-stage limits of Fig. 14).  Arrays of length N; ±inf allowed."""

    lower: np.ndarray
    upper: np.ndarray
    lower_transient: np.ndarray | None = None
    upper_transient: np.ndarray | None = None
    t_switch: float = 0.0

    def __post_init__(self):
        for name in ("lower", "upper", "lower_transient", "upper_transient"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, np.asarray(value, float).reshape(-1))
        if self.lower_transient is None:
            object.__setattr__(self, "lower_transient", self.lower)
        if self.upper_transient is None:
            object.__setattr__(self, "upper_transient", self.upper)

    @classmethod
    def symmetric(cls, U: float, N: int, U_transient: float | None = None, t_switch: float = 0.0) -> "BoundSchedule":
        """±U for every input; ±U_transient before ``t_switch`` if given."""
        up = np.full(N, float(U))
        tr = up if U_transient is None else np.full(N, float(U_transient))
        return cls(-up, up, -tr, tr, t_switch if U_transient is not None else 0.0)

    @classmethod
    def unbounded(cls, N: int) -> "BoundSchedule":
        return cls.symmetric(math.inf, N)

    @property
    def size(self) -> int:
        return self.lower.size

    def vector(self) -> np.ndarray:
        """The step Function's ``bounds`` input: ``[lower_tr; upper_tr; lower; upper; t_switch]``."""
        return np.concatenate([self.lower_transient, self.upper_transient, self.lower, self.upper, [self.t_switch]])

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if t < self.t_switch:
            return self.lower_transient, self.upper_transient
        return self.lower, self.upper


# ----------------------------------------------------------------------------- system
@dataclass(frozen=True)
class AllocationProblem:
    """The allocation of (143)/(146): ``virtual(z, t, p) -> (B, ν)`` and the weighting W (144),
    given as its diagonal (N,) or as the full SPD matrix (N, N)."""

    virtual: ca.Function
    weights: np.ndarray

    @property
    def n_virtual(self) -> int:
        return self.virtual.size1_out(0)


class Auxiliary:
    """Numbers a system's step needs that are refreshed from the state between chunks (e.g. the
    neighbour lists of a large swarm), held in the tail of p.  Subclasses implement
    :meth:`refresh` and :meth:`tracker`."""

    size: int = 0

    def refresh(self, z: np.ndarray) -> tuple[np.ndarray, int]:
        """The values for a chunk starting at plant state z, and how many steps they stay valid
        (an estimate: the chunk is checked after, :meth:`rows_valid`)."""
        raise NotImplementedError

    def tracker(self, z_start: np.ndarray, steps_per_row: int) -> Callable[[np.ndarray], bool]:
        """For the values refreshed at plant state ``z_start``: a function that is given the plant
        state after each row of the chunk, in turn, and says whether the values still held over
        that row; its ``another_row()`` whether one more row would likely hold too, and its
        ``first_held`` whether the first row it was given did."""
        raise NotImplementedError


@dataclass(frozen=True)
class System:
    """The symbolic pieces of one closed loop (no numbers but the parameter values).

    Attributes
    ----------
    name : str
    dynamics : casadi.Function
        ``(z, u, t, p) -> ż``, the continuous right-hand side; u is held over each step.  For a
        system without an allocator u has size 0.
    parameters : ndarray
        The numeric value of p.
    allocation : AllocationProblem or None
    reset : casadi.Function or None
        ``(z, t, p) -> z``, applied at the start of every step whose index is a multiple of
        ``sync_every`` (e.g. the swarm re-synchronised from the robots every T_swarm, Sec. 5.3).
    sync_every : int
    auxiliary : Auxiliary or None
        Values refreshed between chunks; they are the last ``auxiliary.size`` entries of p.
    separation : casadi.Function or None
        ``(z, p) -> [d_min, i, j] per group`` (:func:`~workbench.simulation.separation.separation_function`):
        the closest approach the step logs at its starting state; None: the log's rows are NaN.
    units : tuple of Unit
        C units of the compiled Functions (``casadi.external``) the system's Functions call (a
        large swarm's pair kernel, :mod:`workbench.codegen.pairs`): linked into every library
        compiled from them, whose generated C calls them by name.
    """

    name: str
    dynamics: ca.Function
    parameters: np.ndarray
    allocation: AllocationProblem | None = None
    reset: ca.Function | None = None
    sync_every: int = 0
    auxiliary: Auxiliary | None = None
    separation: ca.Function | None = None
    units: tuple = ()

    @property
    def nz(self) -> int:
        return self.dynamics.size1_in(0)

    @property
    def n_inputs(self) -> int:
        return self.dynamics.size1_in(1)

    @property
    def symbolic_type(self):
        """SX if every Function of the system is SX (it can then be expanded into one SX step)."""
        fns = [self.dynamics] + ([self.allocation.virtual] if self.allocation else []) + \
              ([self.reset] if self.reset is not None else []) + \
              ([self.separation] if self.separation is not None else [])
        return ca.SX if all(f.is_a("SXFunction") for f in fns) else ca.MX


@dataclass(frozen=True)
class EngineOptions:
    """How the engine builds and runs the step.

    Attributes
    ----------
    dt : float
    integrator : Integrator
    strategy : AllocationStrategy
    compile : Compile
        ``NONE`` (interpreted), ``JIT`` (C compiler, cached on disk) or ``AUTO`` (each Function
        compiled if the cache holds it, else interpreted: what
        :func:`~workbench.simulation.jit_policy.resolve` leaves for a job where a cold build does not pay).
    output_every : int
        A trajectory row (state and input) every this many steps.
    chunk_steps : int
        About this many steps per compiled call (the granularity of the finiteness check,
        the progress callback and Ctrl-C).
    feasibility_tolerance : float
        (146) counts as met when ‖Bu − ν‖ ≤ tol·max(1, ‖ν‖).
    dual_iterations : int
        Newton iterations of each stage of the full dual solver inside one step (fixed).
    dual_short_iterations : int
        Iterations of the first, short try (warm-started; enough while the active set moves little).
    """

    dt: float
    integrator: Integrator = Integrator.RK4
    strategy: AllocationStrategy = AllocationStrategy.PINV
    compile: Compile = Compile.NONE
    output_every: int = 10
    chunk_steps: int = 2000
    feasibility_tolerance: float = 1e-8
    dual_iterations: int = 20
    dual_short_iterations: int = 3


# ----------------------------------------------------------------------------- engine
class Engine:
    """Setup of one system's step; :meth:`run_window` and :meth:`run_batch` only pass numbers.

    Parameters
    ----------
    system : System
    options : EngineOptions

    Attributes
    ----------
    strategy : :class:`~workbench.simulation.strategies.Strategy`
        The allocation strategy (its ``kind`` the :class:`AllocationStrategy` it runs: ``DUAL`` with
        a full SPD W runs the reference path, ``QPOASES``).
    builder : :class:`~workbench.simulation.step.StepBuilder`
    kernels : :class:`~workbench.simulation.kernels.Kernels`
    integrate, control_pinv : casadi.Function
        ``(z, u, t, p) -> z⁺`` and ``(z, t, p) -> (B, ν, u_(145))`` (None without an allocation).
    step : casadi.Function or None
        The step as built (None on the reference path).
    w_inv : ndarray or None
        The diagonal of W⁻¹ (None for a full W or without an allocation).
    """

    def __init__(self, system: System, options: EngineOptions):
        if options.output_every < 1 or options.chunk_steps < 1:
            raise ValueError("output_every and chunk_steps must be >= 1")
        self.system, self.options, self.dt = system, options, options.dt
        self.p = np.asarray(system.parameters, float).reshape(-1)
        self.builder = StepBuilder(system, options)
        self.strategy = strategy_for(options.strategy, self.builder)
        self.nz, self.N, self.k_virtual = system.nz, system.n_inputs, self.builder.k_virtual
        self.n_warm = self.strategy.n_warm
        self.integrate, self.control_pinv = self.builder.integrate, self.builder.control_pinv
        self.w_inv = self.builder.weights.inverse_diagonal if self.builder.weights is not None else None
        self.layout = Layout(self.nz, self.N, self.k_virtual, self.dt, options.output_every)
        self.kernels = Kernels(self.builder, self.strategy, options, system.auxiliary)
        self.step = self.kernels.symbolic_step(False)

    def prepare(self, family: Family = Family()) -> "Engine":
        """Build (and compile, with JIT) the Functions the runs will call now, as one library
        (:class:`~workbench.simulation.kernels.Family`: by default a window's step, row and
        chunk), so that no run pays for it."""
        if not self.strategy.reference:
            self.kernels.prepare(family)
        return self

    @property
    def state_size(self) -> int:
        return self.nz + self.n_warm

    def initial_state(self, z0) -> np.ndarray:
        """The engine state of a plant state: ``[z0; warm start = 0]``."""
        return np.concatenate([np.asarray(z0, float).reshape(-1), np.zeros(self.n_warm)])

    def step_function(self, record_virtual: bool = False) -> ca.Function:
        """The step Function (compiled if the options say so)."""
        return self.kernels.step(record_virtual)

    def separation_at(self, z, p=None) -> np.ndarray:
        """The closest-approach rows of the log at plant state z, evaluated numerically."""
        return self.builder.separation_at(z, self.p if p is None else p)

    def allocate_at(self, state, t: float, bounds: BoundSchedule) -> tuple[np.ndarray, np.ndarray]:
        """The input and log the step would use at ``state``, ``t`` (nothing is integrated)."""
        if self.strategy.reference:
            z = np.asarray(state, float)[: self.nz]
            u, log, _ = self.strategy.allocate_numeric(self.builder, z, t, self.p, bounds, None)
            return u, np.concatenate([log, self.separation_at(z)])
        out = STEP.call(self.step_function(), state=state, t=t, p=self.p, bounds=bounds.vector())
        return np.asarray(out["u"]).ravel(), np.asarray(out["log"]).ravel()

    def _check_bounds(self, bounds: BoundSchedule) -> None:
        if bounds.size != self.N:
            raise ValueError(f"bounds have {bounds.size} entries, the system has {self.N} inputs")

    def run_window(self, state0, k0: int, k1: int, bounds: BoundSchedule, *, stop_on_infeasible: bool = False,
                   rtol: float = 1e-6, record_virtual: bool = False,
                   progress: Callable[[int, int], None] | None = None, p=None) -> Trajectory:
        """Run steps ``k0 .. k1-1`` from the engine state ``state0``.

        Parameters
        ----------
        state0 : array
            Engine state (:meth:`initial_state` of a plant state, or a previous ``state_end``).
        bounds : BoundSchedule
        stop_on_infeasible : bool
            Stop at the first step with ‖Bu − ν‖ > rtol·‖ν‖ (checked once per chunk; the
            trajectory is cut there) -- the feasibility probes.
        record_virtual : bool
            Also keep B and ν of every step.
        progress : callable, optional
            ``progress(k, k1)`` after every chunk.
        p : array, optional
            Parameter values for this window (default: the system's); one built step then
            serves a whole study over parameters.
        """
        self._check_bounds(bounds)
        started = time.perf_counter()
        pv = self.p if p is None else np.asarray(p, float).reshape(-1)
        if pv.size != self.p.size:
            raise ValueError(f"p has {pv.size} entries, the system has {self.p.size}")
        member = Member(int(k0), np.asarray(state0, float).reshape(-1), self.layout)
        loop = run_reference if self.strategy.reference else run_compiled
        loop(self, member, int(k1), bounds, stop_on_infeasible, rtol, record_virtual, progress, pv)
        return replace(member.trajectory(), wall_time_s=time.perf_counter() - started)

    def run_batch(self, state0, k0: int, k1: int, bounds_list, *, stop_on_infeasible: bool = False,
                  rtol: float = 1e-6, record_virtual: bool = False,
                  chunk_steps: int | None = None, starts=None) -> list[Trajectory]:
        """:meth:`run_window` for many independent closed loops at once: one per bound schedule.

        The members run side by side in one call per chunk (:mod:`workbench.simulation.batch`):
        the lane kernel with JIT, or the row Function ``map``-ped over the batch and the map
        ``mapaccum``-ed over the rows of a chunk.  After every chunk the members that stopped (ν
        not met with ``stop_on_infeasible``, or a non-finite state) leave the batch, so a member
        costs only the steps it runs (to a chunk).  The mapped Functions are cached by (rows,
        batch size).  Each member's trajectory equals the :meth:`run_window` of its schedule
        (same step Function, same numbers).

        Parameters
        ----------
        state0 : array (state_size,) or (n, state_size)
            One engine state for every member, or one per member.
        bounds_list : sequence of BoundSchedule
        chunk_steps : int, optional
            Steps per call (the granularity of the stop check); default the engine's.
        starts : sequence of int, optional
            The step at which each member starts (default ``k0`` for all), its state0 being the
            state at that step: a member joins the batch when the batch reaches its start, and its
            trajectory is the window ``[start, k1)``.  ``start − k0`` must be a multiple of
            ``output_every``; starts on the chunk grid (``k0`` + multiples of ``chunk_steps``)
            keep every call a full chunk.

        Returns
        -------
        list of Trajectory, in the order of ``bounds_list``.
        """
        bounds_list = list(bounds_list)
        n = len(bounds_list)
        if n == 0:
            return []
        for b in bounds_list:
            self._check_bounds(b)
        states = np.asarray(state0, float)
        states = np.tile(states.reshape(1, -1), (n, 1)) if states.ndim == 1 else states.reshape(n, -1)
        E = self.options.output_every
        k0, k1 = int(k0), int(k1)
        first = np.full(n, k0, dtype=int) if starts is None else np.asarray(starts, dtype=int).reshape(-1)
        if first.size != n or np.any(first < k0) or np.any(first > k1) or np.any((first - k0) % E):
            raise ValueError(f"starts must be {n} steps in [k0, k1], k0 + multiples of output_every ({E})")
        if self.strategy.reference or self.system.auxiliary is not None or self.kernels.unrolled:
            # the reference path (Python per step) and refreshed auxiliaries run member by member
            return [self.run_window(s, k_s, k1, b, stop_on_infeasible=stop_on_infeasible, rtol=rtol,
                                    record_virtual=record_virtual) for s, k_s, b in zip(states, first, bounds_list)]
        started = time.perf_counter()
        rows_max = max(1, (chunk_steps or self.options.chunk_steps) // E)
        bvecs = np.stack([b.vector() for b in bounds_list], axis=1)  # (4N+1, n)
        members = run_batch(self, states, first, k0, k1, bvecs, rtol if stop_on_infeasible else None,
                            record_virtual, rows_max)
        wall = time.perf_counter() - started
        return [replace(m.trajectory(), wall_time_s=wall) for m in members]


__all__ = ["AllocationProblem", "Auxiliary", "BoundSchedule", "Engine", "EngineOptions", "System"]
