"""The closed loop of Chapter 3 on the engine: a scenario's swarm, run over [0, t_final].

:class:`ClosedLoop` is the setup step (do-mpc style): it builds the scenario's
:class:`~workbench.systems.energetic.EnergeticSwarm` and its :class:`~workbench.simulation.engine.Engine`
once (the allocation strategy, integrator and compilation come from the scenario).
:meth:`ClosedLoop.run` is one :meth:`~workbench.simulation.engine.Engine.run_window` over every
step, turned into a :class:`~workbench.results.SimulationResult`.  The virtual controller and
the allocation are sampled at the start of each step of length dt and held over it
(a sampled-data controller).  A NaN or Inf in the state stops the run; the result keeps
everything computed before it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from workbench.config.scenario import Scenario
from workbench.config.settings import Compile
from workbench.control.virtual import VirtualController
from workbench.results import SimulationResult
from workbench.simulation.engine import Engine, EngineOptions
from workbench.simulation.jit_policy import for_run
from workbench.simulation.kernels import Family
from workbench.simulation.trajectory import Trajectory
from workbench.status import RunStatus
from workbench.systems.energetic import bound_schedule, energetic_swarm


def engine_options(scenario: Scenario, compile: Compile | None = None, **changes) -> EngineOptions:
    """The engine options a scenario asks for (``compile`` overrides ``simulation.compile``)."""
    sim = scenario.simulation
    opts = dict(dt=sim.dt, integrator=sim.integrator, strategy=scenario.allocation.strategy,
                compile=sim.compile if compile is None else compile, output_every=sim.output_every)
    opts.update(changes)
    return EngineOptions(**opts)


@dataclass(frozen=True)
class InstantAllocation:
    """One instant's allocation: u, ‖Bu − ν‖, max|u|, the number of active bounds, B and ν."""

    u: np.ndarray
    residual: float
    u_inf: float
    active: int
    B: np.ndarray
    nu: np.ndarray


