"""Where each WMR's states sit in the two-layer state z (:class:`Layout`), the camera's noise
generators held there (MINSTD, Box-Muller), and z(0) (:func:`initial_state`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.models import wmr as wmr_model
from workbench.systems.wmr_swarm.settings import InitialSpeed, WmrSwarmScenario

#: MINSTD (Park-Miller) modulus and multiplier
LCG_M, LCG_A = 2147483647.0, 16807.0


@dataclass(frozen=True)
class Layout:
    """Where each WMR's states sit in z.

    A block is ``[x, y, θ, ξ | ω_R, ω_L, t_lim | x̂, ŷ, θ̂, s_x, s_y, s_θ | x_f, y_f, v̂]``: pose and
    the compensator's ξ; for the actuated plant the wheel speeds and the time spent at the voltage
    limit; with a camera the held measurement and its noise generators; with both, the last
    frame's raw position and the camera's speed estimate.  After the M blocks: one counter per WMR
    of the guard's (178) activations."""

    n_swarm: int
    M: int
    actuated: bool
    camera: bool

    @property
    def block(self) -> int:
        return 4 + (3 if self.actuated else 0) + (6 if self.camera else 0) + \
            (3 if self.camera and self.actuated else 0)

    @property
    def nz(self) -> int:
        return self.n_swarm + self.M * (self.block + 1)

    def start(self, i: int) -> int:
        return self.n_swarm + i * self.block

    @property
    def wheels(self) -> int:
        return 4  # offset of (ω_R, ω_L) in a block

    @property
    def at_limit(self) -> int:
        return 6  # offset of the time at the voltage limit (actuated)

    @property
    def measured(self) -> int:
        return 4 + (3 if self.actuated else 0)  # offset of (x̂, ŷ, θ̂); the generators follow

    @property
    def frame(self) -> int:
        return self.measured + 6  # offset of (x_f, y_f, v̂) (camera and actuated)

    def counter(self, i: int) -> int:
        """Index of WMR i's count of guard (178) activations."""
        return self.n_swarm + self.M * self.block + i

    def robot(self, z, i: int):
        """WMR i's block of ``z``."""
        return z[self.start(i) : self.start(i) + self.block]


def lcg(s):
    """The MINSTD generator's next state ``16807 s mod (2³¹−1)`` (exact in double precision)."""
    return ca.fmod(LCG_A * s, LCG_M)


def normal(s1, s2):
    """A standard normal from two MINSTD states (Box-Muller)."""
    return ca.sqrt(-2 * ca.log(s1 / LCG_M)) * ca.cos(2 * math.pi * s2 / LCG_M)


def initial_speed(sc: WmrSwarmScenario, i: int) -> float:
    """WMR i's speed at t = 0 (``wmr.initial_speed``): ``reachable`` -- its member's ‖v0‖, for the
    actuated plant with anti-windup capped at v_max (the reachable part); ``rest`` -- 0."""
    w = sc.wmr
    if w.initial_speed is InitialSpeed.REST:
        return 0.0
    speed = float(np.linalg.norm(np.asarray(sc.swarm.agents.v0[i], float)))
    return min(speed, w.v_max)


def starts_on_reference(sc: WmrSwarmScenario, z0: np.ndarray, lay: Layout) -> tuple[bool, ...]:
    """Per WMR: does it start on its reference -- at its member's x0 (1e-9 m) with its member's v0
    (the robot's ``v (cos θ, sin θ)`` within 1e-9 (1 + ‖v0‖))?  (DFL then tracks it from t = 0.)"""
    ag = sc.swarm.agents
    out = []
    for i in range(sc.M):
        s0 = lay.start(i)
        x, y, th, xi = z0[s0 : s0 + 4]
        speed = float(wmr_model.body_velocity(z0[s0 + lay.wheels], z0[s0 + lay.wheels + 1], sc.wmr.R_R, sc.wmr.R_L,
                                              sc.wmr.L)[0]) if lay.actuated else float(xi)
        v0 = np.asarray(ag.v0[i], float)
        on = np.hypot(x - ag.x0[i][0], y - ag.x0[i][1]) <= 1e-9 and \
            np.linalg.norm(speed * np.array([math.cos(th), math.sin(th)]) - v0) <= 1e-9 * (1 + np.linalg.norm(v0))
        out.append(bool(on))
    return tuple(out)


def initial_state(sc: WmrSwarmScenario, swarm_z0: np.ndarray, lay: Layout) -> np.ndarray:
    """z(0): Table 11's swarm; WMR i at ``wmr.initial_pose[i]`` (WMR 1: (176)) or at its member's
    x0 heading along v0, at :func:`initial_speed`: the wheels at ``(v0, 0)`` through (174), the
    compensator's ξ0 = the robot's speed (at rest: +ξ_min, the guard's value); the camera
    measurement = the true pose (its speed estimate the robot's), generators seeded from
    ``camera.seed``."""
    ag = sc.swarm.agents
    w = sc.wmr
    z0 = np.zeros(lay.nz)
    z0[: lay.n_swarm] = swarm_z0
    rng = np.random.default_rng(sc.camera.seed)
    for i in range(sc.M):
        v0 = np.asarray(ag.v0[i], float)
        member_speed = float(np.linalg.norm(v0))
        speed = initial_speed(sc, i)
        if i < len(w.initial_pose):
            pose = np.asarray(w.initial_pose[i], float)
        else:
            pose = np.array([ag.x0[i][0], ag.x0[i][1], math.atan2(v0[1], v0[0]) if member_speed > 0 else 0.0])
        s0 = lay.start(i)
        z0[s0 : s0 + 3] = pose
        z0[s0 + 3] = speed if speed >= sc.lowlevel.xi_min else sc.lowlevel.xi_min
        if lay.actuated:
            z0[s0 + lay.wheels : s0 + lay.wheels + 2] = wmr_model.wheel_speeds(speed, 0.0, w.R_R, w.R_L, w.L)
        if lay.camera:
            m0 = s0 + lay.measured
            z0[m0 : m0 + 3] = pose
            z0[m0 + 3 : m0 + 6] = rng.integers(1, int(LCG_M), size=3)
            if lay.actuated:  # the frame before t = 0, so that the first frame's estimate is the speed
                back = speed / sc.camera.rate
                z0[s0 + lay.frame : s0 + lay.frame + 3] = (pose[0] - back * math.cos(pose[2]),
                                                           pose[1] - back * math.sin(pose[2]), speed)
    return z0


