"""The two-layer WMR swarm of Chapter 5 as ONE engine :class:`~workbench.simulation.engine.System`.

High level: the energetic swarm of Chapter 3 (:mod:`workbench.systems.energetic`), its
sliding-mode virtual controller and the allocation (146) of Tables 13/15, solved by the engine.
Low level: one WMR per swarm member -- the unicycle (165) or the actuated WMR (156) -- driven by
dynamic feedback linearisation (168)-(178) or by the point-ahead law (74)-(76)
(:mod:`workbench.control.lowlevel`), tracking ``x_d = x_i``, ``ẋ_d = v_i`` and ``ẍ_d = v̇_i`` of its
member, with ``v̇_i`` from (88) evaluated inside the dynamics from the held u^ext.

State ``z = [swarm x, v (2nM) | WMR 1 | … | WMR M | guard counts (M)]`` with each WMR block
``[x, y, θ, ξ (, ω_R, ω_L, t_lim) (, x̂, ŷ, θ̂, s_x, s_y, s_θ) (, x_f, y_f, v̂)]``: pose, the
compensator state ξ of (168); for the actuated plant the wheel speeds and the time spent with a
wheel at its voltage limit (the integral of the indicator, inside the step); with a camera the held
measurement and the states of its noise generators; with both, the last frame's position and the
camera's speed estimate.  One counter per WMR of the guard's (178) activations (:class:`Layout`).

**Fed back from the robot** (issue 23).  The DFL's ``η̇`` is the robot's: for the actuated plant
``v = (R_R ω_R + R_L ω_L)/2`` (154) from its wheels, or with a camera ``v̂`` from its last two
frames; for the unicycle v = ξ (:func:`workbench.control.lowlevel.dfl_law`).  The actuated
compensator's ξ -- the speed command -- is held within ``±v_max``, ``v_max = min_w R_w (a1_w U_lim −
a3_w)/a2_w``, the speed the servos (157) settle at under the voltage limit
(:func:`~workbench.control.lowlevel.reachable_speed`; anti-windup by conditional integration and a
clamp in the reset).  The robots start at their member's speed, at most v_max
(``wmr.initial_speed``).

The engine's ``reset`` Function is applied at the start of every step (``sync_every = 1``) and
does, in order:

1. the anti-windup clamp and the guard (178) on every ξ (a state reset, as the thesis words it;
   the same saturation is used for the division in (173) inside the dynamics, so that no RK4
   stage divides by ~0);
2. with a camera, at each frame (every ``1/rate`` s): ``[x̂, ŷ, θ̂] := [x, y, θ] + noise``, the
   noise Gaussian by Box-Muller from MINSTD generators (``s ← 16807 s mod (2³¹−1)``, exact in
   double precision) held in the state -- seeded, reproducible, and inside the compiled step; for
   the actuated plant ``v̂ := ((x̂ − x_f) cos θ̂ + (ŷ − y_f) sin θ̂) · rate`` and ``(x_f, y_f) := (x̂, ŷ)``;
3. every T_swarm (not at t = 0: Section 5.3's step 1 lets the swarm run first): each member's
   position := its WMR's (fed-back) position and its velocity := ``v (cos θ, sin θ)`` with the
   robot's measured speed v; the actuated compensator's ξ restarts from that speed.

Between frames the controller sees the held measurement (a zero-order hold of the camera), or,
with ``camera.predict = true``, the last frame dead-reckoned with the commanded (v, ω) (the
unicycle (165) integrated from the frame on).

Per-run robot diagnostics (:meth:`WmrLayerResult.diagnostics`, ``summary.json``'s
``wmr.diagnostics``) and the warnings ACTUATOR_SATURATED (a robot more than
:data:`SATURATION_SHARE_LIMIT` of the run at its voltage limit) and SINGULARITY_GUARD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import casadi as ca
import numpy as np

from workbench.config import validate as V
from workbench.config.expressions import TimeExpression
from workbench.config.scenario import DEFAULT_KIND, Scenario, from_dict, table_without
from workbench.config.settings import Compile
from workbench.control.gains import GainDesign, GainMethod, PDGains, design_gains
from workbench.control.lowlevel import XI_MIN, LowLevel, anti_windup, dfl_law, point_ahead_law, reachable_speed, \
    singularity_guard, tip_function
from workbench.errors import InputError
from workbench.models import wmr as wmr_model
from workbench.models.servo import sign
from workbench.systems.energetic import EnergeticSwarm, bound_schedule, energetic_swarm

#: this module's sections of a scenario file (the rest is an energetic-swarm scenario)
SECTIONS = ("wmr", "lowlevel", "sync", "camera")
#: Table 9 (right, left) in the order of :data:`workbench.models.wmr.PARAMETERS`
TABLE_9 = {"a1_R": 23.15147, "a2_R": 0.72736, "a3_R": -0.1642, "a1_L": 30.4327, "a2_L": 0.9131, "a3_L": -0.79022}
#: MINSTD (Park-Miller) modulus and multiplier
_LCG_M, _LCG_A = 2147483647.0, 16807.0


class Plant(str, Enum):
    KINEMATIC = "kinematic"  # the unicycle (165)
    ACTUATED = "actuated"  # (156): wheel speeds from (174) through the servos (157)


class InitialSpeed(str, Enum):
    """``wmr.initial_speed``: how fast each robot (and its compensator's ξ) starts."""

    REACHABLE = "reachable"  # its member's ‖v0‖, for the actuated plant capped at v_max (reachable_speed)
    REST = "rest"  # wheels at rest; ξ0 = +ξ_min, the guard's value (173 cannot start at ξ = 0)


#: a run whose robots spend more than this share of the run at their voltage limit warns
#: (ACTUATOR_SATURATED): the lab scenario thesis-5.4-lab spends 0 %, thesis-5.4 actuated most of it
SATURATION_SHARE_LIMIT = 0.05


# ----------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class WmrSettings:
    """The WMRs: plant, geometry (ERRATA 9: always explicit), initial poses, disturbance, servos.

    ``initial_pose`` lists the poses of the first WMRs (WMR 1: (176)); the others start at
    their member's position, heading along its initial velocity, at the speed ``initial_speed``
    says.  ``servo`` holds (157)'s a1, a2, a3 per wheel (Table 9 unless ``servo_source`` names a
    file of ``identify --json``).  ``anti_windup``: hold the compensator's ξ within ±v_max
    (:func:`workbench.control.lowlevel.reachable_speed`) for the actuated plant.
    """

    plant: Plant
    R_R: float
    R_L: float
    L: float
    initial_pose: tuple
    disturbance: tuple  # two TimeExpressions: every WMR's (or WMR 1's when per_robot is given)
    servo: tuple  # values in the order of wmr_model.PARAMETERS
    voltage_limit: float
    speed_gain: float
    sign_epsilon: float
    servo_source: str = "Table 9"
    initial_speed: InitialSpeed = InitialSpeed.REACHABLE
    anti_windup: bool = True
    #: one pair of TimeExpressions per WMR (``wmr.disturbance`` as a list of M pairs); () = common
    disturbance_per_robot: tuple = ()

    def disturbance_of(self, i: int) -> tuple:
        """WMR i's disturbance ``(d_x, d_y)``, entering ``η̈ = u + d`` (ERRATA 10)."""
        return self.disturbance_per_robot[i] if self.disturbance_per_robot else self.disturbance

    @property
    def v_max(self) -> float:
        """The anti-windup bound (reachable_speed at voltage_limit); inf for the kinematic plant
        or without anti-windup."""
        if self.plant is not Plant.ACTUATED or not self.anti_windup:
            return math.inf
        return reachable_speed(self.servo, (self.R_R, self.R_L), self.voltage_limit)


@dataclass(frozen=True)
class LowLevelSettings:
    controller: LowLevel
    design: GainDesign
    xi_min: float = XI_MIN
    point_ahead: float = 0.05
    io_gain: float = 4.0


@dataclass(frozen=True)
class SyncSettings:
    """Section 5.3: T_swarm (inf: never; the layers of Section 5.2)."""

    T_swarm: float = math.inf

    @property
    def enabled(self) -> bool:
        return math.isfinite(self.T_swarm)


@dataclass(frozen=True)
class CameraSettings:
    """The vision feedback (Section 4.3): frames at ``rate`` Hz (0: off), Gaussian noise."""

    rate: float = 0.0
    noise: float = 0.005
    noise_heading: float = 0.01
    seed: int = 0
    predict: bool = False

    @property
    def enabled(self) -> bool:
        return self.rate > 0


@dataclass(frozen=True)
class WmrSwarmScenario:
    """A ``kind = "wmr-swarm"`` scenario: an energetic swarm and its WMR layer."""

    name: str
    swarm: Scenario
    wmr: WmrSettings
    lowlevel: LowLevelSettings
    sync: SyncSettings
    camera: CameraSettings
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def M(self) -> int:
        return self.swarm.M

    def with_overrides(self, overrides: dict) -> "WmrSwarmScenario":
        from workbench.config.scenario import apply_overrides

        return load(apply_overrides(self.raw, overrides), self.name)


def _servo_file(path: str) -> dict:
    """(157)'s parameters of a WMR from the JSON of ``workbench identify --json``, read through
    :func:`workbench.readers.read_json` (a regular file, size and depth capped) and checked against
    the servo limits of :class:`workbench.identification.specs.ServoLimits` (a1 > 0, a2 >= 0,
    |a3| and magnitudes capped, finite)."""
    from workbench.identification.specs import check_servo_parameter
    from workbench.readers import read_json

    key = "wmr.servo_params"
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise InputError(key, f"{path}: no such file")
    try:
        doc = read_json(p, key, what="servo-parameter JSON file")
    except InputError as exc:
        raise InputError(key, f"{path}: {exc.message}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("parameters"), dict):
        raise InputError(key, f"{path}: not an identification result (no 'parameters' table)")
    model = doc.get("model")
    if model != "wmr":
        raise InputError(key, f"{path}: holds a {model!r} model; a WMR model (workbench identify on WMR data) is needed")
    values = {}
    for name in wmr_model.PARAMETERS:
        entry = doc["parameters"].get(name)
        value = entry.get("value") if isinstance(entry, dict) else entry
        if value is None:
            raise InputError(key, f"{path}: parameter {name} missing or not a finite number")
        try:
            values[name] = check_servo_parameter(name, value, key)
        except InputError as exc:
            raise InputError(key, f"{path}: parameter {exc.message}") from None
    return values


def _wmr(r: dict, M: int) -> WmrSettings:
    V.no_unknown_keys(r, {"plant", "wheel_radius_right", "wheel_radius_left", "wheel_radius", "axle_length",
                          "initial_pose", "disturbance", "servo", "servo_params", "voltage_limit", "speed_gain",
                          "sign_epsilon", "initial_speed", "anti_windup"}, "wmr")
    plant = V.choice(r.get("plant", "kinematic"), "wmr.plant", Plant)
    pos = dict(minimum=0, strict=True)
    both = r.get("wheel_radius")
    if both is not None:
        R_R = R_L = V.number(both, "wmr.wheel_radius", **pos)
    else:
        for k in ("wheel_radius_right", "wheel_radius_left"):
            if k not in r:
                raise InputError(f"wmr.{k}", "missing (the thesis gives no geometry: ERRATA 9)")
        R_R = V.number(r["wheel_radius_right"], "wmr.wheel_radius_right", **pos)
        R_L = V.number(r["wheel_radius_left"], "wmr.wheel_radius_left", **pos)
    if "axle_length" not in r:
        raise InputError("wmr.axle_length", "missing (the thesis gives no geometry: ERRATA 9)")
    L = V.number(r["axle_length"], "wmr.axle_length", **pos)
    poses = r.get("initial_pose", [])
    if not isinstance(poses, list) or len(poses) > M:
        raise InputError("wmr.initial_pose", f"expected a list of at most {M} poses [x, y, theta]")
    poses = V.matrix(poses, "wmr.initial_pose", len(poses), 3) if poses else ()
    dist = r.get("disturbance", ["0", "0"])
    per_robot = ()
    if isinstance(dist, list) and dist and all(isinstance(e, list) for e in dist):  # one pair per WMR
        if len(dist) != M or any(len(e) != 2 for e in dist):
            raise InputError("wmr.disturbance", f"expected two expressions of t (x and y), or {M} such pairs "
                                                f"(one per WMR), got {len(dist)} entries")
        per_robot = tuple(tuple(TimeExpression.of(e, f"wmr.disturbance[{i + 1}][{j + 1}]") for j, e in enumerate(pair))
                          for i, pair in enumerate(dist))
        dist = per_robot[0]
    elif not isinstance(dist, list) or len(dist) != 2:
        raise InputError("wmr.disturbance", "expected two expressions of t (x and y), or one such pair per WMR")
    else:
        dist = tuple(TimeExpression.of(e, f"wmr.disturbance[{j + 1}]") for j, e in enumerate(dist))
    source = "Table 9"
    servo_params = V.string(r.get("servo_params", ""), "wmr.servo_params")
    if servo_params and plant is Plant.KINEMATIC:
        raise InputError("wmr.servo_params", "the kinematic plant (165) has no servos, so servo parameters would be "
                                             "ignored: use wmr.plant = \"actuated\" (--plant actuated), or drop them")
    if servo_params:
        servo = _servo_file(servo_params)
        source = servo_params
    else:
        s = V.table(r.get("servo", TABLE_9), "wmr.servo")
        V.no_unknown_keys(s, set(wmr_model.PARAMETERS), "wmr.servo")
        servo = {k: V.number(s.get(k, TABLE_9[k]), f"wmr.servo.{k}") for k in wmr_model.PARAMETERS}
        for k in ("a1_R", "a1_L"):
            if servo[k] == 0:
                raise InputError(f"wmr.servo.{k}", "a1 = 0 leaves the wheel uncontrollable")
    anti = r.get("anti_windup", True)
    if not isinstance(anti, bool):
        raise InputError("wmr.anti_windup", f"must be true or false, got {anti!r}")
    settings = WmrSettings(
        plant=plant, R_R=R_R, R_L=R_L, L=L, initial_pose=poses, disturbance=dist,
        servo=tuple(servo[k] for k in wmr_model.PARAMETERS),
        voltage_limit=V.number(r.get("voltage_limit", 2.5), "wmr.voltage_limit", **pos, allow_inf=True),
        speed_gain=V.number(r.get("speed_gain", 20.0), "wmr.speed_gain", minimum=0),
        sign_epsilon=V.number(r.get("sign_epsilon", 0.01), "wmr.sign_epsilon", **pos),
        servo_source=source,
        initial_speed=V.choice(r.get("initial_speed", "reachable"), "wmr.initial_speed", InitialSpeed),
        anti_windup=anti, disturbance_per_robot=per_robot,
    )
    return settings


def _lowlevel(r: dict) -> LowLevelSettings:
    V.no_unknown_keys(r, {"controller", "gains", "kp", "kd", "poles", "Q", "R", "xi_min", "point_ahead",
                          "io_gain"}, "lowlevel")
    pos = dict(minimum=0, strict=True)
    method = V.choice(r.get("gains", "direct"), "lowlevel.gains", GainMethod)
    poles = r.get("poles", [-2.0, -2.0])
    poles = V.vector(poles, "lowlevel.poles", 2)
    if any(p >= 0 for p in poles):
        raise InputError("lowlevel.poles", f"must be negative (stable), got {list(poles)}")
    design = GainDesign(method, V.number(r.get("kp", 4.0), "lowlevel.kp", **pos),
                        V.number(r.get("kd", 4.0), "lowlevel.kd", **pos), tuple(poles),
                        V.vector(r.get("Q", [16.0, 8.0]), "lowlevel.Q", 2, minimum=0),
                        V.number(r.get("R", 1.0), "lowlevel.R", **pos))
    if method is GainMethod.LQR and design.Q[0] <= 0:
        raise InputError("lowlevel.Q", "q1 must be > 0 (otherwise k_p = 0)")
    try:
        design_gains(design)
    except ValueError as exc:
        raise InputError("lowlevel.gains", str(exc)) from None
    return LowLevelSettings(V.choice(r.get("controller", "dfl"), "lowlevel.controller", LowLevel), design,
                            V.number(r.get("xi_min", XI_MIN), "lowlevel.xi_min", **pos),
                            V.number(r.get("point_ahead", 0.05), "lowlevel.point_ahead", **pos),
                            V.number(r.get("io_gain", 4.0), "lowlevel.io_gain", **pos))


def _multiple_of(value: float, dt: float, key: str) -> int:
    n = round(value / dt)
    if n < 1 or abs(n * dt - value) > 1e-9 * max(1.0, value):
        raise InputError(key, f"{value:g} s is not a multiple of dt = {dt:g} s")
    return int(n)


def load(raw: dict, name: str) -> WmrSwarmScenario:
    """Validate a ``kind = "wmr-swarm"`` scenario (errors name the key)."""
    swarm_raw = table_without(raw, {*SECTIONS, "kind"})
    swarm_raw["kind"] = DEFAULT_KIND
    swarm = from_dict(swarm_raw, name=name)
    if swarm.dimension != 2:
        raise InputError("dimension", "WMRs move in the plane: dimension must be 2")
    for section in ("wmr", "lowlevel"):
        if section not in raw:
            raise InputError(section, "missing section")
    wmr = _wmr(V.table(raw["wmr"], "wmr"), swarm.M)
    low = _lowlevel(V.table(raw["lowlevel"], "lowlevel"))
    if not wmr.v_max > low.xi_min:
        raise InputError("wmr.voltage_limit", f"at {wmr.voltage_limit:g} V the servos reach only {wmr.v_max:.3g} m/s, "
                                              f"not above the guard's xi_min = {low.xi_min:g} m/s (178)")
    s = V.table(raw.get("sync", {}), "sync")
    V.no_unknown_keys(s, {"T_swarm"}, "sync")
    T_swarm = V.number(s.get("T_swarm", math.inf), "sync.T_swarm", minimum=0, strict=True, allow_inf=True)
    if math.isfinite(T_swarm):
        _multiple_of(T_swarm, swarm.simulation.dt, "sync.T_swarm")
    c = V.table(raw.get("camera", {}), "camera")
    V.no_unknown_keys(c, {"rate", "noise", "noise_heading", "seed", "predict"}, "camera")
    predict = c.get("predict", False)
    if not isinstance(predict, bool):
        raise InputError("camera.predict", f"must be true or false, got {predict!r}")
    rate = V.number(c.get("rate", 0.0), "camera.rate", minimum=0)
    if rate > 0:
        _multiple_of(1.0 / rate, swarm.simulation.dt, "camera.rate (its period)")
    seed = c.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("camera.seed", f"must be a whole number >= 0, got {seed!r}")
    camera = CameraSettings(rate, V.number(c.get("noise", 0.005), "camera.noise", minimum=0),
                            V.number(c.get("noise_heading", 0.01), "camera.noise_heading", minimum=0), seed,
                            predict)
    return WmrSwarmScenario(name, swarm, wmr, low, SyncSettings(T_swarm), camera, raw=raw)


# ----------------------------------------------------------------------------- the system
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
        xi[1×M], v_fb[1×M], at_limit[1×M], guards[1×M])``: ``v`` the robot's true speed, ``xi`` the
        speed command (the guarded, clamped ξ; the point-ahead law's v), ``v_fb`` the speed the
        controller feeds back, ``at_limit`` the seconds at the voltage limit so far, ``guards``
        the guard's activations so far.
    gains : PDGains
    z0 : ndarray
    v_max : float
        The anti-windup bound (inf: none).
    """

    system: object
    swarm: EnergeticSwarm
    layout: Layout
    wmr_outputs: ca.Function
    gains: PDGains
    z0: np.ndarray
    v_max: float = math.inf


def _normal(s1, s2):
    """A standard normal from two MINSTD states (Box-Muller)."""
    return ca.sqrt(-2 * ca.log(s1 / _LCG_M)) * ca.cos(2 * math.pi * s2 / _LCG_M)


def _lcg(s):
    return ca.fmod(_LCG_A * s, _LCG_M)


def build(sc: WmrSwarmScenario, compile: Compile | None = None) -> WmrSwarmSystem:
    """The one System of both layers (setup, once)."""
    from workbench.simulation.engine import AllocationProblem, System

    sw = energetic_swarm(sc.swarm, compile=compile)
    ssys = sw.system
    n, M = 2, sc.M
    ns = 2 * n * M
    w, low = sc.wmr, sc.lowlevel
    lay = Layout(ns, M, w.plant is Plant.ACTUATED, sc.camera.enabled)
    gains = design_gains(low.design)
    dt = sc.swarm.simulation.dt
    v_max = w.v_max if low.controller is LowLevel.DFL else math.inf
    p = ca.SX.sym("p", ssys.parameters.size)
    z, u, t = ca.SX.sym("z", lay.nz), ca.SX.sym("u", n * M), ca.SX.sym("t")
    zs = z[:ns]
    swarm_dot = ssys.dynamics(zs, u, t, p)
    acc = ca.reshape(swarm_dot[n * M :], n, M)
    x_of, v_of = ca.reshape(zs[: n * M], n, M), ca.reshape(zs[n * M :], n, M)
    dists = [ca.vertcat(*[e.symbolic(t) for e in w.disturbance_of(i)]) for i in range(M)]
    io, tip = point_ahead_law(), tip_function()
    servo = ca.DM(list(w.servo))
    geom = ca.DM([w.R_R, w.R_L, w.L])
    ode = wmr_model.wmr_ode(smooth=True)
    lim = w.voltage_limit

    def fed_back(b):
        """The pose the controller sees: the held camera measurement, or the true pose."""
        return b[lay.measured : lay.measured + 3] if lay.camera else b[0:3]

    def measured_speed(b):
        """The robot's speed the controller feeds back (the actuated plant): the camera's estimate
        (last two frames) or r (ω_R + ω_L)/2 from the wheels (154); None for the unicycle."""
        if not lay.actuated:
            return None
        if lay.camera:
            return b[lay.frame + 2]
        return wmr_model.body_velocity(b[lay.wheels], b[lay.wheels + 1], w.R_R, w.R_L, w.L)[0]

    def control(b, i, with_acc=True):
        """(v, ω, ξ̇, error, v_fb) of WMR i from its block b; ẍ_d needs u (dynamics, outputs)."""
        q = fed_back(b)
        ref, ref_dot = x_of[:, i], v_of[:, i]
        d = dists[i]
        if low.controller is LowLevel.DFL:
            ref_ddot = acc[:, i] if with_acc else ca.SX.zeros(2)
            v_fb = measured_speed(b)
            xi_dot, v, om = dfl_law(q, b[3], ref, ref_dot, ref_ddot, kp=gains.kp, kd=gains.kd, v_robot=v_fb,
                                    d=d, v_max=v_max, xi_min=low.xi_min)  # d: ERRATA 10
            err = ca.norm_2(ref - b[0:2])  # the true position, not the fed-back one
            v_fb = v if v_fb is None else v_fb
        else:
            e = ref - tip(q, low.point_ahead)
            v, om = io(q, low.point_ahead, ref_dot + d, e, ca.DM([low.io_gain] * 2))
            xi_dot = 0
            err = ca.norm_2(ref - tip(b[0:3], low.point_ahead))
            v_fb = v
        return v, om, xi_dot, err, v_fb

    def voltages(b, v, om):
        """Wheel references (174) and voltages (the speed loop, clipped at ±lim), and whether a
        wheel's unclipped voltage is at or over the limit."""
        wR_ref, wL_ref = wmr_model.wheel_speeds(v, om, w.R_R, w.R_L, w.L)  # (174)
        s = servo
        eps = w.sign_epsilon
        out, over = [], []
        for ref_w, actual, (a1, a2, a3) in ((wR_ref, b[lay.wheels], (s[0], s[1], s[2])),
                                            (wL_ref, b[lay.wheels + 1], (s[3], s[4], s[5]))):
            U = (a2 * ref_w + a3 * sign(ref_w, eps) + w.speed_gain * (ref_w - actual)) / a1
            out.append(ca.fmin(ca.fmax(U, -lim), lim) if math.isfinite(lim) else U)
            over.append(ca.fabs(U) >= lim if math.isfinite(lim) else ca.SX(0))
        return ca.vertcat(wR_ref, wL_ref), ca.vertcat(*out), ca.logic_or(over[0], over[1])

    # --- dynamics
    parts = [swarm_dot]
    out_cols = {k: [] for k in ("pose", "v", "omega", "ref", "error", "wheels", "U", "xi", "v_fb", "at_limit",
                                "guards")}
    for i in range(M):
        b = z[lay.start(i) : lay.start(i) + lay.block]
        v, om, xi_dot, err, v_fb = control(b, i)
        if lay.actuated:
            wheel_ref, U, over = voltages(b, v, om)
            xdot = ode(ca.vertcat(b[0:3], b[lay.wheels : lay.wheels + 2]), U, servo, geom, w.sign_epsilon)
            blk = [xdot[0:3], xi_dot, xdot[3:5], ca.if_else(over, 1, 0)]
            v_true, om_true = wmr_model.body_velocity(b[lay.wheels], b[lay.wheels + 1], w.R_R, w.R_L, w.L)
        else:
            blk = [wmr_model.unicycle(b[2], v, om), xi_dot]
            wheel_ref, U = ca.vertcat(*wmr_model.wheel_speeds(v, om, w.R_R, w.R_L, w.L)), ca.SX.zeros(2)
            v_true, om_true = v, om
        if lay.camera:  # held (ZOH) or dead-reckoned between frames
            q = fed_back(b)
            pred = wmr_model.unicycle(q[2], v, om) if sc.camera.predict else ca.SX.zeros(3)
            blk += [pred, ca.SX.zeros(3)]
            if lay.actuated:
                blk.append(ca.SX.zeros(3))
        parts.append(ca.vertcat(*blk))
        out_cols["pose"].append(b[0:3])
        out_cols["v"].append(v_true)
        out_cols["omega"].append(om_true)
        out_cols["ref"].append(x_of[:, i])
        out_cols["error"].append(err)
        out_cols["wheels"].append(b[lay.wheels : lay.wheels + 2] if lay.actuated else wheel_ref)
        out_cols["U"].append(U)
        out_cols["xi"].append(v)
        out_cols["v_fb"].append(v_fb)
        out_cols["at_limit"].append(b[lay.at_limit] if lay.actuated else ca.SX(0))
        out_cols["guards"].append(z[lay.counter(i)])
    parts.append(ca.SX.zeros(M))
    zdot = ca.vertcat(*parts)
    dynamics = ca.Function("wmr_swarm_dynamics", [z, u, t, p], [ca.cse(zdot)], ["z", "u", "t", "p"], ["zdot"])
    names = list(out_cols)
    wmr_outputs = ca.Function("wmr_outputs", [z, u, t, p], [ca.horzcat(*out_cols[k]) for k in names],
                              ["z", "u", "t", "p"], names)

    # --- reset: anti-windup and guard (178), camera frame, re-synchronisation (Section 5.3)
    k = ca.floor(t / dt + 0.5)  # the step index
    znew = [z[i] for i in range(lay.nz)]
    frame = None
    if lay.camera:
        frame = ca.fmod(k, _multiple_of(1.0 / sc.camera.rate, dt, "camera.rate")) == 0
    sync = None
    if sc.sync.enabled:
        n_sync = _multiple_of(sc.sync.T_swarm, dt, "sync.T_swarm")
        sync = ca.logic_and(k > 0, ca.fmod(k, n_sync) == 0)
    sigma = (sc.camera.noise, sc.camera.noise, sc.camera.noise_heading)
    for i in range(M):
        s0 = lay.start(i)
        if low.controller is LowLevel.DFL:
            xi = anti_windup(z[s0 + 3], v_max)
            znew[s0 + 3] = singularity_guard(xi, low.xi_min)
            znew[lay.counter(i)] = z[lay.counter(i)] + (ca.fabs(xi) < low.xi_min)
        if lay.camera:
            m0 = s0 + lay.measured
            new = []
            for c in range(3):
                s = z[m0 + 3 + c]
                s1 = _lcg(s)
                s2 = _lcg(s1)
                new.append(z[s0 + c] + sigma[c] * _normal(s1, s2))
                znew[m0 + c] = ca.if_else(frame, new[c], z[m0 + c])
                znew[m0 + 3 + c] = ca.if_else(frame, s2, s)
            if lay.actuated:  # the camera's speed: the last two frames, along the new heading
                f0 = s0 + lay.frame
                v_hat = ((new[0] - z[f0]) * ca.cos(new[2]) + (new[1] - z[f0 + 1]) * ca.sin(new[2])) * sc.camera.rate
                for c, val in enumerate((new[0], new[1], v_hat)):
                    znew[f0 + c] = ca.if_else(frame, val, z[f0 + c])
    if sync is not None:
        zmid = ca.vertcat(*znew)
        for i in range(M):
            s0 = lay.start(i)
            b = zmid[s0 : s0 + lay.block]
            q = fed_back(b)
            if low.controller is LowLevel.IO:
                speed = control(b, i, with_acc=False)[0]
                speed = wmr_model.body_velocity(b[lay.wheels], b[lay.wheels + 1], w.R_R, w.R_L, w.L)[0] \
                    if lay.actuated else speed
            elif lay.actuated:  # the robot's measured speed; the compensator restarts from it
                speed = measured_speed(b)
                xi = anti_windup(speed, v_max)
                hit = ca.logic_and(sync, ca.fabs(xi) < low.xi_min)
                znew[s0 + 3] = ca.if_else(sync, singularity_guard(xi, low.xi_min), zmid[s0 + 3])
                znew[lay.counter(i)] = zmid[lay.counter(i)] + hit
            else:
                speed = b[3]  # the unicycle's speed is its (guarded) ξ
            vals = (q[0], q[1], speed * ca.cos(q[2]), speed * ca.sin(q[2]))
            idx = (n * i, n * i + 1, n * M + n * i, n * M + n * i + 1)
            for j, val in zip(idx, vals):
                znew[j] = ca.if_else(sync, val, zmid[j])
    reset = ca.Function("wmr_swarm_reset", [z, t, p], [ca.cse(ca.vertcat(*znew))], ["z", "t", "p"], ["z_reset"])
    virtual_s = ssys.allocation.virtual
    B, nu = virtual_s(zs, t, p)
    virtual = ca.Function("virtual", [z, t, p], [B, nu], ["z", "t", "p"], ["B", "nu"])
    system = System(name=sc.name, dynamics=dynamics, parameters=ssys.parameters,
                    allocation=AllocationProblem(virtual, ssys.allocation.weights), reset=reset, sync_every=1,
                    separation=_separation(lay, ssys.parameters.size))
    return WmrSwarmSystem(system, sw, lay, wmr_outputs, gains, initial_state(sc, sw.z0, lay), v_max)


def _separation(lay: Layout, n_p: int):
    """The step log's closest approaches: of the swarm's members (the first 2nM states are x, v)
    and of the robots themselves (their true positions, not the camera's)."""
    from workbench.simulation.separation import closest_pair_sx, separation_function

    n, M = 2, lay.M
    members = lambda zz, pp: closest_pair_sx(ca.reshape(zz[: n * M], n, M))  # noqa: E731
    robots = lambda zz, pp: closest_pair_sx(ca.horzcat(*[zz[lay.start(i) : lay.start(i) + 2] for i in range(M)]))  # noqa: E731
    return separation_function(ca.SX, lay.nz, n_p, [members, robots])


def initial_speed(sc: WmrSwarmScenario, i: int) -> float:
    """WMR i's speed at t = 0 (``wmr.initial_speed``): ``reachable`` -- its member's ‖v0‖, for the
    actuated plant with anti-windup capped at v_max (the reachable part); ``rest`` -- 0."""
    w = sc.wmr
    if w.initial_speed is InitialSpeed.REST:
        return 0.0
    speed = float(np.linalg.norm(np.asarray(sc.swarm.agents.v0[i], float)))
    return min(speed, w.v_max)


def starts_on_reference(sc: WmrSwarmScenario, z0: np.ndarray, lay: Layout) -> tuple:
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
            z0[m0 + 3 : m0 + 6] = rng.integers(1, int(_LCG_M), size=3)
            if lay.actuated:  # the frame before t = 0, so that the first frame's estimate is the speed
                back = speed / sc.camera.rate
                z0[s0 + lay.frame : s0 + lay.frame + 3] = (pose[0] - back * math.cos(pose[2]),
                                                           pose[1] - back * math.sin(pose[2]), speed)
    return z0


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class WmrLayerResult:
    """The WMR layer of a run (rows as the swarm's).

    pose (K, M, 3), v, omega, error (K, M), ref (K, M, 2), wheels (K, M, 2) (reference wheel
    speeds (174) for the kinematic plant, the servo states for the actuated one), U (K, M, 2);
    xi (K, M) the speed command (the compensator's guarded, clamped ξ), v_fb (K, M) the speed fed
    back (the wheels' or the camera's; ξ for the unicycle), at_limit (K, M) the seconds so far at
    the voltage limit, guards (K, M) the guard's activations so far; ``guard_counts`` and
    ``at_limit_s`` their values at the run's end, per WMR."""

    t: np.ndarray
    pose: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    ref: np.ndarray
    error: np.ndarray
    wheels: np.ndarray
    U: np.ndarray
    singularity_resets: int
    actuated: bool
    t_start: float
    centre: np.ndarray | None = None  # (K, 2): x̄ (95) of the robots themselves
    T: np.ndarray | None = None  # (K,): T (97) of the robots (velocities v (cos θ, sin θ))
    J: np.ndarray | None = None  # (K,): J (101) of the robots
    step_t: np.ndarray | None = field(default=None, repr=False)  # (n_steps,)
    #: (n_steps,), (n_steps, 2): the robots' closest approach at every step (the step log's) and its pair
    step_min_distance: np.ndarray | None = field(default=None, repr=False)
    step_min_pair: np.ndarray | None = field(default=None, repr=False)
    xi: np.ndarray | None = field(default=None, repr=False)
    v_fb: np.ndarray | None = field(default=None, repr=False)
    at_limit: np.ndarray | None = field(default=None, repr=False)
    guards: np.ndarray | None = field(default=None, repr=False)
    guard_counts: tuple = ()
    at_limit_s: tuple = ()
    t_final: float = float("nan")
    v_max: float = math.inf  # the anti-windup bound (inf: none)
    voltage_limit: float = math.inf
    starts_on_reference: tuple = ()  # per WMR: at its member's position with its velocity at t = 0

    def window(self, name: str) -> tuple:
        """``(t_from, t_to)`` of a named window: ``"whole_run"`` [0, t_final] or ``"steady"``
        [t_start, t_final] (the scenario's steady_state_fraction · t_final)."""
        if name not in ("whole_run", "steady"):
            raise ValueError(f"unknown window {name!r}")
        end = float(self.t[-1]) if len(self.t) else float("nan")
        return (0.0 if name == "whole_run" else float(self.t_start), end)

    def tracking(self) -> dict:
        """Each WMR's RMS and max tracking error over both windows (:meth:`window`), named."""
        out = {}
        for name in ("whole_run", "steady"):
            t0, t1 = self.window(name)
            out[name] = {"t_from": t0, "t_to": t1, **self.errors(t0)}
        return out

    def closest_approach(self) -> list:
        """Each robot's own closest approach to any other robot: ``(distance, other (1-based), t)``,
        the least over the stored rows and the step log's every-step minima of the pairs it is in."""
        K, M = self.pose.shape[0], self.pose.shape[1]
        best = [(math.inf, 0, float("nan")) for _ in range(M)]
        if M < 2 or not K:
            return best
        x = self.pose[..., :2]
        D = np.linalg.norm(x[:, :, None, :] - x[:, None, :, :], axis=-1)
        D[:, np.arange(M), np.arange(M)] = np.inf
        D = np.where(np.isfinite(D), D, np.inf)
        for i in range(M):
            k, j = np.unravel_index(int(np.argmin(D[:, i, :])), (K, M))
            best[i] = (float(D[k, i, j]), int(j) + 1, float(self.t[k]))
        if self.step_min_distance is not None:
            d = np.asarray(self.step_min_distance, float)
            pair = np.asarray(self.step_min_pair, float).reshape(-1, 2)
            for i in range(M):
                mine = np.isfinite(d) & ((pair[:, 0] == i) | (pair[:, 1] == i))
                if mine.any():
                    k = int(np.flatnonzero(mine)[np.argmin(d[mine])])
                    if d[k] < best[i][0]:
                        other = int(pair[k, 1] if pair[k, 0] == i else pair[k, 0])
                        best[i] = (float(d[k]), other + 1, float(self.step_t[k]))
        return best

    def diagnostics(self) -> list:
        """Per robot (issue 23): whether it starts on its reference, the share of the run at the
        voltage limit (None for the kinematic plant), the guard's (178) activations, the largest
        |ξ − v| between the speed command and the robot's true speed, the RMS tracking error over
        the whole run and over the steady window, and its own closest approach."""
        M = self.error.shape[1]
        track = self.tracking()
        closest = self.closest_approach()
        gap = np.abs(self.xi - self.v) if self.xi is not None else np.full_like(self.v, np.nan)
        span = self.t_final if math.isfinite(self.t_final) and self.t_final > 0 else float("nan")
        out = []
        for i in range(M):
            # (the RK4 sum of the indicator can pass the run's length by round-off: capped at 1)
            share = min(1.0, float(self.at_limit_s[i]) / span) if self.actuated and self.at_limit_s else None
            g = gap[:, i]
            out.append({
                "wmr": i + 1,
                "starts_on_reference": bool(self.starts_on_reference[i]) if self.starts_on_reference else None,
                "voltage_limit_share": share,
                "guard_activations": int(self.guard_counts[i]) if self.guard_counts else None,
                "max_xi_speed_gap": float(np.nanmax(g)) if np.isfinite(g).any() else None,
                "rms_error_whole_run": track["whole_run"]["rms_error"][i],
                "rms_error_steady": track["steady"]["rms_error"][i],
                "max_error_whole_run": track["whole_run"]["max_error"][i],
                "closest_approach": closest[i][0] if math.isfinite(closest[i][0]) else None,
                "closest_to": closest[i][1] or None,
                "t_closest": closest[i][2],
            })
        return out

    def safety(self, threshold: float | None = None):
        """The robots' own closest approach (true positions, every step) and the pairs below
        ``threshold`` (:func:`workbench.diagnostics.full_rate_safety`)."""
        from workbench.diagnostics import full_rate_safety, safety_report

        if not len(self.t) or self.pose.shape[1] < 2:
            return None
        x = self.pose[..., :2]
        if self.step_min_distance is not None and np.isfinite(self.step_min_distance).any():
            return full_rate_safety(self.step_t, self.step_min_distance, self.step_min_pair, self.t, x, threshold)
        return safety_report(self.t, x, threshold)

    def errors(self, t_from: float | None = None) -> dict:
        """RMS and max tracking error of each WMR over t ≥ ``t_from`` (default t_start, the
        steady window: 5 s in the thesis runs; 0 for the whole run)."""
        wdw = self.t >= (self.t_start if t_from is None else t_from) - 1e-12
        e = self.error[wdw]
        return {"rms_error": [float(np.sqrt(np.mean(e[:, i] ** 2))) for i in range(e.shape[1])],
                "max_error": [float(np.max(e[:, i])) for i in range(e.shape[1])]}

    def macroscopic_errors(self, centre_des, T_des, J_des) -> dict:
        """The swarm objectives met by the robots (not by the high-level model): RMS relative
        errors of T and J and the RMS centre error over t ≥ t_start."""
        w = self.t >= self.t_start - 1e-12
        rms = lambda a: float(np.sqrt(np.mean(np.square(a)))) if a.size else float("nan")  # noqa: E731
        return {"T_rms_rel_error": rms(self.T[w] - T_des[w]) / rms(T_des[w]),
                "J_rms_rel_error": rms(self.J[w] - J_des[w]) / rms(J_des[w]),
                "centre_rms_error": rms(np.linalg.norm(self.centre[w] - centre_des[w], axis=1))}

    def __repr__(self) -> str:
        from workbench.results import format_number, text_summary

        K, M = self.error.shape if np.ndim(self.error) == 2 else (len(self.t), 0)
        err = self.errors() if K and M else {"rms_error": [], "max_error": []}
        rms = ", ".join(format_number(e, ".3g") for e in err["rms_error"][:8]) + (" ..." if M > 8 else "")
        return text_summary(f"WmrLayerResult: {M} {'actuated' if self.actuated else 'kinematic'} WMR(s), {K} rows",
                            [f"tracking RMS error (t ≥ {self.t_start:g} s): {rms or '-'} m; singularity resets "
                             f"{self.singularity_resets}", f"arrays: pose {np.shape(self.pose)}, U {np.shape(self.U)}"])

    def frame(self):
        """``wmr.csv`` in long format."""
        import pandas as pd

        K, M = self.error.shape
        data = {"t": np.repeat(self.t, M), "agent": np.tile(np.arange(1, M + 1), K),
                "x": self.pose[:, :, 0].ravel(), "y": self.pose[:, :, 1].ravel(), "theta": self.pose[:, :, 2].ravel(),
                "v": self.v.ravel(), "omega": self.omega.ravel(), "x_ref": self.ref[:, :, 0].ravel(),
                "y_ref": self.ref[:, :, 1].ravel(), "error": self.error.ravel()}
        if self.actuated:
            data.update(omega_R=self.wheels[:, :, 0].ravel(), omega_L=self.wheels[:, :, 1].ravel(),
                        U_R=self.U[:, :, 0].ravel(), U_L=self.U[:, :, 1].ravel())
        if self.xi is not None:  # the per-robot diagnostics, row by row (cumulative where they count)
            data.update(xi=self.xi.ravel(), v_feedback=self.v_fb.ravel(), guard_activations=self.guards.ravel())
            if self.actuated:
                data.update(time_at_voltage_limit=self.at_limit.ravel())
        return pd.DataFrame(data)


@dataclass(frozen=True)
class WmrSwarmResult:
    """One run of the two-layer system: the swarm's result (Chapter 3's files) and the WMRs'."""

    scenario: WmrSwarmScenario
    swarm: object  # SimulationResult
    wmr: WmrLayerResult
    u_ext_max: float
    gains: PDGains

    @property
    def completed(self) -> bool:
        return self.swarm.completed

    @property
    def status(self):
        return self.swarm.status

    @property
    def message(self) -> str:
        return self.swarm.message

    @property
    def wall_time_s(self) -> float:
        return self.swarm.wall_time_s

    def _headline(self) -> list:
        from workbench.results import format_number

        sc = self.scenario
        rows = [("scenario", sc.name), ("status", self.status.value),
                ("robots", f"{sc.M} WMR(s), {sc.wmr.plant.value} plant, low level {sc.lowlevel.controller.value}")]
        if self.completed and len(self.wmr.t):
            rms = self.wmr.errors()["rms_error"]
            rows.append((f"tracking RMS error (t ≥ {self.wmr.t_start:g} s)",
                         f"max {format_number(max(rms), '.3g')} m over {len(rms)} WMR(s)" if rms else "-"))
            ss = self.swarm.steady_state()
            rows.append(("swarm model T / J rms rel. error", f"{format_number(ss['T_rms_rel_error'], '.3g')} / "
                                                            f"{format_number(ss['J_rms_rel_error'], '.3g')}"))
        rows += [("max |u_ext|", format_number(self.u_ext_max)), ("singularity resets", self.wmr.singularity_resets),
                 ("wall time", f"{self.wall_time_s:.3g} s")]
        return rows

    def __repr__(self) -> str:
        from workbench.results import text_summary

        rows = self._headline()
        return text_summary(f"WmrSwarmResult {rows[0][1]!r}: {rows[1][1]} ({rows[2][1]})",
                            [f"{k}: {v}" for k, v in rows[3:]] + ["swarm: the swarm model's SimulationResult; wmr: the "
                                                                   "robots' (pose, U, errors); summary(), write()"])

    def _repr_html_(self) -> str:
        from workbench.results import html_table

        return html_table(self._headline(), caption="WmrSwarmResult")

    def robots_safety(self):
        """The robots' closest approach at :func:`robot_safety_threshold`."""
        return self.wmr.safety(robot_safety_threshold(self.scenario))

    def warnings(self) -> list:
        """The swarm model's warnings (:meth:`workbench.results.SimulationResult.warnings`: INCOMPLETE,
        BEST_EFFORT, the members' NEAR_COLLISION, its REGULATION_MISSED / TRACKING_MISSED), then the
        robots': NEAR_COLLISION under :func:`robot_safety_threshold`, their own T, J and centre
        against the same limits, TRACKING_MISSED for each robot whose RMS tracking error over the
        steady window exceeds :data:`workbench.diagnostics.TRACKING_LIMIT`, ACTUATOR_SATURATED when
        a robot spent more than :data:`SATURATION_SHARE_LIMIT` of the run at its voltage limit, and
        SINGULARITY_GUARD when the guard (178) fired."""
        from workbench.diagnostics import TRACKING_LIMIT, regulation_warnings
        from workbench.run_warnings import RunWarning, WarningCode

        out = self.swarm.warnings(self.scenario.swarm, who="the swarm model")
        rep = self.robots_safety()
        w = rep.warning("robots") if rep is not None else None
        if w is not None:
            out.append(w)
        if self.completed:
            sw = self.swarm
            out.extend(regulation_warnings(self.wmr.macroscopic_errors(sw.centre_des, sw.T_des, sw.J_des),
                                           "the robots"))
            rms = self.wmr.errors()["rms_error"]
            off = [(i + 1, e) for i, e in enumerate(rms) if not (np.isfinite(e) and e <= TRACKING_LIMIT)]
            if off:
                listed = ", ".join(f"WMR {i} {e:.3g}" for i, e in off)
                out.append(RunWarning(WarningCode.TRACKING_MISSED,
                                      f"robots off their members' paths in the steady window (RMS error {listed}; "
                                      f"limit {TRACKING_LIMIT:g} m)"))
        out.extend(self.robot_warnings())
        return out

    def robot_warnings(self) -> list:
        """ACTUATOR_SATURATED (a robot more than :data:`SATURATION_SHARE_LIMIT` of the run at its
        voltage limit, the share of each) and SINGULARITY_GUARD (the guard (178) fired: how often,
        per robot)."""
        from workbench.run_warnings import RunWarning, WarningCode

        w, out = self.wmr, []
        if w.actuated and w.at_limit_s and math.isfinite(w.t_final) and w.t_final > 0:
            shares = [min(1.0, a / w.t_final) for a in w.at_limit_s]
            over = [(i + 1, sh) for i, sh in enumerate(shares) if not sh <= SATURATION_SHARE_LIMIT]
            if over:
                listed = ", ".join(f"WMR {i} {100 * sh:.3g} %" for i, sh in over)
                out.append(RunWarning(WarningCode.ACTUATOR_SATURATED,
                                      f"robots at their voltage limit ±{w.voltage_limit:g} V for more than "
                                      f"{100 * SATURATION_SHARE_LIMIT:g} % of the run ({listed} of the time): the "
                                      f"servos cannot deliver the speeds the swarm asks (at most {w.v_max:.3g} m/s)"))
        fired = [(i + 1, c) for i, c in enumerate(w.guard_counts) if c != 0]
        if fired:
            total = sum(c for _, c in fired)
            listed = ", ".join(f"WMR {i} {c}" for i, c in fired)
            out.append(RunWarning(WarningCode.SINGULARITY_GUARD,
                                  f"the singularity guard (178) reset the compensator's ξ to ±{self.scenario.lowlevel.xi_min:g} "
                                  f"{total} time(s) ({listed}): the low-level law passed through ξ ≈ 0"))
        return out

    def summary(self, provenance: dict | None = None) -> dict:
        """``summary.json``: the swarm model's (Chapter 3's, with its scenario: safety at the members'
        threshold and the provenance), ``wmr`` (tracking errors, the robots' own T, J, centre, and
        ``safety``: the robots' own closest approach at every step), ``warnings`` (:meth:`warnings`)
        and the ``provenance`` given (:func:`workbench.provenance.source_provenance`)."""
        from workbench.run_warnings import warnings_document

        sc = self.scenario
        s = self.swarm.summary(sc.swarm)
        s["scenario_source"] = s.get("scenario_source") or sc.name
        s.update(provenance or {})
        wmr = self.wmr.errors() if self.completed else {"rms_error": None, "max_error": None}
        wmr["error_window"] = f"steady: t >= {self.wmr.t_start:g} s"
        if self.completed:
            sw = self.swarm
            wmr["robots"] = self.wmr.macroscopic_errors(sw.centre_des, sw.T_des, sw.J_des)
            wmr["tracking"] = self.wmr.tracking()
            wmr["diagnostics"] = self.wmr.diagnostics()
        rep = self.robots_safety()
        wmr["safety"] = None if rep is None else rep.to_dict()
        wmr.update(singularity_resets=self.wmr.singularity_resets, t_start=self.wmr.t_start,
                   plant=sc.wmr.plant.value, low_level=sc.lowlevel.controller.value,
                   T_swarm=sc.sync.T_swarm if sc.sync.enabled else None,
                   camera={"rate": sc.camera.rate, "noise": sc.camera.noise, "noise_heading": sc.camera.noise_heading,
                           "seed": sc.camera.seed, "predict": sc.camera.predict} if sc.camera.enabled else None,
                   gains={"kp": list(self.gains.kp), "kd": list(self.gains.kd),
                          "poles": [[float(np.real(p)), float(np.imag(p))] for p in self.gains.poles[0]],
                          "method": sc.lowlevel.design.method.value},
                   geometry={"R_R": sc.wmr.R_R, "R_L": sc.wmr.R_L, "L": sc.wmr.L},
                   servo=sc.wmr.servo_source if sc.wmr.plant is Plant.ACTUATED else None,
                   initial_speed=sc.wmr.initial_speed.value,
                   disturbance=[[e.text for e in sc.wmr.disturbance_of(i)] for i in range(sc.M)],
                   actuator=self._actuator() if sc.wmr.plant is Plant.ACTUATED else None)
        s["u_ext_max"] = self.u_ext_max
        s["wmr"] = wmr
        s["warnings"] = warnings_document(self.warnings())
        return s

    def _actuator(self) -> dict:
        """The actuated plant's limits and how close the run came to them."""
        w = self.wmr
        U = np.abs(np.asarray(w.U, float))
        return {"voltage_limit": w.voltage_limit if math.isfinite(w.voltage_limit) else None,  # null: none
                "U_max_used": float(np.nanmax(U)) if U.size else None,
                "anti_windup_v_max": w.v_max if math.isfinite(w.v_max) else None,
                "anti_windup": "xi held in [-v_max, v_max], v_max = min_w R_w (a1_w U_lim - a3_w) / a2_w ((157) at "
                               "steady state)" if math.isfinite(w.v_max) else None,
                "saturation_share_limit": SATURATION_SHARE_LIMIT}

    def write(self, folder, provenance: dict | None = None) -> None:
        from workbench.io import atomic_write_csv, atomic_write_json

        folder = Path(folder)
        self.swarm.write(folder)
        atomic_write_csv(folder / "wmr.csv", self.wmr.frame())
        atomic_write_json(folder / "summary.json", self.summary(provenance))


def robot_safety_threshold(sc: WmrSwarmScenario) -> float:
    """The distance between two robots' centres under which they count as a near collision: the
    axle length L (``wmr.axle_length``; 0.12 m in the thesis runs, ERRATA 9).  A robot's body is
    at least as wide as its axle, so two centres closer than L mean bodies at most L/2 in radius
    touching -- a lower estimate of a collision.  (The members' threshold is the swarm's
    ``[safety] threshold``, half the balance distance by default: 0.5 m in thesis-5.2/5.4.)"""
    return float(sc.wmr.L)


class WmrSwarmLoop:
    """Setup (once) of a scenario's two-layer loop; :meth:`run` is one ``run_window``."""

    def __init__(self, sc: WmrSwarmScenario, compile: Compile | None = None):
        from workbench.simulation.engine import Engine
        from workbench.simulation.jit_policy import for_run
        from workbench.systems.closed_loop import engine_options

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

    def result(self, traj, t_final: float) -> WmrSwarmResult:
        from workbench.results import SimulationResult

        sc, b = self.scenario, self.built
        sim = sc.swarm.simulation
        M, n = sc.M, 2
        N = n * M
        Z, U, T = traj.z, traj.u, traj.t
        K = len(Z)
        if len(U) < K:  # the end row: hold the last input (the allocation there is not a step)
            U = np.vstack([U, U[-1:] if len(U) else np.zeros((1, N))])
        p = self.engine.p
        zs = Z[:, : 2 * N]
        outs = b.swarm.outputs.map(K)(zs.T, T.reshape(1, -1), p)
        col = lambda i: np.asarray(outs[i]).T  # noqa: E731
        log = traj.log
        n_steps = int(round(t_final / sim.dt))
        ran = len(log.t)
        pad = lambda a, fill=np.nan: np.concatenate([a, np.full(n_steps - ran, fill)])  # noqa: E731
        E = sim.output_every
        residual = np.append(log.residual[::E], np.nan)[:K]
        step_t = sim.dt * np.arange(n_steps)
        pad_pair = lambda a: np.vstack([a, np.zeros((n_steps - ran, 2))])  # noqa: E731
        swarm = SimulationResult(
            scenario=sc.name, n=n, M=M, dt=sim.dt, t_final=t_final,
            steady_state_start=sim.steady_state_fraction * t_final,
            t=T, x=zs[:, :N].reshape(-1, M, n), v=zs[:, N:].reshape(-1, M, n), u=U.reshape(-1, M, n),
            centre=col(0), centre_des=col(1), T=col(2).ravel(), T_des=col(3).ravel(), J=col(4).ravel(),
            J_des=col(5).ravel(), rho=col(6).ravel(), residual=residual,
            step_t=sim.dt * np.arange(n_steps), step_residual=pad(log.residual), step_u_inf=pad(log.u_inf),
            step_active_bounds=pad(log.active, 0).astype(int), status=traj.status, message=traj.message,
            wall_time_s=traj.wall_time_s, best_effort_steps=log.best_effort_steps,
            step_iterations=pad(log.iterations, 0).astype(int),
            step_min_distance=pad(log.min_distance), step_min_pair=pad_pair(log.min_pair))
        wo = b.wmr_outputs.map(K)(Z.T, U.T, T.reshape(1, -1), p)
        shape = lambda a, r: np.asarray(a).reshape(r, K, M).transpose(1, 2, 0)  # noqa: E731
        pose, v, om, ref, err, wheels, Uv, xi, v_fb, at_lim, guards = (
            shape(a, r) for a, r in zip(wo, (3, 1, 1, 2, 1, 2, 2, 1, 1, 1, 1)))
        vel = v[..., 0][..., None] * np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], axis=-1)
        z_rob = np.concatenate([pose[..., :2].reshape(K, -1), vel.reshape(K, -1)], axis=1)
        mac = b.swarm.outputs.map(K)(z_rob.T, T.reshape(1, -1), p)
        lay = b.layout
        z_end = traj.z_end
        finite = bool(np.isfinite(z_end).all())
        counts = tuple(int(round(z_end[lay.counter(i)])) if finite else -1 for i in range(M))
        at_limit_s = tuple(float(z_end[lay.start(i) + lay.at_limit]) if finite else float("nan")
                           for i in range(M)) if lay.actuated else ()
        layer = WmrLayerResult(T, pose, v[..., 0], om[..., 0], ref, err[..., 0], wheels, Uv,
                               sum(counts) if finite else -1,
                               lay.actuated, swarm.steady_state_start, centre=np.asarray(mac[0]).T,
                               T=np.asarray(mac[2]).ravel(), J=np.asarray(mac[4]).ravel(), step_t=step_t,
                               step_min_distance=pad(log.robot_min_distance),
                               step_min_pair=pad_pair(log.robot_min_pair), xi=xi[..., 0], v_fb=v_fb[..., 0],
                               at_limit=at_lim[..., 0], guards=guards[..., 0], guard_counts=counts,
                               at_limit_s=at_limit_s, t_final=t_final if len(log.t) == n_steps else float(T[-1]),
                               v_max=b.v_max, voltage_limit=sc.wmr.voltage_limit,
                               starts_on_reference=starts_on_reference(sc, b.z0, lay))
        u_max = float(np.nanmax(log.u_inf)) if ran else float("nan")
        return WmrSwarmResult(sc, swarm, layer, u_max, b.gains)


