"""The one engine :class:`~workbench.simulation.engine.System` of both layers (:func:`build`).

The high level is the energetic swarm of :mod:`workbench.systems.energetic`; the low level, one
WMR per member, is :class:`_RobotLayer`'s laws on the build's symbols: what the controller sees
(the pose fed back, the robot's measured speed), its law (DFL (168)-(178) or the point ahead
(74)-(76)), the speed loop of the actuated plant and each robot's rates.  The dynamics, the
outputs (:class:`~workbench.systems.wmr_swarm.results.WmrColumns`' names) and the reset (the
guard, a camera frame, the re-synchronisation of Section 5.3) are built from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.config.settings import Compile
from workbench.control.gains import PDGains, design_gains
from workbench.control.lowlevel import LowLevel, anti_windup, dfl_law, point_ahead_law, singularity_guard, tip_function
from workbench.models import wmr as wmr_model
from workbench.models.servo import sign
from workbench.simulation.engine import AllocationProblem, System
from workbench.simulation.separation import closest_pair_sx, separation_function
from workbench.systems.energetic import EnergeticSwarm, energetic_swarm
from workbench.systems.wmr_swarm.layout import Layout, initial_state, lcg, normal
from workbench.systems.wmr_swarm.results import WMR_COLUMNS
from workbench.systems.wmr_swarm.settings import Plant, WmrSwarmScenario, multiple_of


@dataclass(frozen=True)
class WmrSwarmSystem:
    """The scenario's two-layer system, ready for the engine.

    Attributes
    ----------
    system : System
    swarm : EnergeticSwarm
        The high-level layer (its ``outputs`` read the first 2nM states).
    layout : Layout
    wmr_outputs : casadi.Function
        ``(z, u, t, p) -> (pose[3×M], v[1×M], ω[1×M], ref[2×M], error[1×M], wheels[2×M], U[2×M],
        xi[1×M], v_fb[1×M], at_limit[1×M], guards[1×M])``, named as the fields of
        :class:`~workbench.systems.wmr_swarm.results.WmrColumns`: ``v`` the robot's true speed,
        ``xi`` the speed command (the guarded, clamped ξ; the point-ahead law's v), ``v_fb`` the
        speed the controller feeds back, ``at_limit`` the seconds at the voltage limit so far,
        ``guards`` the guard's activations so far.
    gains : PDGains
    z0 : ndarray
    v_max : float
        The anti-windup bound (inf: none).
    """

    system: System
    swarm: EnergeticSwarm
    layout: Layout
    wmr_outputs: ca.Function
    gains: PDGains
    z0: np.ndarray
    v_max: float = math.inf


class _RobotLayer:
    """The WMR layer's laws on the symbols of one :func:`build`: the swarm's state ``zs`` (each
    member's x_i, v_i: the references), its accelerations ``swarm_dot`` (ẍ_d) and the time t."""

    def __init__(self, sc: WmrSwarmScenario, lay: Layout, gains: PDGains, v_max: float, zs: ca.SX,
                 swarm_dot: ca.SX, t: ca.SX):
        n, M = 2, sc.M
        self.sc, self.lay, self.gains, self.v_max = sc, lay, gains, v_max
        self.w, self.low = sc.wmr, sc.lowlevel
        self.acc = ca.reshape(swarm_dot[n * M :], n, M)
        self.x_of, self.v_of = ca.reshape(zs[: n * M], n, M), ca.reshape(zs[n * M :], n, M)
        self.dists = [ca.vertcat(*[e.symbolic(t) for e in self.w.disturbance_of(i)]) for i in range(M)]
        self.io, self.tip = point_ahead_law(), tip_function()
        self.servo = ca.DM(list(self.w.servo))
        self.geom = ca.DM([self.w.R_R, self.w.R_L, self.w.L])
        self.ode = wmr_model.wmr_ode(smooth=True)

    def fed_back(self, b):
        """The pose the controller sees: the held camera measurement, or the true pose."""
        lay = self.lay
        return b[lay.measured : lay.measured + 3] if lay.camera else b[0:3]

    def wheel_speed(self, b):
        """The robot's speed r (ω_R + ω_L)/2 from its wheels (154) (the actuated plant)."""
        lay, w = self.lay, self.w
        return wmr_model.body_velocity(b[lay.wheels], b[lay.wheels + 1], w.R_R, w.R_L, w.L)[0]

    def measured_speed(self, b):
        """The robot's speed the controller feeds back (the actuated plant): the camera's estimate
        (last two frames) or r (ω_R + ω_L)/2 from the wheels (154); None for the unicycle."""
        lay = self.lay
        if not lay.actuated:
            return None
        if lay.camera:
            return b[lay.frame + 2]
        return self.wheel_speed(b)

    def control(self, b, i: int, with_acc: bool = True):
        """(v, ω, ξ̇, error, v_fb) of WMR i from its block b; ẍ_d needs u (dynamics, outputs)."""
        low, gains = self.low, self.gains
        q = self.fed_back(b)
        ref, ref_dot = self.x_of[:, i], self.v_of[:, i]
        d = self.dists[i]
        if low.controller is LowLevel.DFL:
            ref_ddot = self.acc[:, i] if with_acc else ca.SX.zeros(2)
            v_fb = self.measured_speed(b)
            xi_dot, v, om = dfl_law(q, b[3], ref, ref_dot, ref_ddot, kp=gains.kp, kd=gains.kd, v_robot=v_fb,
                                    d=d, v_max=self.v_max, xi_min=low.xi_min)  # d: ERRATA 10
            err = ca.norm_2(ref - b[0:2])  # the true position, not the fed-back one
            v_fb = v if v_fb is None else v_fb
        else:
            e = ref - self.tip(q, low.point_ahead)
            v, om = self.io(q, low.point_ahead, ref_dot + d, e, ca.DM([low.io_gain] * 2))
            xi_dot = 0
            err = ca.norm_2(ref - self.tip(b[0:3], low.point_ahead))
            v_fb = v
        return v, om, xi_dot, err, v_fb

    def voltages(self, b, v, om):
        """Wheel references (174) and voltages (the speed loop, clipped at ±lim), and whether a
        wheel's unclipped voltage is at or over the limit."""
        w, lay = self.w, self.lay
        lim = w.voltage_limit
        wR_ref, wL_ref = wmr_model.wheel_speeds(v, om, w.R_R, w.R_L, w.L)  # (174)
        s = self.servo
        eps = w.sign_epsilon
        out, over = [], []
        for ref_w, actual, (a1, a2, a3) in ((wR_ref, b[lay.wheels], (s[0], s[1], s[2])),
                                            (wL_ref, b[lay.wheels + 1], (s[3], s[4], s[5]))):
            U = (a2 * ref_w + a3 * sign(ref_w, eps) + w.speed_gain * (ref_w - actual)) / a1
            out.append(ca.fmin(ca.fmax(U, -lim), lim) if math.isfinite(lim) else U)
            over.append(ca.fabs(U) >= lim if math.isfinite(lim) else ca.SX(0))
        return ca.vertcat(wR_ref, wL_ref), ca.vertcat(*out), ca.logic_or(over[0], over[1])

    def rates(self, z, i: int):
        """WMR i's block of ż and its outputs, by :data:`WMR_COLUMNS` name."""
        lay, w = self.lay, self.w
        b = lay.robot(z, i)
        v, om, xi_dot, err, v_fb = self.control(b, i)
        if lay.actuated:
            wheel_ref, U, over = self.voltages(b, v, om)
            xdot = self.ode(ca.vertcat(b[0:3], b[lay.wheels : lay.wheels + 2]), U, self.servo, self.geom,
                            w.sign_epsilon)
            blk = [xdot[0:3], xi_dot, xdot[3:5], ca.if_else(over, 1, 0)]
            v_true, om_true = wmr_model.body_velocity(b[lay.wheels], b[lay.wheels + 1], w.R_R, w.R_L, w.L)
        else:
            blk = [wmr_model.unicycle(b[2], v, om), xi_dot]
            wheel_ref, U = ca.vertcat(*wmr_model.wheel_speeds(v, om, w.R_R, w.R_L, w.L)), ca.SX.zeros(2)
            v_true, om_true = v, om
        if lay.camera:  # held (ZOH) or dead-reckoned between frames
            q = self.fed_back(b)
            pred = wmr_model.unicycle(q[2], v, om) if self.sc.camera.predict else ca.SX.zeros(3)
            blk += [pred, ca.SX.zeros(3)]
            if lay.actuated:
                blk.append(ca.SX.zeros(3))
        outputs = {"pose": b[0:3], "v": v_true, "omega": om_true, "ref": self.x_of[:, i], "error": err,
                   "wheels": b[lay.wheels : lay.wheels + 2] if lay.actuated else wheel_ref, "U": U, "xi": v,
                   "v_fb": v_fb, "at_limit": b[lay.at_limit] if lay.actuated else ca.SX(0),
                   "guards": z[lay.counter(i)]}
        return ca.vertcat(*blk), outputs


def build(sc: WmrSwarmScenario, compile: Compile | None = None) -> WmrSwarmSystem:
    """The one System of both layers (setup, once)."""
    sw = energetic_swarm(sc.swarm, compile=compile)
    ssys = sw.system
    n, M = 2, sc.M
    ns = 2 * n * M
    w, low = sc.wmr, sc.lowlevel
    lay = Layout(ns, M, w.plant is Plant.ACTUATED, sc.camera.enabled)
    gains = design_gains(low.design)
    v_max = w.v_max if low.controller is LowLevel.DFL else math.inf
    p = ca.SX.sym("p", ssys.parameters.size)
    z, u, t = ca.SX.sym("z", lay.nz), ca.SX.sym("u", n * M), ca.SX.sym("t")
    zs = z[:ns]
    swarm_dot = ssys.dynamics(zs, u, t, p)
    layer = _RobotLayer(sc, lay, gains, v_max, zs, swarm_dot, t)
    dynamics, wmr_outputs = _dynamics(layer, swarm_dot, z, u, t, p)
    reset = _reset(layer, z, t, p)
    B, nu = ssys.allocation.virtual(zs, t, p)
    virtual = ca.Function("virtual", [z, t, p], [B, nu], ["z", "t", "p"], ["B", "nu"])
    system = System(name=sc.name, dynamics=dynamics, parameters=ssys.parameters,
                    allocation=AllocationProblem(virtual, ssys.allocation.weights), reset=reset, sync_every=1,
                    separation=_separation(lay, ssys.parameters.size))
    return WmrSwarmSystem(system, sw, lay, wmr_outputs, gains, initial_state(sc, sw.z0, lay), v_max)


def _dynamics(layer: _RobotLayer, swarm_dot, z, u, t, p) -> tuple[ca.Function, ca.Function]:
    """ż = (the swarm's (88), each WMR's rates, 0 for the guard counters) and the outputs."""
    parts = [swarm_dot]
    columns = {name: [] for name in WMR_COLUMNS}
    for i in range(layer.sc.M):
        rates, outputs = layer.rates(z, i)
        parts.append(rates)
        for name, column in columns.items():
            column.append(outputs[name])
    parts.append(ca.SX.zeros(layer.sc.M))
    zdot = ca.vertcat(*parts)
    dynamics = ca.Function("wmr_swarm_dynamics", [z, u, t, p], [ca.cse(zdot)], ["z", "u", "t", "p"], ["zdot"])
    wmr_outputs = ca.Function("wmr_outputs", [z, u, t, p], [ca.horzcat(*columns[k]) for k in WMR_COLUMNS],
                              ["z", "u", "t", "p"], list(WMR_COLUMNS))
    return dynamics, wmr_outputs


def _reset(layer: _RobotLayer, z, t, p) -> ca.Function:
    """The engine's reset: anti-windup and guard (178), camera frame, re-synchronisation (Section 5.3)."""
    sc, lay, low = layer.sc, layer.lay, layer.low
    dt = sc.swarm.simulation.dt
    k = ca.floor(t / dt + 0.5)  # the step index
    znew = [z[i] for i in range(lay.nz)]
    frame = None
    if lay.camera:
        frame = ca.fmod(k, multiple_of(1.0 / sc.camera.rate, dt, "camera.rate")) == 0
    for i in range(sc.M):
        s0 = lay.start(i)
        if low.controller is LowLevel.DFL:
            xi = anti_windup(z[s0 + 3], layer.v_max)
            znew[s0 + 3] = singularity_guard(xi, low.xi_min)
            znew[lay.counter(i)] = z[lay.counter(i)] + (ca.fabs(xi) < low.xi_min)
        if lay.camera:
            _camera_frame(layer, z, i, frame, znew)
    if sc.sync.enabled:
        n_sync = multiple_of(sc.sync.T_swarm, dt, "sync.T_swarm")
        _resynchronise(layer, ca.vertcat(*znew), ca.logic_and(k > 0, ca.fmod(k, n_sync) == 0), znew)
    return ca.Function("wmr_swarm_reset", [z, t, p], [ca.cse(ca.vertcat(*znew))], ["z", "t", "p"], ["z_reset"])


def _camera_frame(layer: _RobotLayer, z, i: int, frame, znew: list) -> None:
    """At a frame, WMR i's ``[x̂, ŷ, θ̂] := [x, y, θ] + noise`` (Box-Muller from its MINSTD
    generators, which step on) and, for the actuated plant, the camera's speed ``v̂`` and the
    frame's position; held otherwise.  Writes into ``znew``."""
    lay, camera = layer.lay, layer.sc.camera
    sigma = (camera.noise, camera.noise, camera.noise_heading)
    s0 = lay.start(i)
    m0 = s0 + lay.measured
    new = []
    for c in range(3):
        s = z[m0 + 3 + c]
        s1 = lcg(s)
        s2 = lcg(s1)
        new.append(z[s0 + c] + sigma[c] * normal(s1, s2))
        znew[m0 + c] = ca.if_else(frame, new[c], z[m0 + c])
        znew[m0 + 3 + c] = ca.if_else(frame, s2, s)
    if lay.actuated:  # the camera's speed: the last two frames, along the new heading
        f0 = s0 + lay.frame
        v_hat = ((new[0] - z[f0]) * ca.cos(new[2]) + (new[1] - z[f0 + 1]) * ca.sin(new[2])) * camera.rate
        for c, val in enumerate((new[0], new[1], v_hat)):
            znew[f0 + c] = ca.if_else(frame, val, z[f0 + c])


def _resynchronise(layer: _RobotLayer, zmid, sync, znew: list) -> None:
    """Section 5.3 when ``sync``: each member's position := its WMR's (fed-back) position and its
    velocity := ``v (cos θ, sin θ)`` with the robot's measured speed v; the actuated compensator's
    ξ restarts from that speed.  ``zmid`` is the state after the guard and the frame; writes into
    ``znew``."""
    lay, low = layer.lay, layer.low
    n, M = 2, layer.sc.M
    for i in range(M):
        s0 = lay.start(i)
        b = lay.robot(zmid, i)
        q = layer.fed_back(b)
        if low.controller is LowLevel.IO:
            speed = layer.control(b, i, with_acc=False)[0]
            speed = layer.wheel_speed(b) if lay.actuated else speed
        elif lay.actuated:  # the robot's measured speed; the compensator restarts from it
            speed = layer.measured_speed(b)
            xi = anti_windup(speed, layer.v_max)
            hit = ca.logic_and(sync, ca.fabs(xi) < low.xi_min)
            znew[s0 + 3] = ca.if_else(sync, singularity_guard(xi, low.xi_min), zmid[s0 + 3])
            znew[lay.counter(i)] = zmid[lay.counter(i)] + hit
        else:
            speed = b[3]  # the unicycle's speed is its (guarded) ξ
        vals = (q[0], q[1], speed * ca.cos(q[2]), speed * ca.sin(q[2]))
        idx = (n * i, n * i + 1, n * M + n * i, n * M + n * i + 1)
        for j, val in zip(idx, vals):
            znew[j] = ca.if_else(sync, val, zmid[j])


def _separation(lay: Layout, n_p: int):
    """The step log's closest approaches: of the swarm's members (the first 2nM states are x, v)
    and of the robots themselves (their true positions, not the camera's)."""
    n, M = 2, lay.M
    members = lambda zz, pp: closest_pair_sx(ca.reshape(zz[: n * M], n, M))  # noqa: E731
    robots = lambda zz, pp: closest_pair_sx(ca.horzcat(*[zz[lay.start(i) : lay.start(i) + 2] for i in range(M)]))  # noqa: E731
    return separation_function(ca.SX, lay.nz, n_p, [members, robots])
