"""The run of a classic scenario: :class:`ClassicLoop` sets the engine up once, so that many initial
conditions (the bound checks over random starts) share one step Function."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from workbench.config.sections import draw_points
from workbench.config.settings import Compile
from workbench.simulation.engine import BoundSchedule, Engine, EngineOptions
from workbench.simulation.jit_policy import for_run
from workbench.systems.classic.build import build
from workbench.systems.classic.results import ClassicResult, SlidingRows, measure_bounds
from workbench.systems.classic.settings import ClassicKind, ClassicScenario


class ClassicLoop:
    """Setup (once) of a classic scenario's engine; :meth:`run` simulates from any start."""

    def __init__(self, scenario: ClassicScenario, compile: Compile | None = None):
        self.scenario = scenario
        self.built = build(scenario)
        sim = scenario.simulation
        self.engine = Engine(self.built.system, EngineOptions(
            dt=sim.dt, integrator=sim.integrator, compile=for_run(sim.compile if compile is None else compile,
                                                                  sim.n_steps),  # AUTO: jit_policy.resolve
            output_every=sim.output_every))
        self.engine.prepare()
        self.p = self.engine.p

    def run(self, x0: np.ndarray | None = None, progress=None) -> ClassicResult:
        """Simulate ``[0, t_final]`` from the scenario's start or from positions ``x0`` (M × n)."""
        sc, b = self.scenario, self.built
        sim = sc.simulation
        z0 = b.z0.copy()
        if x0 is not None:
            z0[: b.n * b.M] = np.asarray(x0, float).reshape(-1)
        cb = None if progress is None else (lambda k, k1: progress(k * sim.dt, sim.t_final))
        traj = self.engine.run_window(self.engine.initial_state(z0), 0, sim.n_steps, BoundSchedule.unbounded(0),
                                      progress=cb)
        Z, T = traj.z, traj.t
        K = len(T)
        rows = dict(zip(b.outputs.name_out(), (np.asarray(o).T for o in b.outputs.map(K)(Z.T, T.reshape(1, -1), self.p))))
        N = b.n * b.M
        x = Z[:, :N].reshape(K, b.M, b.n)
        v = Z[:, N:].reshape(K, b.M, b.n) if b.order == 2 else None
        sliding = SlidingRows(rows["s_max"], rows["grad_J_dot"], rows["f_u"], rows["s_norm"]) \
            if sc.kind is ClassicKind.FORMATION else None
        log = traj.log
        partial = ClassicResult(sc.name, sc.kind, b.n, b.M, sim.dt, sim.t_final, T, x, v, rows["centre"], rows["e"],
                                centre_velocity=rows.get("centre_velocity"), sliding=sliding, bounds={},
                                status=traj.status, message=traj.message, wall_time_s=traj.wall_time_s, settings=sc,
                                step_t=log.t, step_min_distance=log.min_distance, step_min_pair=log.min_pair)
        return replace(partial, bounds=measure_bounds(partial))


def simulate(settings: ClassicScenario, compile: Compile | None = None, progress=None) -> ClassicResult:
    """Set up and run one scenario (the ``workbench simulate`` entry of these kinds)."""
    return ClassicLoop(settings, compile).run(progress=progress)


def initial_conditions(settings: ClassicScenario, count: int, seed: int) -> list[np.ndarray]:
    """``count`` starting positions (M × n each), drawn from ``seed`` with the scenario's own
    ``agents.x0`` spec (box/disc; for explicit positions, their bounding box)."""
    rng = np.random.default_rng(seed)
    spec = settings.draw["spec"]
    return [np.asarray(draw_points(spec, "agents.x0", settings.dimension, settings.M, rng)) for _ in range(count)]