@dataclass(frozen=True)
class TSwarmRow:
    """One T_swarm of the study of Section 5.3 (errors over t ≥ the steady-state start)."""

    T_swarm: float
    rms_error: tuple  # per WMR
    max_error: tuple
    T_rms_rel_error: float
    J_rms_rel_error: float
    centre_rms_error: float
    u_ext_max: float
    best_effort_steps: int
    singularity_resets: int
    status: str
    wall_time_s: float
    setup_s: float
    robots: dict = field(default_factory=dict)  # T, J and centre errors of the robots themselves

    def to_dict(self) -> dict:
        from dataclasses import asdict

        d = asdict(self)
        d["rms_error"], d["max_error"] = list(self.rms_error), list(self.max_error)
        return d

    @classmethod
    def measure(cls, sc: WmrSwarmScenario, T_swarm: float, compile: Compile | None = None) -> "TSwarmRow":
        """Set up and run ``sc`` with ``sync.T_swarm = T_swarm``: one job of :func:`t_swarm_study`
        (picklable by reference, run in a worker)."""
        import time

        started = time.perf_counter()
        loop = WmrSwarmLoop(sc.with_overrides({"sync.T_swarm": float(T_swarm)}), compile)
        setup = time.perf_counter() - started
        r = loop.run()
        s = r.summary()
        ss = s["steady_state"] or {}
        return cls(float(T_swarm), tuple(s["wmr"]["rms_error"] or ()), tuple(s["wmr"]["max_error"] or ()),
                   ss.get("T_rms_rel_error"), ss.get("J_rms_rel_error"), ss.get("centre_rms_error"),
                   r.u_ext_max, r.swarm.best_effort_steps, r.wmr.singularity_resets, s["status"],
                   r.wall_time_s, setup, s["wmr"].get("robots") or {})


