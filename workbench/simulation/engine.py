"""THE closed-loop engine: one step Function per system, one window API for every loop.

Setup (do-mpc style) happens once in :class:`Engine`: from a :class:`System` -- the symbolic
dynamics, the allocation problem ``Bu = ν`` of (143)/(146) if the system has one, an optional
reset applied every ``sync_every`` steps (the re-synchronisation of Section 5.3) -- it builds

``step(state, t, p, bounds) -> (state⁺, u, log)``

where ``state = [z; warm]`` (the plant state and, for the dual solver, the multipliers that warm
start the next step), ``bounds`` is a :class:`BoundSchedule` as a vector (the bound schedule is
an *input*, so per-agent, asymmetric and two-stage bounds (Fig. 14) need no Python branch), and
``log`` is one column of :data:`LOG_FIELDS`.  The allocation strategy
(:class:`~workbench.config.settings.AllocationStrategy`) is chosen by the scenario:

- ``PINV``: (145), symbolic, fused with the controller and the integrator;
- ``DUAL``: the structured solver of (146) (:mod:`workbench.allocation.dual`), symbolic and
  branch-free, inside the step; (145) is tried first and kept when it lies in the box (it is then
  the optimum of (146)), through a short-circuit ``if_else``;
- ``QPOASES`` / ``IPOPT``: the reference path; the same Functions, but the allocation is solved in
  Python by :class:`~workbench.allocation.SaturatedAllocator` at each step;
- ``NONE``: plants without an allocator (Chapter 2's models).

:meth:`Engine.run_window` runs steps ``[k0, k1)`` in compiled chunks (``mapaccum`` of rows of
``output_every`` steps), checks finiteness and the allocation log once per chunk, and returns a
:class:`Trajectory`.  The input is sampled at the start of each step and held over it (ZOH);
``t_k = k·dt``.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from workbench.allocation import SaturatedAllocator, pseudo_inverse_symbolic
from workbench.codegen.compile import FastCall as _FastCall
from workbench.codegen.compile import Optimisation, cached_jit, jit
from workbench.config.settings import AllocationStrategy, Compile, Integrator, QPSolver
from workbench.simulation import separation as _separation
from workbench.simulation.integrators import STRATEGIES
from workbench.status import RunStatus

#: rows of the per-step log of the allocation, in order
ALLOCATION_LOG_FIELDS = ("residual", "u_inf", "active", "feasible", "iterations", "nu_norm", "kept")
#: rows of the per-step log, in order: the allocation's, then the closest approach of each group of
#: :data:`workbench.simulation.separation.GROUPS` (``[d_min, i, j]``, NaN where the system has none)
LOG_FIELDS = ALLOCATION_LOG_FIELDS + ("min_distance", "min_i", "min_j",
                                      "robot_min_distance", "robot_min_i", "robot_min_j")
_NLOG = len(LOG_FIELDS)
_NALLOC = len(ALLOCATION_LOG_FIELDS)
assert _NLOG - _NALLOC == _separation.SIZE  # the layout of separation_function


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
    :meth:`refresh` and :meth:`valid`."""

    size: int = 0

    def refresh(self, z: np.ndarray) -> tuple[np.ndarray, int]:
        """The values for a chunk starting at plant state z, and how many steps they stay valid."""
        raise NotImplementedError

    def valid(self, z_start: np.ndarray, z_rows: np.ndarray, steps_per_row: int) -> bool:
        """Whether the values refreshed at ``z_start`` were valid over the chunk whose row states
        are ``z_rows``."""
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
    """

    name: str
    dynamics: ca.Function
    parameters: np.ndarray
    allocation: AllocationProblem | None = None
    reset: ca.Function | None = None
    sync_every: int = 0
    auxiliary: Auxiliary | None = None
    separation: ca.Function | None = None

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


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class StepLog:
    """The log of every step of a window (arrays of length K): the allocation and the closest
    approach.

    ``residual`` ‖Bu − ν‖, ``u_inf`` max|u|, ``active`` bounds within 1e-9 relative,
    ``feasible`` whether (146) itself was solved (False: best effort), ``iterations`` of the
    allocator, ``nu_norm`` ‖ν‖, ``kept`` whether u is (145) itself (the pseudo-inverse lay in the
    box and met ν, so the allocator kept it: the step is then the same for every box containing
    that u -- the prefix argument of the feasibility scan).

    ``min_distance`` the smallest distance between two of the swarm's members at the state the
    step starts from (before its reset), ``min_pair`` (K, 2) that pair (0-based, i < j); the same
    for the robots of Chapter 5 (``robot_min_distance``, ``robot_min_pair``).  NaN for a group the
    system does not have (:mod:`workbench.simulation.separation`).
    """

    t: np.ndarray
    residual: np.ndarray
    u_inf: np.ndarray
    active: np.ndarray
    feasible: np.ndarray
    iterations: np.ndarray
    nu_norm: np.ndarray
    kept: np.ndarray
    min_distance: np.ndarray | None = None
    min_pair: np.ndarray | None = None
    robot_min_distance: np.ndarray | None = None
    robot_min_pair: np.ndarray | None = None

    @classmethod
    def from_matrix(cls, t: np.ndarray, m: np.ndarray) -> "StepLog":
        m = np.asarray(m, float).reshape(_NLOG, -1)
        return cls(np.asarray(t, float), m[0], m[1], m[2].astype(int), m[3] > 0.5, m[4].astype(int), m[5], m[6] > 0.5,
                   m[7], m[8:10].T, m[10], m[11:13].T)

    def closest(self, group: str = "members"):
        """``(d_min, pair (i, j) 0-based, t)`` of the closest approach over the window's steps, of a
        group of :data:`~workbench.simulation.separation.GROUPS`; None without steps or values."""
        d, pair = (self.min_distance, self.min_pair) if group == "members" else \
            (self.robot_min_distance, self.robot_min_pair)
        if d is None or not d.size or not np.isfinite(d).any():
            return None
        k = int(np.nanargmin(d))
        return float(d[k]), (int(pair[k, 0]), int(pair[k, 1])), float(self.t[k])

    @property
    def best_effort_steps(self) -> int:
        return int(np.count_nonzero(~self.feasible))

    def met(self, rtol: float) -> np.ndarray:
        """Steps that met ν: ‖Bu − ν‖ ≤ rtol·‖ν‖ (all finite)."""
        return _met(self.residual, self.nu_norm, rtol)


@dataclass(frozen=True)
class Trajectory:
    """One window ``[k0, k_end)`` of a run (python-control's TimeResponseData, in spirit).

    Attributes
    ----------
    k0, k_end : int
        First step and one past the last step run.
    t : ndarray (R,)
        Row times: ``k0·dt``, then every ``output_every`` steps, and the end if it is not a row.
    z : ndarray (R, nz)
        States at the row times.
    u : ndarray (R-1, nu) or (R, nu)
        Input applied from each row time on (the end row has none).
    log : StepLog
        Per step.
    state_end : ndarray
        The engine state after the last step (plant state and warm start): start the next window here.
    status : RunStatus
    message : str
    first_violation : int or None
        With ``stop_on_infeasible``: the first step that did not meet ν.
    wall_time_s : float
    B, nu : ndarray or None
        With ``record_virtual``: B (K, k, N) and ν (K, k) at every step.
    """

    k0: int
    k_end: int
    dt: float
    t: np.ndarray
    z: np.ndarray
    u: np.ndarray
    log: StepLog
    state_end: np.ndarray
    nz: int
    status: RunStatus
    message: str = ""
    first_violation: int | None = None
    wall_time_s: float = 0.0
    B: np.ndarray | None = field(default=None, repr=False)
    nu: np.ndarray | None = field(default=None, repr=False)

    @property
    def z_end(self) -> np.ndarray:
        return self.state_end[: self.nz]

    @property
    def steps(self) -> int:
        return self.k_end - self.k0

    @property
    def feasible(self) -> bool:
        """Every step met ν and the state stayed finite."""
        return self.status is RunStatus.COMPLETED


# ----------------------------------------------------------------------------- engine
class Engine:
    """Setup of one system's step Function; :meth:`run_window` only passes numbers.

    Parameters
    ----------
    system : System
    options : EngineOptions
    """

    def __init__(self, system: System, options: EngineOptions):
        if options.output_every < 1 or options.chunk_steps < 1:
            raise ValueError("output_every and chunk_steps must be >= 1")
        self.system = system
        self.options = options
        self.dt = options.dt
        self.p = np.asarray(system.parameters, float).reshape(-1)
        strategy = options.strategy if system.allocation is not None else AllocationStrategy.NONE
        self.strategy = strategy
        self.nz = system.nz
        self.N = system.n_inputs
        self.k_virtual = system.allocation.n_virtual if system.allocation else 0
        self.n_warm = 0
        self._sym = system.symbolic_type
        self.integrate = self._integrator()
        self._W_inv_diag = None
        if system.allocation is not None:
            W = np.asarray(system.allocation.weights, float)
            self._diagonal = W.ndim == 1 or np.allclose(W, np.diag(np.diag(W)))
            self.w_inv = 1.0 / (W if W.ndim == 1 else np.diag(W)) if self._diagonal else None
            self._weights = W  # the diagonal as a vector (N numbers) or the SPD matrix as given
            self._W_inv_dm = ca.diag(ca.DM(self.w_inv)) if self._diagonal else ca.DM(np.linalg.inv(W))
        if strategy is AllocationStrategy.DUAL and not self._diagonal:
            strategy = self.strategy = AllocationStrategy.QPOASES  # general SPD W: the reference path
        self.control_pinv = self._control_pinv() if system.allocation is not None else None
        if strategy in (AllocationStrategy.QPOASES, AllocationStrategy.IPOPT):
            solver = QPSolver.QPOASES if strategy is AllocationStrategy.QPOASES else QPSolver.IPOPT
            W = self._weights
            W = np.diag(W) if W.ndim == 1 else W  # only the reference QP needs the N × N matrix
            self.allocator = SaturatedAllocator(W, self.k_virtual, solver, options.feasibility_tolerance)
            self.step = None
        else:
            self.allocator = None
            self.step = self._step_function(record_virtual=False)
        self._rows: dict[tuple[bool], ca.Function] = {}
        self._chunks: dict[tuple[int, bool], ca.Function] = {}
        self._steps: dict[bool, ca.Function] = {}

    def prepare(self) -> "Engine":
        """Build (and compile, with JIT) the row Function now, so that no run pays for it."""
        if self.allocator is None:
            self._row(False)
            self._chunk(self.rows_per_chunk, False)
        return self

    # ------------------------------------------------------------------ building blocks
    @property
    def state_size(self) -> int:
        return self.nz + self.n_warm

    def initial_state(self, z0) -> np.ndarray:
        """The engine state of a plant state: ``[z0; warm start = 0]``."""
        return np.concatenate([np.asarray(z0, float).reshape(-1), np.zeros(self.n_warm)])

    def _integrator(self) -> ca.Function:
        S = self._sym
        sysm = self.system
        z, u, t, p = S.sym("z", self.nz), S.sym("u", self.N), S.sym("t"), S.sym("p", self.p.size)
        rhs = lambda zz, uu, tt: sysm.dynamics(zz, uu, tt, p)  # noqa: E731
        z_next = STRATEGIES[self.options.integrator](rhs, z, u, t, self.dt)
        if S is ca.SX:
            z_next = ca.cse(z_next)
        return ca.Function("integrate", [z, u, t, p], [z_next], ["z", "u", "t", "p"], ["z_next"])

    def _control_pinv(self) -> ca.Function:
        """``(z, t, p) -> (B, ν, u_(145))``: the controller and (145) in one Function."""
        S = self._sym
        z, t, p = S.sym("z", self.nz), S.sym("t"), S.sym("p", self.p.size)
        B, nu = self.system.allocation.virtual(z, t, p)
        u = pseudo_inverse_symbolic(B, nu, self._W_inv_dm)
        outs = [B, nu, u]
        if S is ca.SX:
            outs = ca.cse(outs)
        return ca.Function("control_pinv", [z, t, p], outs, ["z", "t", "p"], ["B", "nu", "u"])

    def _bounds_at(self, bounds, t):
        N = self.N
        lo = ca.if_else(t < bounds[4 * N], bounds[0:N], bounds[2 * N : 3 * N])
        hi = ca.if_else(t < bounds[4 * N], bounds[N : 2 * N], bounds[3 * N : 4 * N])
        return lo, hi

    def _log(self, B, nu, u, lo, hi, feasible, iterations, kept):
        r = ca.mtimes(B, u) - nu
        span = ca.fmax(1, ca.fmax(ca.mmax(ca.if_else(ca.fabs(hi) < math.inf, ca.fabs(hi), 0)),
                                  ca.mmax(ca.if_else(ca.fabs(lo) < math.inf, ca.fabs(lo), 0))))
        active = ca.sum1((u <= lo + 1e-9 * span) + (u >= hi - 1e-9 * span))
        return ca.vertcat(ca.norm_2(r), ca.mmax(ca.fabs(u)), active, feasible, iterations, ca.norm_2(nu), kept)

    def _step_function(self, record_virtual: bool) -> ca.Function:
        """The one step Function ``(state, t, p, bounds) -> (state⁺, u, log[, B, ν])``."""
        S = self._sym
        st = self.strategy
        if st is AllocationStrategy.DUAL:
            from workbench.allocation.dual import warm_size

            self.n_warm = warm_size(self.k_virtual)
            if S is ca.SX:
                return self._dual_step_sx(record_virtual)
        M = S if st is not AllocationStrategy.DUAL else ca.MX  # the dual uses a short-circuit if_else
        state = M.sym("state", self.nz + self.n_warm)
        t, p, bounds = M.sym("t"), M.sym("p", self.p.size), M.sym("bounds", 4 * self.N + 1)
        sep = self._separation_rows(state[: self.nz], p)  # at the step's starting state, before its reset
        z = self._reset(state[: self.nz], t, p)
        extra = []
        if st is AllocationStrategy.NONE:
            u = M.zeros(self.N)
            log = M.zeros(_NALLOC)
            log[3] = 1
            log = ca.vertcat(log, sep)
            state_next = self.integrate(z, u, t, p)
        else:
            B, nu, u_p = self.control_pinv(z, t, p)
            lo, hi = self._bounds_at(bounds, t)
            if st is AllocationStrategy.PINV:
                u, feasible, iters, warm_next, kept = u_p, 1, 0, M.zeros(0), 1
            else:
                kept = self._inside(B, nu, u_p, lo, hi)
                u, feasible, iters, warm_next = self._dual_branch(B, nu, u_p, lo, hi, state[self.nz :], kept)
            log = ca.vertcat(self._log(B, nu, u, lo, hi, feasible, iters, kept), sep)
            state_next = ca.vertcat(self.integrate(z, u, t, p), warm_next)
            if record_virtual:
                extra = [ca.vec(B), nu]
        outs = [state_next, u, log, *extra]
        if M is ca.SX:
            outs = ca.cse(outs)
        names = ["state_next", "u", "log"] + (["B", "nu"] if extra else [])
        fn = ca.Function("step", [state, t, p, bounds], outs, ["state", "t", "p", "bounds"], names)
        return fn

    def _separation_rows(self, z, p):
        """The log's closest-approach rows ``[d_min, i, j]`` per group at plant state z (NaN
        without a ``System.separation``): a reduction inside the step."""
        if self.system.separation is None:
            return ca.DM([math.nan] * _separation.SIZE)
        return self.system.separation(z, p)

    def separation_at(self, z, p=None) -> np.ndarray:
        """The closest-approach rows of the log at plant state z, evaluated numerically (the
        reference path, and the end state of a window)."""
        if self.system.separation is None:
            return np.full(_separation.SIZE, np.nan)
        return np.asarray(self.system.separation(np.asarray(z, float)[: self.nz], self.p if p is None else p),
                          float).ravel()

    def _reset(self, z, t, p):
        if self.system.reset is not None and self.system.sync_every > 0:
            k = ca.floor(t / self.dt + 0.5)  # the step index (casadi has no round)
            return ca.if_else(ca.fmod(k, self.system.sync_every) == 0, self.system.reset(z, t, p), z)
        return z

    def _inside(self, B, nu, u_p, lo, hi):
        tol = self.options.feasibility_tolerance
        return ca.logic_and(ca.logic_and(ca.mmin(u_p - lo) >= 0, ca.mmin(hi - u_p) >= 0),
                            ca.norm_2(ca.mtimes(B, u_p) - nu) <= tol * ca.fmax(1, ca.norm_2(nu)))

    def _dual_step_sx(self, record_virtual: bool) -> ca.Function:
        """The dual strategy for a scalar (SX) system: everything but the solver's branches in two
        SX Functions (before and after the allocation), joined by the short-circuit branches."""
        k, N, nz = self.k_virtual, self.N, self.nz
        X = ca.SX
        zs, ts, ps, bs = X.sym("z", nz), X.sym("t"), X.sym("p", self.p.size), X.sym("bounds", 4 * N + 1)
        sep = self._separation_rows(zs, ps)  # at the step's starting state, before its reset
        z_r = self._reset(zs, ts, ps)
        B, nu, u_p = self.control_pinv(z_r, ts, ps)
        lo, hi = self._bounds_at(bs, ts)
        pre = ca.Function("pre", [zs, ts, ps, bs],
                          ca.cse([z_r, B, nu, u_p, lo, hi, self._inside(B, nu, u_p, lo, hi), ca.densify(X(sep))]))
        zr, us, Bs, nus = X.sym("z", nz), X.sym("u", N), X.sym("B", k, N), X.sym("nu", k)
        los, his, its, kept = X.sym("lo", N), X.sym("hi", N), X.sym("iterations"), X.sym("kept")
        seps = X.sym("separation", _separation.SIZE)
        tol = self.options.feasibility_tolerance
        feasible = ca.norm_2(ca.mtimes(Bs, us) - nus) <= tol * ca.fmax(1, ca.norm_2(nus))
        post_out = [self.integrate(zr, us, ts, ps),
                    ca.vertcat(self._log(Bs, nus, us, los, his, feasible, its, kept), seps)]
        post = ca.Function("post", [zr, us, ts, ps, Bs, nus, los, his, its, kept, seps], ca.cse(post_out))
        self._dual_parts = (pre, post)
        M = ca.MX
        state = M.sym("state", nz + self.n_warm)
        t, p, bounds = M.sym("t"), M.sym("p", self.p.size), M.sym("bounds", 4 * N + 1)
        z1, B1, nu1, up1, lo1, hi1, inside, sep1 = pre(state[:nz], t, p, bounds)
        u, _, iters, warm_next = self._dual_branch(B1, nu1, up1, lo1, hi1, state[nz:], inside)
        z_next, log = post(z1, u, t, p, B1, nu1, lo1, hi1, iters, inside, sep1)
        outs = [ca.vertcat(z_next, warm_next), u, log] + ([ca.vec(B1), nu1] if record_virtual else [])
        names = ["state_next", "u", "log"] + (["B", "nu"] if record_virtual else [])
        return ca.Function("step", [state, t, p, bounds], outs, ["state", "t", "p", "bounds"], names)

    def _lane_kernel(self):
        """The lane-vectorised batch chunk (:mod:`workbench.codegen.lanes`), or None where it
        does not apply: interpreted runs, matrix (MX) systems, auxiliaries, the reference path, and
        N above ``dual.SX_BODY_MAX`` (there the step's dual iteration is MX, and the UNROLLED stage A
        the kernel vectorises would not be the step's bit for bit)."""
        if "lanes" in self._chunks:
            return self._chunks["lanes"]
        kernel = None
        from workbench.allocation.dual import SX_BODY_MAX

        if self.options.compile is Compile.JIT and self._sym is ca.SX and self.system.auxiliary is None \
                and self.allocator is None and not self._unrolled and self.N <= SX_BODY_MAX:
            from workbench.codegen import lanes

            layout = lanes.LaneLayout(ns=self.state_size, nz=self.nz, N=self.N, k=self.k_virtual, n_p=self.p.size,
                                      n_b=4 * self.N + 1, n_log=_NLOG, E=self.options.output_every)
            try:
                if self.strategy is AllocationStrategy.DUAL:
                    from workbench.allocation.dual import step_allocators, step_stage_a_unrolled

                    pre, post = self._dual_parts
                    tol, o = self.options.feasibility_tolerance, self.options
                    _, full, _ = step_allocators(self.k_virtual, self.N, self.w_inv, tol, o.dual_short_iterations,
                                                 o.dual_iterations)
                    short = step_stage_a_unrolled(self.k_virtual, self.N, self.w_inv, tol, o.dual_short_iterations)
                    kernel = lanes.dual_step_kernel(pre, short, full, post, layout)
                else:
                    kernel = lanes.sx_step_kernel(self.step, layout)
            except (lanes.Unsupported, lanes.CompilerUnavailable):
                kernel = None
        self._chunks["lanes"] = kernel
        return kernel

    def _dual_branch(self, B, nu, u_p, lo, hi, warm, inside):
        """(146) in the step, paying only for what the instant needs (short-circuit ``if_else``):

        1. (145) if it lies in the box and meets ν: it is then the optimum of (146);
        2. else a few warm-started Newton iterations of the dual solver on (146) (stage A of
           :mod:`workbench.allocation.dual`) -- enough while the active set moves little;
        3. else the full solver (more iterations, and the best effort when (146) is infeasible).

        The solver's iterations are loops (``Loop.LOOPED``: one Newton iteration Function, called per
        iteration and skipped once converged), not unrolled, so the step's graph -- and its compile
        time -- stays small.
        """
        from workbench.allocation.dual import step_allocators

        tol = self.options.feasibility_tolerance
        short, full, keep = step_allocators(self.k_virtual, self.N, self.w_inv, tol, self.options.dual_short_iterations,
                                        self.options.dual_iterations)
        first = ca.Function.conditional("try_short", [short], keep)  # index 0: dual_short, 1: keep (145)
        u1, w1, it1, ok1 = first(inside, B, nu, u_p, lo, hi, warm)
        second = ca.Function.conditional("try_full", [full], keep)
        u2, w2, it2, _ = second(ok1, B, nu, u1, lo, hi, w1)
        r = ca.norm_2(ca.mtimes(B, u2) - nu)
        feasible = r <= tol * ca.fmax(1, ca.norm_2(nu))
        return u2, feasible, it1 + it2, w2

    # ------------------------------------------------------------------ compiled rows and chunks
    def _compiled(self, fn: ca.Function) -> ca.Function:
        """``fn`` compiled when the options ask for JIT -- except for large unrolled systems, whose
        builders compile their own kernels (see :attr:`_unrolled`).  The dual step's row and chunk
        libraries are built with :attr:`~workbench.codegen.compile.Optimisation.FAST_BUILD`
        (-O1: less than half the cold build, 3-8 % slower a step), the rest with ``FAST_CODE``."""
        if self.options.compile is Compile.NONE or self._unrolled:
            return fn
        level = Optimisation.FAST_BUILD if self.strategy is AllocationStrategy.DUAL else Optimisation.FAST_CODE
        if self.options.compile is Compile.AUTO:  # compiled where the cache holds it (jit_policy.resolve)
            return cached_jit(fn, optimisation=level) or fn
        return jit(fn, optimisation=level)

    def step_function(self, record_virtual: bool = False) -> ca.Function:
        """The step Function (compiled if the options say so)."""
        if record_virtual not in self._steps:
            base = self.step if not record_virtual else self._step_function(True)
            self._steps[record_virtual] = self._compiled(base)
        return self._steps[record_virtual]

    @property
    def rows_per_chunk(self) -> int:
        return max(1, self.options.chunk_steps // self.options.output_every)

    @property
    def _unrolled(self) -> bool:
        """Large matrix (MX) systems: rows are unrolled step calls and chunks a Python loop of rows
        (mapaccum's set-up cost grows with the graph; a step of such a system costs milliseconds, so
        the loop overhead is nothing)."""
        return self._sym is ca.MX and self.nz > 400

    def _row_graph(self, record_virtual: bool) -> ca.Function:
        E = self.options.output_every
        base = self.step if not record_virtual else self._step_function(True)
        S = ca.MX
        state, ts = S.sym("state", self.state_size), S.sym("ts", 1, E)
        p, bounds = S.sym("p", self.p.size), S.sym("bounds", 4 * self.N + 1)
        if self._unrolled:
            s, cols = state, []
            for j in range(E):
                o = base(s, ts[0, j], p, bounds)
                cols.append(o)
                s = o[0]
            res = [s, cols[0][1], ca.horzcat(*[c[2] for c in cols])] + \
                  [ca.horzcat(*[c[i] for c in cols]) for i in range(3, len(cols[0]))]
        else:
            acc = base.mapaccum("steps", E, [0], [0])
            outs = acc(state, ts, ca.repmat(p, 1, E), ca.repmat(bounds, 1, E))
            res = [outs[0][:, -1], outs[1][:, 0], outs[2]] + list(outs[3:])
        return ca.Function("row", [state, ts, p, bounds], res)

    def _row(self, record_virtual: bool) -> ca.Function:
        """``output_every`` steps: ``(state, ts[1×E], p, bounds) -> (state_end, u_first, logs[_NLOG×E](, B, ν))``."""
        if record_virtual not in self._rows:
            self._rows[record_virtual] = self._compiled(self._row_graph(record_virtual))
        return self._rows[record_virtual]

    def _chunk(self, R: int, record_virtual: bool) -> ca.Function:
        """R rows in one call.  A full chunk (:attr:`rows_per_chunk` rows) is compiled as a whole
        with JIT -- the loop then runs in C; a shorter remainder maps the compiled row."""
        key = (R, record_virtual)
        if key not in self._chunks and self._unrolled:
            self._chunks[key] = _RowLoop(_FastCall(self._row(record_virtual)), R, self.options.output_every)
        if key not in self._chunks:
            E = self.options.output_every
            full = R == self.rows_per_chunk and self.system.auxiliary is None
            row = self._row(record_virtual) if not (full and self.options.compile is not Compile.NONE) else \
                self._uncompiled_row(record_virtual)
            acc = row.mapaccum("rows", R, [0], [0])
            state, ts = ca.MX.sym("state", self.state_size), ca.MX.sym("ts", 1, E * R)
            p, bounds = ca.MX.sym("p", self.p.size), ca.MX.sym("bounds", 4 * self.N + 1)
            outs = acc(state, ts, ca.repmat(p, 1, R), ca.repmat(bounds, 1, R))
            fn = ca.Function(f"chunk{R}", [state, ts, p, bounds], list(outs))
            self._chunks[key] = _FastCall(self._compiled(fn) if full else fn)
        return self._chunks[key]

    def _uncompiled_row(self, record_virtual: bool) -> ca.Function:
        if self.options.compile is Compile.NONE:
            return self._row(record_virtual)
        return self._row_graph(record_virtual)

    # ------------------------------------------------------------------ running
    def allocate_at(self, state, t: float, bounds: BoundSchedule) -> tuple[np.ndarray, np.ndarray]:
        """The input and log the step would use at ``state``, ``t`` (nothing is integrated)."""
        if self.allocator is not None:
            z = np.asarray(state, float)[: self.nz]
            u, log, _ = self._python_allocation(z, t, bounds, None)
            return u, np.concatenate([log, self.separation_at(z)])
        out = self.step_function()(state, t, self.p, bounds.vector())
        return np.asarray(out[1]).ravel(), np.asarray(out[2]).ravel()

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
        if bounds.size != self.N:
            raise ValueError(f"bounds have {bounds.size} entries, the system has {self.N} inputs")
        started = _time.perf_counter()
        runner = self._run_python if self.allocator is not None else self._run_compiled
        pv = self.p if p is None else np.asarray(p, float).reshape(-1)
        if pv.size != self.p.size:
            raise ValueError(f"p has {pv.size} entries, the system has {self.p.size}")
        traj = runner(np.asarray(state0, float).reshape(-1), int(k0), int(k1), bounds, stop_on_infeasible, rtol,
                      record_virtual, progress, pv)
        return _replace(traj, wall_time_s=_time.perf_counter() - started)

    def _run_compiled(self, state, k0, k1, bounds, stop, rtol, record, progress, p) -> Trajectory:
        E = self.options.output_every
        bvec = bounds.vector()
        dt = self.dt
        parts = _Parts()
        k = k0
        status, message, violation = RunStatus.COMPLETED, "", None
        aux = self.system.auxiliary
        p = p.copy()
        limit = None
        try:
            while k < k1:
                if aux is not None and limit is None:
                    values, valid_steps = aux.refresh(state[: self.nz])
                    p[p.size - aux.size :] = values
                    limit = max(1, valid_steps // E)
                rows = min(self.rows_per_chunk, (k1 - k) // E, limit or self.rows_per_chunk)
                if rows >= 1:
                    n = rows * E
                    ts = (dt * (k + np.arange(n))).reshape(1, -1)
                    out = self._chunk(rows, record)(state, ts, p, bvec)
                    if aux is not None:
                        rows_z = np.column_stack([state, out[0]])[: self.nz].T
                        if not aux.valid(state[: self.nz], rows_z, E) and rows > 1:
                            limit = max(1, rows // 2)  # the lists went stale: redo a shorter chunk
                            continue
                        limit = None
                    ends = out[0]
                    starts = np.column_stack([state, ends[:, :-1]])
                    z_rows, u_rows = starts[: self.nz].T, out[1].T
                    logs = out[2]
                    extra = list(out[3:])
                    new_state = ends[:, -1]
                else:  # the remainder of fewer than output_every steps, one step a call
                    n = k1 - k
                    fn = self.step if not record else self._step_function(True)  # interpreted: few steps
                    cols, us, zs, extra_cols = [], [], [], []
                    s = state
                    for j in range(n):
                        o = fn(s, dt * (k + j), p, bvec)
                        if j == 0:
                            zs.append(s[: self.nz])
                            us.append(np.asarray(o[1]).ravel())
                        cols.append(np.asarray(o[2]).ravel())
                        extra_cols.append([np.asarray(x).ravel() for x in o[3:]])
                        s = np.asarray(o[0]).ravel()
                    logs = np.column_stack(cols)
                    z_rows, u_rows = np.asarray(zs), np.asarray(us)
                    extra = [np.column_stack([c[i] for c in extra_cols]) for i in range(len(extra_cols[0]))] \
                        if record else []
                    new_state = s
                step_t = dt * (k + np.arange(n))
                logs = np.asarray(logs, float).reshape(_NLOG, -1)
                bad, unmet = (int(x[0]) for x in _batch_checks(logs[None], new_state[:, None], rtol if stop else None))
                cut = None
                if bad >= 0:
                    status, message = RunStatus.DIVERGED, f"non-finite state at t = {dt * (k + bad):.6g}"
                    cut = bad
                if unmet >= 0 and (cut is None or unmet < cut):
                    status, violation = RunStatus.INFEASIBLE, k + unmet
                    message = f"ν not met at t = {dt * violation:.6g}"
                    cut = unmet
                if cut is not None:  # the state after a cut is not kept: the window ends there
                    parts.add(z_rows, u_rows, step_t, logs, extra, upto=cut, every=E)
                    k += cut
                    state = np.full(self.state_size, np.nan)
                    break
                parts.add(z_rows, u_rows, step_t, logs, extra)
                state = new_state
                k += n
                if progress is not None:
                    progress(k, k1)
        except (KeyboardInterrupt, SystemError) as exc:
            if not _interrupted(exc):  # a SystemError of CasADi's own, not an interrupt
                raise
            status, message = RunStatus.INTERRUPTED, f"interrupted at t = {k * dt:.6g}"
        return parts.trajectory(self, k0, k, state, status, message, violation)

    # ------------------------------------------------------------------ many bound schedules at once
    def run_batch(self, state0, k0: int, k1: int, bounds_list, *, stop_on_infeasible: bool = False,
                  rtol: float = 1e-6, record_virtual: bool = False,
                  chunk_steps: int | None = None, starts=None) -> list[Trajectory]:
        """:meth:`run_window` for many independent closed loops at once: one per bound schedule.

        The members run side by side in one call per chunk: the row Function (compiled with JIT)
        is ``map``-ped over the batch, and the map ``mapaccum``-ed over the rows of a chunk.  After
        every chunk the members that stopped (ν not met with ``stop_on_infeasible``, or a
        non-finite state) leave the batch, so a member costs only the steps it runs (to a chunk).
        The mapped Functions are cached by (rows, batch size).  Each member's trajectory equals
        the :meth:`run_window` of its schedule (same step Function, same numbers).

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
            if b.size != self.N:
                raise ValueError(f"bounds have {b.size} entries, the system has {self.N} inputs")
        states = np.asarray(state0, float)
        states = np.tile(states.reshape(1, -1), (n, 1)) if states.ndim == 1 else states.reshape(n, -1)
        E = self.options.output_every
        k0, k1 = int(k0), int(k1)
        first = np.full(n, k0, dtype=int) if starts is None else np.asarray(starts, dtype=int).reshape(-1)
        if first.size != n or np.any(first < k0) or np.any(first > k1) or np.any((first - k0) % E):
            raise ValueError(f"starts must be {n} steps in [k0, k1], k0 + multiples of output_every ({E})")
        if self.allocator is not None or self.system.auxiliary is not None or self._unrolled:
            # the reference path (Python per step) and refreshed auxiliaries run member by member
            return [self.run_window(s, k_s, k1, b, stop_on_infeasible=stop_on_infeasible, rtol=rtol,
                                    record_virtual=record_virtual) for s, k_s, b in zip(states, first, bounds_list)]
        started = _time.perf_counter()
        R_max = max(1, (chunk_steps or self.options.chunk_steps) // E)
        dt, nz, K = self.dt, self.nz, self.k_virtual
        bvecs = np.stack([b.vector() for b in bounds_list], axis=1)  # (4N+1, n)
        parts = [_Parts() for _ in range(n)]
        status = [RunStatus.COMPLETED] * n
        message = [""] * n
        violation: list[int | None] = [None] * n
        k_end = [k1] * n
        end_state = [None] * n
        active = np.flatnonzero(first == k0)
        pending = sorted((int(first[m]), int(m)) for m in np.flatnonzero(first > k0))  # (start, member)
        S = states[active].T.copy()  # (state_size, active members)
        k = k0
        try:
            while k < k1 and (active.size or pending):
                if pending and pending[0][0] <= k:  # members whose start is reached join the batch
                    joining = [m for st, m in pending if st <= k]
                    pending = [(st, m) for st, m in pending if st > k]
                    active = np.concatenate([active, joining]).astype(int)
                    S = np.concatenate([S, states[joining].T], axis=1)
                if not active.size:
                    k = pending[0][0]
                    continue
                b = active.size
                rows = min(R_max, (k1 - k) // E)
                if pending:
                    rows = min(rows, (pending[0][0] - k) // E)
                if rows >= 1:
                    steps = rows * E
                    ts = (dt * (k + np.arange(steps))).reshape(rows, 1, E)
                    lane = None if record_virtual else self._lane_kernel()
                    if lane is not None:
                        out = lane(S, ts.reshape(-1), self.p, bvecs[:, active], rows)
                    else:  # the mapped row takes every member's times
                        ts_all = np.repeat(ts, b, axis=1).reshape(1, -1)
                        out = self._batch_chunk(rows, b, record_virtual)(S, ts_all, self.p, bvecs[:, active])
                    acc = out[0]  # (ns, rows·b): member j after row r in column r·b + j
                    ends = acc.reshape(-1, rows, b)
                    logs = out[2].reshape(_NLOG, rows, b, E)
                    u_first = out[1].reshape(self.N, rows, b)
                    extra = [out[3].reshape(K * self.N, rows, b, E), out[4].reshape(K, rows, b, E)] if record_virtual else []
                    new_S = ends[:, -1, :]
                    starts = np.concatenate([S[:, None, :], ends[:, :-1, :]], axis=1)  # (ns, rows, b)
                    member_logs = lambda j: logs[:, :, j, :].reshape(_NLOG, steps)  # noqa: E731
                    member_rows = lambda j: (starts[:nz, :, j].T, u_first[:, :, j].T)  # noqa: E731
                    member_extra = lambda j: [x[:, :, j, :].reshape(x.shape[0], steps) for x in extra]  # noqa: E731
                else:  # fewer than output_every steps left: one mapped step at a time
                    steps = k1 - k
                    fn = self._batch_step(b, record_virtual)
                    cols, xcols, s = [], [], S
                    u0 = None
                    for j in range(steps):
                        o = fn(s, dt * (k + j), self.p, bvecs[:, active])
                        if j == 0:
                            u0 = o[1]
                        cols.append(o[2])
                        xcols.append(o[3:])
                        s = o[0]
                    new_S = s
                    logs_r = np.stack(cols, axis=2)  # (_NLOG, b, steps)
                    member_logs = lambda j: logs_r[:, j, :]  # noqa: E731
                    member_rows = lambda j: (S[:nz, j][None, :], u0[:, j][None, :])  # noqa: E731
                    member_extra = lambda j: [np.stack([x[i][:, j] for x in xcols], axis=1)  # noqa: E731
                                              for i in range(len(xcols[0]))] if record_virtual else []
                step_t = dt * (k + np.arange(steps))
                keep = np.ones(b, bool)
                L = np.stack([member_logs(j) for j in range(b)]) if rows < 1 else \
                    logs.transpose(2, 0, 1, 3).reshape(b, _NLOG, steps)  # (b, _NLOG, steps)
                cuts, unmet = _batch_checks(L, new_S, rtol if stop_on_infeasible else None)
                for j, m in enumerate(active):
                    z_rows, u_rows = member_rows(j)
                    ex = member_extra(j)
                    cut = cuts[j]
                    if cut >= 0:
                        status[m], message[m] = RunStatus.DIVERGED, f"non-finite state at t = {dt * (k + cut):.6g}"
                    else:
                        cut = None
                    if unmet[j] >= 0 and (cut is None or unmet[j] < cut):
                        cut = int(unmet[j])
                        status[m], violation[m] = RunStatus.INFEASIBLE, k + cut
                        message[m] = f"ν not met at t = {dt * violation[m]:.6g}"
                    if cut is not None:
                        parts[m].add(z_rows, u_rows, step_t, L[j], ex, upto=int(cut), every=E)
                        k_end[m] = k + int(cut)
                        end_state[m] = np.full(self.state_size, np.nan)
                        keep[j] = False
                    else:
                        parts[m].add(z_rows, u_rows, step_t, L[j], ex)
                S = new_S[:, keep].copy()
                active = active[keep]
                k += steps
        except (KeyboardInterrupt, SystemError) as exc:
            if not _interrupted(exc):  # a SystemError of CasADi's own, not an interrupt
                raise
            for m in active:
                status[m], message[m] = RunStatus.INTERRUPTED, f"interrupted at t = {k * dt:.6g}"
                k_end[m] = k
        for j, m in enumerate(active):  # members that ran to the end (or were interrupted)
            end_state[m] = S[:, j].copy()
        for st, m in pending:  # starting at k1 (nothing to run), or interrupted before their start
            end_state[m], k_end[m] = states[m].copy(), st
            if st < k1:
                status[m], message[m] = RunStatus.INTERRUPTED, f"interrupted before its start t = {st * dt:.6g}"
        wall = _time.perf_counter() - started
        return [_replace(parts[m].trajectory(self, int(first[m]), k_end[m], end_state[m], status[m], message[m],
                                             violation[m]), wall_time_s=wall) for m in range(n)]

    def _batch_chunk(self, R: int, b: int, record_virtual: bool) -> "_FastCall":
        """R rows of b members: ``(S[ns×b], ts[1×R·b·E], p, bounds[(4N+1)×b]) -> (S after each row
        [ns×R·b], u at each row start [N×R·b], logs [_NLOG×R·b·E](, B, ν))`` (cached by (R, b))."""
        key = ("batch", R, b, record_virtual)
        if key not in self._chunks:
            E = self.options.output_every
            row = self._row(record_virtual).map(b)
            acc = row.mapaccum("batch_rows", R, [0], [0])
            S = ca.MX.sym("S", self.state_size, b)
            ts = ca.MX.sym("ts", 1, E * b * R)
            p, bounds = ca.MX.sym("p", self.p.size), ca.MX.sym("bounds", 4 * self.N + 1, b)
            outs = acc(S, ts, ca.repmat(p, 1, b * R), ca.repmat(bounds, 1, R))
            self._chunks[key] = _FastCall(ca.Function(f"batch{R}x{b}", [S, ts, p, bounds], list(outs)))
        return self._chunks[key]

    def _batch_step(self, b: int, record_virtual: bool) -> "_FastCall":
        """One step of b members (the remainder of fewer than ``output_every`` steps)."""
        key = ("batch_step", b, record_virtual)
        if key not in self._chunks:
            fn = self.step_function(record_virtual).map(b)
            S = ca.MX.sym("S", self.state_size, b)
            t, p, bounds = ca.MX.sym("t"), ca.MX.sym("p", self.p.size), ca.MX.sym("bounds", 4 * self.N + 1, b)
            outs = fn(S, ca.repmat(t, 1, b), ca.repmat(p, 1, b), bounds)
            self._chunks[key] = _FastCall(ca.Function(f"batch_step{b}", [S, t, p, bounds], list(outs)))
        return self._chunks[key]

    def _python_allocation(self, z, t, bounds: BoundSchedule, warm, p=None):
        B, nu, u_p = self.control_pinv(z, t, self.p if p is None else p)
        B, nu, u_p = B.full(), nu.full().ravel(), u_p.full().ravel()
        lo, hi = bounds.at(t)
        r = self.allocator.allocate(B, nu, lo, hi, warm, u_free=u_p)
        span = max(1.0, float(np.abs(hi[np.isfinite(hi)]).max(initial=0)), float(np.abs(lo[np.isfinite(lo)]).max(initial=0)))
        active = int(np.count_nonzero((r.u <= lo + 1e-9 * span) | (r.u >= hi - 1e-9 * span)))
        kept = float(np.array_equal(r.u, u_p))
        log = np.array([r.residual, r.u_inf, active, float(r.feasible), 0.0, float(np.linalg.norm(nu)), kept])
        return r.u, log, (B, nu)

    def _run_python(self, state, k0, k1, bounds, stop, rtol, record, progress, p) -> Trajectory:
        """The reference path: (146) solved in Python at every step (qpOASES or IPOPT)."""
        E = self.options.output_every
        dt = self.dt
        parts = _Parts()
        z = state[: self.nz].copy()
        status, message, violation = RunStatus.COMPLETED, "", None
        k = k0
        zs, us, cols, Bs, nus = [], [], [], [], []
        u_prev = None
        reset = self.system.reset if self.system.sync_every > 0 else None
        try:
            while k < k1:
                t = k * dt
                row = (k - k0) % E == 0
                if row:  # the row holds the state before this step's reset, as the compiled path does
                    zs.append(z.copy())
                sep = self.separation_at(z, p)  # at the step's starting state, before its reset
                if reset is not None and k % self.system.sync_every == 0:
                    z = np.asarray(reset(z, t, p)).ravel()
                u, log, (B, nu) = self._python_allocation(z, t, bounds, u_prev, p)
                log = np.concatenate([log, sep])
                u_prev = u
                if row:
                    us.append(u)
                cols.append(log)
                if record:
                    Bs.append(B)
                    nus.append(nu)
                if stop and not (log[0] <= rtol * log[5]):
                    status, violation = RunStatus.INFEASIBLE, k
                    message = f"ν not met at t = {dt * k:.6g}"
                    cols.pop()
                    if record:
                        Bs.pop()
                        nus.pop()
                    break
                z = self.integrate(z, u, t, p).full().ravel()
                k += 1
                if not np.isfinite(z).all():
                    status, message = RunStatus.DIVERGED, f"non-finite state at t = {dt * k:.6g}"
                    break
                if progress is not None and (k - k0) % self.options.chunk_steps == 0:
                    progress(k, k1)
        except (KeyboardInterrupt, SystemError) as exc:
            if not _interrupted(exc):  # a SystemError of CasADi's own, not an interrupt
                raise
            status, message = RunStatus.INTERRUPTED, f"interrupted at t = {k * dt:.6g}"
        n = len(cols)
        logm = np.column_stack(cols) if cols else np.zeros((_NLOG, 0))
        extra = [np.stack([b.ravel(order="F") for b in Bs], axis=1), np.stack(nus, axis=1)] if record and Bs else []
        zr = np.asarray(zs).reshape(-1, self.nz)
        ur = np.asarray(us).reshape(-1, self.N)
        parts.add(zr, ur, dt * (k0 + np.arange(n)), logm, extra)
        if status in (RunStatus.INFEASIBLE, RunStatus.DIVERGED):
            end_state = np.full(self.state_size, np.nan)
        else:
            end_state = np.concatenate([z, np.zeros(self.n_warm)])
        return parts.trajectory(self, k0, k0 + n, end_state, status, message, violation)


# ----------------------------------------------------------------------------- helpers
class _RowLoop:
    """A chunk of R rows as a Python loop over one (compiled) row Function, with the outputs of a
    mapaccum chunk (for large systems, see :attr:`Engine._unrolled`)."""

    def __init__(self, row: "_FastCall", R: int, E: int):
        self.row, self.R, self.E = row, R, E

    def __call__(self, state, ts, p, bounds):
        ts = np.asarray(ts).reshape(-1)
        outs = []
        s = state
        for r in range(self.R):
            o = self.row(s, ts[r * self.E : (r + 1) * self.E], p, bounds)
            outs.append(o)
            s = o[0].ravel()
        return [np.column_stack([o[i] for o in outs]) for i in range(len(outs[0]))]


def _interrupted(exc: BaseException) -> bool:
    """Whether an exception is a stop: a KeyboardInterrupt (Ctrl-C; SIGTERM, which the CLI turns
    into one, :mod:`workbench.interrupts`), or an error caused by one -- the ``SystemError``
    CasADi raises when the interrupt comes inside one of its calls.  The one test the three run
    modes (:meth:`Engine.run_window`, :meth:`Engine.run_batch`, the reference path) apply
    (run_batch caught only KeyboardInterrupt before: issue 22)."""
    seen = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _replace(traj: Trajectory, **kw) -> Trajectory:
    from dataclasses import replace

    return replace(traj, **kw)


def _batch_checks(L: np.ndarray, ends: np.ndarray, rtol: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The checks after a chunk, for every member of it at once: logs ``L`` (b, _NLOG, steps), end
    states (ns, b).  Returns (first step whose input state was non-finite -- its log is then
    non-finite; ``steps`` if only the end state is --, first step that did not meet ν by
    :func:`_met`, or -1 for none) per member; the second is all -1 without ``rtol``."""
    res, u_inf, nu = L[:, 0], L[:, 1], L[:, 5]
    finite = np.isfinite(res) & np.isfinite(u_inf) & np.isfinite(nu)
    steps = L.shape[2]
    cuts = np.where(finite.all(axis=1), np.where(np.isfinite(ends).all(axis=0), -1, steps), np.argmin(finite, axis=1))
    if rtol is None:
        return cuts, np.full(L.shape[0], -1)
    unmet = ~_met(res, nu, rtol)
    return cuts, np.where(unmet.any(axis=1), np.argmax(unmet, axis=1), -1)


def _met(residual, nu_norm, rtol: float):
    """Steps that met ν: ‖Bu − ν‖ ≤ rtol·‖ν‖ (all finite)."""
    return np.isfinite(residual) & (residual <= rtol * nu_norm)


class _Parts:
    """Accumulates rows, logs (raw ``_NLOG × steps`` matrices, one StepLog at the end) and recorded
    B, ν chunk by chunk."""

    def __init__(self):
        self.z, self.u, self.t, self.logs, self.extra = [], [], [], [], []

    def add(self, z_rows, u_rows, t, logs, extra, upto: int | None = None, every: int = 1):
        if upto is not None:
            n_rows = -(-upto // every) if upto > 0 else 0
            z_rows, u_rows = z_rows[:n_rows], u_rows[:n_rows]
            t, logs = t[:upto], logs[:, :upto]
            extra = [e[:, :upto] for e in extra]
        self.z.append(np.asarray(z_rows).reshape(len(z_rows), -1) if len(z_rows) else None)
        self.u.append(np.asarray(u_rows).reshape(len(u_rows), -1) if len(u_rows) else None)
        self.t.append(t)
        self.logs.append(logs)
        self.extra.append(extra)

    def trajectory(self, engine: Engine, k0, k_end, state_end, status, message, violation) -> Trajectory:
        nz, N = engine.nz, engine.N
        z = np.concatenate([a for a in self.z if a is not None] or [np.zeros((0, nz))])
        u = np.concatenate([a for a in self.u if a is not None] or [np.zeros((0, N))])
        if self.logs:
            log = StepLog.from_matrix(np.concatenate(self.t), np.concatenate(self.logs, axis=1))
        else:
            log = StepLog.from_matrix(np.zeros(0), np.zeros((_NLOG, 0)))
        t = engine.dt * (k0 + engine.options.output_every * np.arange(len(z)))
        B = nu = None
        ex = [e for e in self.extra if e]
        if ex:
            k = engine.k_virtual
            Bcat = np.concatenate([e[0] for e in ex], axis=1)
            B = Bcat.T.reshape(-1, N, k).transpose(0, 2, 1)
            nu = np.concatenate([e[1] for e in ex], axis=1).T
        z_end = np.asarray(state_end, float)[:nz]
        if status.finished or status is RunStatus.INTERRUPTED:  # the end state is the last row
            t = np.append(t, engine.dt * k_end)
            z = np.vstack([z, z_end[None, :]])
        if status is RunStatus.COMPLETED and log.best_effort_steps:
            status = RunStatus.COMPLETED_BEST_EFFORT
            message = message or f"(146) infeasible at {log.best_effort_steps} steps: best effort used"
        return Trajectory(k0=k0, k_end=k_end, dt=engine.dt, t=t, z=z, u=u, log=log, state_end=np.asarray(state_end),
                          nz=nz, status=status, message=message, first_violation=violation, B=B, nu=nu)
