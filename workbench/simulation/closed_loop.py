"""The closed loop of Chapter 3: interaction, virtual controllers, allocation and integration.

:class:`ClosedLoop` is the setup step (do-mpc style): it builds, once per scenario,

- ``control(z, t, p) -> (B, ν)``: the stacked virtual controller of (139)-(142);
- ``step(z, u, t, p) -> z⁺``: one fixed step of (88) with u^ext held (ZOH) and d(t), u^in
  evaluated inside the integrator;
- for the pseudo-inverse, ``pinv_step(z, t, p) -> (z⁺, u, ‖Bu−ν‖, max|u|)``, the whole step fused
  into one Function, rolled ``output_every`` steps at a time with ``mapaccum``;
- for saturated allocation, a :class:`~workbench.allocation.SaturatedAllocator` whose qpOASES/IPOPT
  solvers are created once.

:meth:`ClosedLoop.run` then only passes numbers.  The virtual controller and the allocation are
sampled at the start of each step of length dt and held over it (a sampled-data controller).
A NaN or Inf in the state stops the run; the result keeps everything computed before it.
"""

from __future__ import annotations

import time as _time
from typing import Callable

import casadi as ca
import numpy as np

from workbench.allocation import SaturatedAllocator, pseudo_inverse_symbolic
from workbench.config.scenario import Scenario
from workbench.config.settings import AllocationMethod
from workbench.control.virtual import VirtualController, build_virtual_controller, parameter_vector
from workbench.results import SimulationResult
from workbench.simulation.integrators import STRATEGIES