def t_swarm_study(sc: WmrSwarmScenario, values, compile: Compile | None = None, progress=None, *,
                  workers: int | None = None, scheduler: str | None = None) -> list[TSwarmRow]:
    """Run ``sc`` once per re-synchronisation period T_swarm (Section 5.3; the thesis chose
    T_swarm = 1 by trial and error), each run a job on the sweep executor (``workers`` local
    processes, default all cores, or the Dask ``scheduler``: :func:`workbench.executors.sweep_executor`).
    Rows in the order of ``values``; ``progress(i, n)`` after each run."""
    from workbench.executors import Job, run_jobs, sweep_executor

    jobs = [Job(TSwarmRow.measure, (sc, float(T), compile), f"T_swarm={float(T)!r}") for T in values]
    with sweep_executor(workers, scheduler) as pool:
        return run_jobs(pool, jobs, progress)


def simulate(settings: WmrSwarmScenario, compile: Compile | None = None, progress=None) -> WmrSwarmResult:
    """The registry's entry point: set up and run a ``wmr-swarm`` scenario."""
    return WmrSwarmLoop(settings, compile).run(progress)


__all__ = ["load", "simulate", "build", "WmrSwarmLoop", "WmrSwarmScenario", "WmrSwarmResult", "Plant",
           "t_swarm_study", "TSwarmRow", "robot_safety_threshold"]
