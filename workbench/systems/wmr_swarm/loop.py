"""The two-layer loop: its setup once (:class:`WmrSwarmLoop`), a run (one ``run_window`` of the
engine) and the run's result; :func:`simulate`, the registry's entry point."""

from __future__ import annotations

import numpy as np

from workbench.config.settings import Compile
from workbench.results import SimulationResult
from workbench.simulation.engine import Engine, Trajectory
from workbench.simulation.jit_policy import for_run
from workbench.systems.closed_loop import engine_options
from workbench.systems.energetic import bound_schedule
from workbench.systems.wmr_swarm.build import build
from workbench.systems.wmr_swarm.layout import starts_on_reference
from workbench.systems.wmr_swarm.results import WmrColumns, WmrLayerResult, WmrSwarmResult, swarm_columns
from workbench.systems.wmr_swarm.settings import WmrSwarmScenario


class WmrSwarmLoop:
    """Setup (once) of a scenario's two-layer loop; :meth:`run` is one ``run_window``."""

    def __init__(self, sc: WmrSwarmScenario, compile: Compile | None = None):
        self.scenario = sc
        sim = sc.swarm.simulation
        compile = for_run(sim.compile if compile is None else compile, sim.n_steps)  # AUTO: jit_policy.resolve
        self.built = build(sc, compile)
        self.engine = Engine(self.built.system, engine_options(sc.swarm, compile))
        self.engine.prepare()
        self.bounds = bound_schedule(sc.swarm)

    def run(self, progress=None, t_final: float | None = None) -> WmrSwarmResult:
        sim = self.scenario.swarm.simulation
        t_final = sim.t_final if t_final is None else t_final
        n_steps = int(round(t_final / sim.dt))
        cb = None if progress is None else (lambda k, k1: progress(k * sim.dt, t_final))
        traj = self.engine.run_window(self.engine.initial_state(self.built.z0), 0, n_steps, self.bounds, progress=cb)
        return self.result(traj, t_final)

    def result(self, traj: Trajectory, t_final: float) -> WmrSwarmResult:
        sc = self.scenario
        N = 2 * sc.M
        U = traj.u
        if len(U) < len(traj.z):  # the end row: hold the last input (the allocation there is not a step)
            U = np.vstack([U, U[-1:] if len(U) else np.zeros((1, N))])
        n_steps = int(round(t_final / sc.swarm.simulation.dt))
        swarm = self._swarm_result(traj, U, t_final, n_steps)
        layer = self._layer_result(traj, U, t_final, n_steps, swarm.steady_state_start)
        log = traj.log
        u_max = float(np.nanmax(log.u_inf)) if len(log.t) else float("nan")
        return WmrSwarmResult(sc, swarm, layer, u_max, self.built.gains)

    def _swarm_result(self, traj: Trajectory, U: np.ndarray, t_final: float, n_steps: int) -> SimulationResult:
        """The swarm model's result (Chapter 3's): its states, the input held at the end row."""
        sc, b = self.scenario, self.built
        sim = sc.swarm.simulation
        M, n = sc.M, 2
        N = n * M
        Z, T, log = traj.z, traj.t, traj.log
        K = len(Z)
        zs = Z[:, : 2 * N]
        E = sim.output_every
        residual = np.append(log.residual[::E], np.nan)[:K]
        return SimulationResult(
            scenario=sc.name, n=n, M=M, dt=sim.dt, t_final=t_final,
            steady_state_start=sim.steady_state_fraction * t_final,
            t=T, x=zs[:, :N].reshape(-1, M, n), v=zs[:, N:].reshape(-1, M, n), u=U.reshape(-1, M, n),
            **swarm_columns(b.swarm.outputs, zs, T, self.engine.p), residual=residual,
            step_t=sim.dt * np.arange(n_steps), step_residual=_pad(log.residual, n_steps),
            step_u_inf=_pad(log.u_inf, n_steps), step_active_bounds=_pad(log.active, n_steps, 0).astype(int),
            status=traj.status, message=traj.message, wall_time_s=traj.wall_time_s,
            best_effort_steps=log.best_effort_steps, step_iterations=_pad(log.iterations, n_steps, 0).astype(int),
            step_min_distance=_pad(log.min_distance, n_steps), step_min_pair=_pad_pair(log.min_pair, n_steps))

    def _layer_result(self, traj: Trajectory, U: np.ndarray, t_final: float, n_steps: int,
                      t_start: float) -> WmrLayerResult:
        """The WMRs' result: their outputs by name, the robots' own T, J and centre (their true
        positions, velocities ``v (cos θ, sin θ)``) and the counters at the run's end."""
        sc, b = self.scenario, self.built
        M, lay = sc.M, b.layout
        Z, T, log = traj.z, traj.t, traj.log
        K = len(Z)
        p = self.engine.p
        c = WmrColumns.read(b.wmr_outputs, Z, U, T, p)
        pose = c.pose
        vel = c.v[..., 0][..., None] * np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], axis=-1)
        z_rob = np.concatenate([pose[..., :2].reshape(K, -1), vel.reshape(K, -1)], axis=1)
        mac = swarm_columns(b.swarm.outputs, z_rob, T, p)  # the robots' own x̄, T, J
        z_end = traj.z_end
        finite = bool(np.isfinite(z_end).all())
        counts = tuple(int(round(z_end[lay.counter(i)])) if finite else -1 for i in range(M))
        at_limit_s = tuple(float(z_end[lay.start(i) + lay.at_limit]) if finite else float("nan")
                           for i in range(M)) if lay.actuated else ()
        return WmrLayerResult(T, pose, c.v[..., 0], c.omega[..., 0], c.ref, c.error[..., 0], c.wheels, c.U,
                              sum(counts) if finite else -1, lay.actuated, t_start, centre=mac["centre"],
                              T=mac["T"], J=mac["J"], step_t=sc.swarm.simulation.dt * np.arange(n_steps),
                              step_min_distance=_pad(log.robot_min_distance, n_steps),
                              step_min_pair=_pad_pair(log.robot_min_pair, n_steps), xi=c.xi[..., 0],
                              v_fb=c.v_fb[..., 0], at_limit=c.at_limit[..., 0], guards=c.guards[..., 0],
                              guard_counts=counts, at_limit_s=at_limit_s,
                              t_final=t_final if len(log.t) == n_steps else float(T[-1]),
                              v_max=b.v_max, voltage_limit=sc.wmr.voltage_limit,
                              starts_on_reference=starts_on_reference(sc, b.z0, lay))


def _pad(a: np.ndarray, n_steps: int, fill: float = np.nan) -> np.ndarray:
    """A step-log column over the steps that ran, filled to ``n_steps``."""
    return np.concatenate([a, np.full(n_steps - len(a), fill)])


def _pad_pair(a: np.ndarray, n_steps: int) -> np.ndarray:
    """A step-log pair column (closest pairs) over the steps that ran, zeros to ``n_steps``."""
    return np.vstack([a, np.zeros((n_steps - len(a), 2))])


def simulate(settings: WmrSwarmScenario, compile: Compile | None = None, progress=None) -> WmrSwarmResult:
    """The registry's entry point: set up and run a ``wmr-swarm`` scenario."""
    return WmrSwarmLoop(settings, compile).run(progress)