class ClosedLoop:
    """Setup of one scenario's closed loop; :meth:`run` simulates it.

    Parameters
    ----------
    scenario : Scenario
    controller : VirtualController, optional
        A controller with other outputs; default: the thesis's three (Section 3.2).
    """

    def __init__(self, scenario: Scenario, controller: VirtualController | None = None):
        self.scenario = scenario
        self.controller = controller or build_virtual_controller(scenario)
        model = self.controller.model
        self.model = model
        n, M = model.n, model.M
        self.p = parameter_vector(model, scenario)
        t = ca.SX.sym("t")
        z = ca.SX.sym("z", 2 * n * M)
        u = ca.SX.sym("u", n * M)
        x_of = lambda zz: ca.reshape(zz[: n * M], n, M)  # noqa: E731
        v_of = lambda zz: ca.reshape(zz[n * M :], n, M)  # noqa: E731
        disturbance = ca.horzcat(*[ca.vertcat(*[e.symbolic(t) for e in row]) for row in scenario.agents.disturbance])
        d_fn = ca.Function("disturbance", [t], [disturbance])
        acc = ca.Function("acceleration", [model.x, model.v, model.u, model.d, model.parameters], [model.acceleration()])
        p = model.parameters

        def rhs(zz, uu, tt):
            xx, vv = x_of(zz), v_of(zz)
            return ca.vertcat(ca.vec(vv), ca.vec(acc(xx, vv, ca.reshape(uu, n, M), d_fn(tt), p)))

        dt = scenario.simulation.dt
        integrate = STRATEGIES[scenario.simulation.integrator]
        z_next = integrate(rhs, z, u, t, dt)
        self.step_fn = ca.Function("step", [z, u, t, p], [z_next], ["z", "u", "t", "p"], ["z_next"])
        B, nu = self.controller.function(x_of(z), v_of(z), t, p)[:2]
        self.control_fn = ca.Function("control", [z, t, p], [B, nu], ["z", "t", "p"], ["B", "nu"])
        self.W = scenario.weight_matrix()
        self.W_inv = np.linalg.inv(self.W)
        self.outputs_fn = self._outputs_function(z, t, x_of, v_of)
        self.method = scenario.allocation.method
        u_pinv = pseudo_inverse_symbolic(B, nu, ca.DM(self.W_inv))
        # controller and (145) in one call: (145) is also the first candidate of (146)
        self.control_pinv_fn = ca.Function("control_pinv", [z, t, p], [B, nu, u_pinv], ["z", "t", "p"], ["B", "nu", "u"])
        if self.method is AllocationMethod.PSEUDO_INVERSE:
            fused = ca.Function(
                "pinv_step", [z, t, p],
                [integrate(rhs, z, u_pinv, t, dt), u_pinv, ca.norm_2(ca.mtimes(B, u_pinv) - nu), ca.mmax(ca.fabs(u_pinv))],
            )
            self.pinv_step = fused
            self._chunk = fused.mapaccum("pinv_chunk", scenario.simulation.output_every)
            self.allocator = None
        else:
            self.allocator = SaturatedAllocator(self.W, self.controller.n_virtual, scenario.allocation.solver)

    def _outputs_function(self, z, t, x_of, v_of) -> ca.Function:
        model = self.model
        f = lambda e: ca.substitute(e, ca.vertcat(ca.vec(model.x), ca.vec(model.v)), z)  # noqa: E731
        tg = self.scenario.targets
        return ca.Function(
            "outputs", [z, t, model.parameters],
            [f(model.centre), ca.vertcat(*[e.symbolic(t) for e in tg.centre]), f(model.temperature),
             tg.temperature.symbolic(t), f(model.potential), tg.potential.symbolic(t), f(model.size)],
            ["z", "t", "p"], ["centre", "centre_des", "T", "T_des", "J", "J_des", "rho"],
        )

    # ------------------------------------------------------------------ numbers only from here
    def initial_state(self) -> np.ndarray:
        ag = self.scenario.agents
        return np.concatenate([np.asarray(ag.x0, float).ravel(), np.asarray(ag.v0, float).ravel()])

    def allocate(self, z: np.ndarray, t: float, warm_start=None):
        """Virtual inputs and allocation at one instant: ``(u, residual, u_inf, active, B, ν)``."""
        B, nu, u = self.control_pinv_fn(z, t, self.p)
        B, nu, u = B.full(), nu.full().ravel(), u.full().ravel()
        if self.allocator is None:
            return u, float(np.linalg.norm(B @ u - nu)), float(np.abs(u).max()), 0, B, nu
        U = self.scenario.allocation.bound_at(t)
        r = self.allocator.allocate(B, nu, -U, U, warm_start, u_free=u)
        return r.u, r.residual, r.u_inf, r.active_bounds, B, nu

    def run(self, progress: Callable[[float, float], None] | None = None) -> SimulationResult:
        """Simulate ``[0, t_final]``; ``progress(t, t_final)`` is called at every output row."""
        sim = self.scenario.simulation
        n_steps, every, dt = sim.n_steps, sim.output_every, sim.dt
        N = self.model.n * self.model.M
        z = self.initial_state()
        rows_t, rows_z, rows_u, rows_res = [], [], [], []
        step_res = np.full(n_steps, np.nan)
        step_uinf = np.full(n_steps, np.nan)
        step_active = np.zeros(n_steps, dtype=int)
        status, message = "completed", ""
        started = _time.perf_counter()
        k = 0
        u_prev = None
        try:
            while True:
                t = k * dt
                u, res, uinf, act, _, _ = self.allocate(z, t, u_prev)
                rows_t.append(t)
                rows_z.append(z.copy())
                rows_u.append(u.copy())
                rows_res.append(res)
                if progress is not None:
                    progress(t, sim.t_final)
                if k >= n_steps:
                    break
                m = min(every, n_steps - k)
                if self.allocator is None and m == every:
                    times = dt * (k + np.arange(every))
                    zs, us, rs, uis = self._chunk(z, times.reshape(1, -1), self.p)
                    zs = np.asarray(zs)
                    step_res[k : k + m] = np.asarray(rs).ravel()
                    step_uinf[k : k + m] = np.asarray(uis).ravel()
                    finite = np.isfinite(zs).all(axis=0)
                    if not finite.all():
                        bad = int(np.argmin(finite))
                        status, message = "diverged", f"non-finite state at t = {dt * (k + bad + 1):.6g}"
                        break
                    z = zs[:, -1]
                else:
                    for j in range(m):
                        tj = (k + j) * dt
                        if j > 0:
                            u, res, uinf, act, _, _ = self.allocate(z, tj, u_prev)
                        step_res[k + j], step_uinf[k + j], step_active[k + j] = res, uinf, act
                        u_prev = u
                        z = self.step_fn(z, u, tj, self.p).full().ravel()
                        if not np.isfinite(z).all():
                            status, message = "diverged", f"non-finite state at t = {tj + dt:.6g}"
                            break
                    if status != "completed":
                        break
                k += m
        except KeyboardInterrupt:  # keep what was computed
            status, message = "interrupted", f"interrupted at t = {k * dt:.6g}"
        wall = _time.perf_counter() - started
        K = min(len(rows_t), len(rows_z), len(rows_u), len(rows_res))
        ts = np.asarray(rows_t[:K])
        zs = np.asarray(rows_z[:K])
        rows_u = rows_u[:K]
        outs = [self.outputs_fn(zz, tt, self.p) for zz, tt in zip(zs, ts)]
        col = lambda i: np.array([np.asarray(o[i], float).ravel() for o in outs])  # noqa: E731
        n, M = self.model.n, self.model.M
        return SimulationResult(
            scenario=self.scenario.name,
            n=n,
            M=M,
            dt=dt,
            t_final=sim.t_final,
            steady_state_start=sim.steady_state_start,
            t=ts,
            x=zs[:, :N].reshape(-1, M, n),
            v=zs[:, N:].reshape(-1, M, n),
            u=np.asarray(rows_u).reshape(-1, M, n),
            centre=col(0), centre_des=col(1),
            T=col(2).ravel(), T_des=col(3).ravel(), J=col(4).ravel(), J_des=col(5).ravel(), rho=col(6).ravel(),
            residual=np.asarray(rows_res[:K], float),
            step_t=dt * np.arange(n_steps),
            step_residual=step_res, step_u_inf=step_uinf, step_active_bounds=step_active,
            status=status, message=message, wall_time_s=wall,
            best_effort_steps=0 if self.allocator is None else self.allocator.best_effort_calls,
        )


def simulate(scenario: Scenario, progress=None) -> SimulationResult:
    """Set up and run one scenario (convenience for :class:`ClosedLoop`)."""
    return ClosedLoop(scenario).run(progress)