class ClosedLoop:
    """Setup of one scenario's closed loop; :meth:`run` simulates it.

    Parameters
    ----------
    scenario : Scenario
    controller : VirtualController, optional
        A controller with other outputs; default: the thesis's three (Section 3.2).
    compile : Compile, optional
        Overrides the scenario's ``simulation.compile`` (default ``AUTO``: a run of at least
        :data:`~workbench.config.settings.JIT_PAYS_STEPS` steps compiles, a shorter one uses
        the compiled step if the cache holds it; a map passes ``JIT``).
    family : Family, optional
        What the runs will call, compiled as one library (default: a window's step, row and chunk).
    """

    def __init__(self, scenario: Scenario, controller: VirtualController | None = None,
                 compile: Compile | None = None, family: Family = Family()):
        self.scenario = scenario
        requested = scenario.simulation.compile if compile is None else compile
        #: how the step runs: the request resolved for one run of this length (jit_policy.resolve)
        self.compile = for_run(requested, scenario.simulation.n_steps)
        self.swarm = energetic_swarm(scenario, controller, self.compile)
        self.controller = self.swarm.controller
        self.model = self.swarm.model
        self.engine = Engine(self.swarm.system, engine_options(scenario, self.compile))
        self.engine.prepare(family)
        self.bounds = bound_schedule(scenario)
        self.p = self.engine.p

    def set_targets(self, T_des: float, J_des: float) -> bool:
        """Point this loop at other constant targets without rebuilding it (they are parameters of
        the step); False if the scenario's targets are not constant (then build a new loop)."""
        slots = self.swarm.target_slots
        if set(slots) != {"T_des", "J_des"}:
            return False
        self.engine.p[slots["T_des"]] = float(T_des)
        self.engine.p[slots["J_des"]] = float(J_des)
        return True

    # ------------------------------------------------------------------ numbers only from here
    def initial_state(self) -> np.ndarray:
        """The plant state z(0) = [vec(x0); vec(v0)] (Table 11 for thesis-3.4)."""
        return self.swarm.z0.copy()

    def allocate(self, z: np.ndarray, t: float) -> "InstantAllocation":
        """Virtual inputs (139)-(142) and their allocation at one instant, as the step makes it."""
        B, nu, _ = self.engine.control_pinv(z, t, self.p)
        u, log = self.engine.allocate_at(self.engine.initial_state(z), t, self.bounds)
        return InstantAllocation(u=u, residual=float(log[0]), u_inf=float(log[1]), active=int(log[2]),
                                 B=B.full(), nu=nu.full().ravel())

    def run(self, progress: Callable[[float, float], None] | None = None) -> SimulationResult:
        """Simulate ``[0, t_final]``; ``progress(t, t_final)`` is called after every chunk."""
        return self.result(self.trajectory(progress))

    def trajectory(self, progress: Callable[[float, float], None] | None = None) -> Trajectory:
        """The engine's run over ``[0, t_final]`` (what :meth:`run` turns into a result)."""
        sim = self.scenario.simulation
        dt = sim.dt
        cb = None if progress is None else (lambda k, k1: progress(k * dt, sim.t_final))
        return self.engine.run_window(self.engine.initial_state(self.swarm.z0), 0, sim.n_steps, self.bounds,
                                      progress=cb)

    def result(self, traj: Trajectory) -> SimulationResult:
        """A :class:`SimulationResult` of a trajectory of this loop from step 0."""
        sim = self.scenario.simulation
        n, M, E = self.model.n, self.model.M, sim.output_every
        N = n * M
        rows_t, Z, U = traj.t, traj.z, traj.u
        log = traj.log
        residual = log.residual[::E][: len(U)]
        if len(U) < len(Z):  # the end row: the allocation the step would make there (not a step)
            u_end, log_end = self.engine.allocate_at(traj.state_end, rows_t[-1], self.bounds)
            U = np.vstack([U, u_end[None, :]])
            residual = np.append(residual, log_end[0])
        K = len(Z)
        # p is the same for every row: not repeated K times (a large swarm's p holds its neighbour lists)
        outputs = self.swarm.outputs.map(max(K, 1), [False, False, True], [False] * self.swarm.outputs.n_out())
        outs = outputs(Z.T if K else np.zeros((2 * N, 1)), rows_t.reshape(1, -1) if K else np.zeros((1, 1)), self.p)
        col = lambda i: np.asarray(outs[i]).T[:K]  # noqa: E731
        n_steps = sim.n_steps
        step_res = np.full(n_steps, np.nan)
        step_uinf = np.full(n_steps, np.nan)
        step_active = np.zeros(n_steps, dtype=int)
        ran = len(log.t)
        step_res[:ran], step_uinf[:ran], step_active[:ran] = log.residual, log.u_inf, log.active
        step_dmin, step_pair = np.full(n_steps, np.nan), np.zeros((n_steps, 2))
        step_dmin[:ran], step_pair[:ran] = log.min_distance, log.min_pair  # the closest approach, every step
        status = traj.status
        return SimulationResult(
            scenario=self.scenario.name, n=n, M=M, dt=sim.dt, t_final=sim.t_final,
            steady_state_start=sim.steady_state_start,
            t=rows_t, x=Z[:, :N].reshape(-1, M, n), v=Z[:, N:].reshape(-1, M, n), u=U.reshape(-1, M, n),
            centre=col(0), centre_des=col(1), T=col(2).ravel(), T_des=col(3).ravel(), J=col(4).ravel(),
            J_des=col(5).ravel(), rho=col(6).ravel(), residual=np.asarray(residual, float),
            step_t=sim.dt * np.arange(n_steps), step_residual=step_res, step_u_inf=step_uinf,
            step_active_bounds=step_active, status=status, message=traj.message, wall_time_s=traj.wall_time_s,
            best_effort_steps=log.best_effort_steps,
            step_iterations=np.pad(log.iterations, (0, n_steps - ran)),
            step_min_distance=step_dmin, step_min_pair=step_pair,
            exact_below=getattr(self.swarm.system.auxiliary, "cutoff", None),
        )


def simulate(scenario: Scenario, progress=None, compile: Compile | None = None) -> SimulationResult:
    """Set up and run one scenario (convenience for :class:`ClosedLoop`)."""
    return ClosedLoop(scenario, compile=compile).run(progress)


__all__ = ["ClosedLoop", "InstantAllocation", "simulate", "engine_options", "RunStatus"]
