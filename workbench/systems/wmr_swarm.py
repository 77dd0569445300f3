"""The two-layer WMR swarm of Chapter 5 as ONE engine :class:`~workbench.simulation.engine.System`.

High level: the energetic swarm of Chapter 3 (:mod:`workbench.systems.energetic`), its
sliding-mode virtual controller and the allocation (146) of Tables 13/15, solved by the engine.
Low level: one WMR per swarm member -- the unicycle (165) or the actuated WMR (156) -- driven by
dynamic feedback linearisation (168)-(178) or by the point-ahead law (74)-(76)
(:mod:`workbench.control.lowlevel`), tracking ``x_d = x_i``, ``ẋ_d = v_i`` and ``ẍ_d = v̇_i`` of its
member, with ``v̇_i`` from (88) evaluated inside the dynamics from the held u^ext.

State ``z = [swarm x, v (2nM) | WMR 1 | … | WMR M | resets]`` with each WMR block
``[x, y, θ, ξ (, ω_R, ω_L) (, x̂, ŷ, θ̂, s_x, s_y, s_θ)]``: pose, the compensator state ξ = v of
(168), the wheel speeds of the actuated plant, and with a camera the held measurement and the
states of its noise generators.  ``resets`` counts the steps at which the guard (178) acted.

The engine's ``reset`` Function is applied at the start of every step (``sync_every = 1``) and
does, in order:

1. the guard (178) on every ξ (a state reset, as the thesis words it; the same saturation is
   used for the division in (173) inside the dynamics, so that no RK4 stage divides by ~0);
2. with a camera, at each frame (every ``1/rate`` s): ``[x̂, ŷ, θ̂] := [x, y, θ] + noise``, the
   noise Gaussian by Box-Muller from MINSTD generators (``s ← 16807 s mod (2³¹−1)``, exact in
   double precision) held in the state -- seeded, reproducible, and inside the compiled step;
3. every T_swarm (not at t = 0: Section 5.3's step 1 lets the swarm run first): each member's
   position := its WMR's (fed-back) position and its velocity := ``v (cos θ, sin θ)``.

Between frames the controller sees the held measurement (a zero-order hold of the camera), or,
with ``camera.predict = true``, the last frame dead-reckoned with the commanded (v, ω) (the
unicycle (165) integrated from the frame on).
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
from workbench.config.scenario import DEFAULT_KIND, Scenario, from_dict
from workbench.config.settings import Compile
from workbench.control.gains import GainDesign, GainMethod, PDGains, design_gains
from workbench.control.lowlevel import XI_MIN, LowLevel, dfl_compensator, pd_law, point_ahead_law, \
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


# ----------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class WmrSettings:
    """The WMRs: plant, geometry (ERRATA 9: always explicit), initial poses, disturbance, servos.

    ``initial_pose`` lists the poses of the first WMRs (WMR 1: (176)); the others start at
    their member's position, heading along its initial velocity.  ``servo`` holds (157)'s
    a1, a2, a3 per wheel (Table 9 unless ``servo_source`` names a file of ``identify --json``).
    """

    plant: Plant
    R_R: float
    R_L: float
    L: float
    initial_pose: tuple
    disturbance: tuple  # two TimeExpressions
    servo: tuple  # values in the order of wmr_model.PARAMETERS
    voltage_limit: float
    speed_gain: float
    sign_epsilon: float
    servo_source: str = "Table 9"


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
                          "sign_epsilon"}, "wmr")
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
    if not isinstance(dist, list) or len(dist) != 2:
        raise InputError("wmr.disturbance", "expected two expressions of t (x and y)")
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
    return WmrSettings(
        plant=plant, R_R=R_R, R_L=R_L, L=L, initial_pose=poses, disturbance=dist,
        servo=tuple(servo[k] for k in wmr_model.PARAMETERS),
        voltage_limit=V.number(r.get("voltage_limit", 2.5), "wmr.voltage_limit", **pos, allow_inf=True),
        speed_gain=V.number(r.get("speed_gain", 20.0), "wmr.speed_gain", minimum=0),
        sign_epsilon=V.number(r.get("sign_epsilon", 0.01), "wmr.sign_epsilon", **pos),
        servo_source=source,
    )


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
    swarm_raw = {k: v for k, v in raw.items() if k not in SECTIONS and k != "kind"}
    swarm_raw["kind"] = DEFAULT_KIND
    swarm = from_dict(swarm_raw, name=name)
    if swarm.dimension != 2:
        raise InputError("dimension", "WMRs move in the plane: dimension must be 2")
    for section in ("wmr", "lowlevel"):
        if section not in raw:
            raise InputError(section, "missing section")
    wmr = _wmr(V.table(raw["wmr"], "wmr"), swarm.M)
    low = _lowlevel(V.table(raw["lowlevel"], "lowlevel"))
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
    """Where each WMR's states sit in z."""

    n_swarm: int
    M: int
    actuated: bool
    camera: bool

    @property
    def block(self) -> int:
        return 4 + (2 if self.actuated else 0) + (6 if self.camera else 0)

    @property
    def nz(self) -> int:
        return self.n_swarm + self.M * self.block + 1

    def start(self, i: int) -> int:
        return self.n_swarm + i * self.block

    @property
    def wheels(self) -> int:
        return 4  # offset of (ω_R, ω_L) in a block

    @property
    def measured(self) -> int:
        return 4 + (2 if self.actuated else 0)  # offset of (x̂, ŷ, θ̂); the generators follow

    @property
    def counter(self) -> int:
        return self.nz - 1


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
        ``(z, u, t) -> (pose[3×M], v[1×M], ω[1×M], ref[2×M], error[1×M], wheels[2×M], U[2×M])``.
    gains : PDGains
    z0 : ndarray
    """

    system: object
    swarm: EnergeticSwarm
    layout: Layout
    wmr_outputs: ca.Function
    gains: PDGains
    z0: np.ndarray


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
    p = ca.SX.sym("p", ssys.parameters.size)
    z, u, t = ca.SX.sym("z", lay.nz), ca.SX.sym("u", n * M), ca.SX.sym("t")
    zs = z[:ns]
    swarm_dot = ssys.dynamics(zs, u, t, p)
    acc = ca.reshape(swarm_dot[n * M :], n, M)
    x_of, v_of = ca.reshape(zs[: n * M], n, M), ca.reshape(zs[n * M :], n, M)
    d = ca.vertcat(*[e.symbolic(t) for e in w.disturbance])
    dfl, io, tip = dfl_compensator(), point_ahead_law(), tip_function()
    servo = ca.DM(list(w.servo))
    geom = ca.DM([w.R_R, w.R_L, w.L])
    ode = wmr_model.wmr_ode(smooth=True)

    def fed_back(b):
        """The pose the controller sees: the held camera measurement, or the true pose."""
        return b[lay.measured : lay.measured + 3] if lay.camera else b[0:3]

    def control(b, i, with_acc=True):
        """(v, ω, error, extra) of WMR i from its block b; ẍ_d needs u (dynamics, outputs)."""
        q = fed_back(b)
        ref, ref_dot = x_of[:, i], v_of[:, i]
        if low.controller is LowLevel.DFL:
            xi = singularity_guard(b[3], low.xi_min)
            eta_dot = xi * ca.vertcat(ca.cos(q[2]), ca.sin(q[2]))
            ref_ddot = acc[:, i] if with_acc else ca.SX.zeros(2)
            u_ll = pd_law(q[0:2], eta_dot, ref, ref_dot, ref_ddot, gains.kp, gains.kd) + d  # ERRATA 10
            xi_dot, v, om = dfl(q, xi, u_ll)
            err = ca.norm_2(ref - b[0:2])  # the true position, not the fed-back one
        else:
            e = ref - tip(q, low.point_ahead)
            v, om = io(q, low.point_ahead, ref_dot + d, e, ca.DM([low.io_gain] * 2))
            xi_dot = 0
            err = ca.norm_2(ref - tip(b[0:3], low.point_ahead))
        return v, om, xi_dot, err

    def voltages(b, v, om):
        wR_ref, wL_ref = wmr_model.wheel_speeds(v, om, w.R_R, w.R_L, w.L)  # (174)
        s = servo
        eps = w.sign_epsilon
        out = []
        for ref_w, actual, (a1, a2, a3) in ((wR_ref, b[lay.wheels], (s[0], s[1], s[2])),
                                            (wL_ref, b[lay.wheels + 1], (s[3], s[4], s[5]))):
            U = (a2 * ref_w + a3 * sign(ref_w, eps) + w.speed_gain * (ref_w - actual)) / a1
            lim = w.voltage_limit
            out.append(ca.fmin(ca.fmax(U, -lim), lim) if math.isfinite(lim) else U)
        return ca.vertcat(wR_ref, wL_ref), ca.vertcat(*out)

    def true_speed(b, v_cmd):
        if lay.actuated:
            return wmr_model.body_velocity(b[lay.wheels], b[lay.wheels + 1], w.R_R, w.R_L, w.L)[0]
        return v_cmd

    # --- dynamics
    parts = [swarm_dot]
    out_cols = {k: [] for k in ("pose", "v", "omega", "ref", "error", "wheels", "U")}
    for i in range(M):
        b = z[lay.start(i) : lay.start(i) + lay.block]
        v, om, xi_dot, err = control(b, i)
        if lay.actuated:
            wheel_ref, U = voltages(b, v, om)
            xdot = ode(ca.vertcat(b[0:3], b[lay.wheels : lay.wheels + 2]), U, servo, geom, w.sign_epsilon)
            blk = [xdot[0:3], xi_dot, xdot[3:5]]
            v_true, om_true = wmr_model.body_velocity(b[lay.wheels], b[lay.wheels + 1], w.R_R, w.R_L, w.L)
        else:
            blk = [wmr_model.unicycle(b[2], v, om), xi_dot]
            wheel_ref, U = ca.vertcat(*wmr_model.wheel_speeds(v, om, w.R_R, w.R_L, w.L)), ca.SX.zeros(2)
            v_true, om_true = v, om
        if lay.camera:  # held (ZOH) or dead-reckoned between frames
            q = fed_back(b)
            pred = wmr_model.unicycle(q[2], v, om) if sc.camera.predict else ca.SX.zeros(3)
            blk += [pred, ca.SX.zeros(3)]
        parts.append(ca.vertcat(*blk))
        out_cols["pose"].append(b[0:3])
        out_cols["v"].append(v_true)
        out_cols["omega"].append(om_true)
        out_cols["ref"].append(x_of[:, i])
        out_cols["error"].append(err)
        out_cols["wheels"].append(b[lay.wheels : lay.wheels + 2] if lay.actuated else wheel_ref)
        out_cols["U"].append(U)
    parts.append(ca.SX.zeros(1))
    zdot = ca.vertcat(*parts)
    dynamics = ca.Function("wmr_swarm_dynamics", [z, u, t, p], [ca.cse(zdot)], ["z", "u", "t", "p"], ["zdot"])
    names = list(out_cols)
    wmr_outputs = ca.Function("wmr_outputs", [z, u, t, p], [ca.horzcat(*out_cols[k]) for k in names],
                              ["z", "u", "t", "p"], names)

    # --- reset: guard (178), camera frame, re-synchronisation (Section 5.3)
    k = ca.floor(t / dt + 0.5)  # the step index
    znew = [z[i] for i in range(lay.nz)]
    count = z[lay.counter]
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
        xi = z[s0 + 3]
        if low.controller is LowLevel.DFL:
            hit = ca.fabs(xi) < low.xi_min
            znew[s0 + 3] = singularity_guard(xi, low.xi_min)
            count = count + hit
        if lay.camera:
            m0 = s0 + lay.measured
            for c in range(3):
                s = z[m0 + 3 + c]
                s1 = _lcg(s)
                s2 = _lcg(s1)
                znew[m0 + c] = ca.if_else(frame, z[s0 + c] + sigma[c] * _normal(s1, s2), z[m0 + c])
                znew[m0 + 3 + c] = ca.if_else(frame, s2, s)
    znew[lay.counter] = count
    if sync is not None:
        zmid = ca.vertcat(*znew)
        for i in range(M):
            s0 = lay.start(i)
            b = zmid[s0 : s0 + lay.block]
            q = fed_back(b)
            v_cmd = control(b, i, with_acc=False)[0] if low.controller is LowLevel.IO else \
                singularity_guard(b[3], low.xi_min)
            speed = true_speed(b, v_cmd)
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
    return WmrSwarmSystem(system, sw, lay, wmr_outputs, gains, initial_state(sc, sw.z0, lay))


def _separation(lay: Layout, n_p: int):
    """The step log's closest approaches: of the swarm's members (the first 2nM states are x, v)
    and of the robots themselves (their true positions, not the camera's)."""
    from workbench.simulation.separation import closest_pair_sx, separation_function

    n, M = 2, lay.M
    members = lambda zz, pp: closest_pair_sx(ca.reshape(zz[: n * M], n, M))  # noqa: E731
    robots = lambda zz, pp: closest_pair_sx(ca.horzcat(*[zz[lay.start(i) : lay.start(i) + 2] for i in range(M)]))  # noqa: E731
    return separation_function(ca.SX, lay.nz, n_p, [members, robots])


def initial_state(sc: WmrSwarmScenario, swarm_z0: np.ndarray, lay: Layout) -> np.ndarray:
    """z(0): Table 11's swarm; WMR i at ``wmr.initial_pose[i]`` (WMR 1: (176)) or at its member's
    x0 heading along v0; ξ0 = ‖v0_i‖ (the member's initial speed); wheel speeds from (174) with
    ω = 0; the camera measurement = the true pose, generators seeded from ``camera.seed``."""
    ag = sc.swarm.agents
    w = sc.wmr
    z0 = np.zeros(lay.nz)
    z0[: lay.n_swarm] = swarm_z0
    rng = np.random.default_rng(sc.camera.seed)
    for i in range(sc.M):
        v0 = np.asarray(ag.v0[i], float)
        speed = float(np.linalg.norm(v0))
        if i < len(w.initial_pose):
            pose = np.asarray(w.initial_pose[i], float)
        else:
            pose = np.array([ag.x0[i][0], ag.x0[i][1], math.atan2(v0[1], v0[0]) if speed > 0 else 0.0])
        s0 = lay.start(i)
        z0[s0 : s0 + 3] = pose
        z0[s0 + 3] = speed
        if lay.actuated:
            z0[s0 + lay.wheels : s0 + lay.wheels + 2] = wmr_model.wheel_speeds(speed, 0.0, w.R_R, w.R_L, w.L)
        if lay.camera:
            m0 = s0 + lay.measured
            z0[m0 : m0 + 3] = pose
            z0[m0 + 3 : m0 + 6] = rng.integers(1, int(_LCG_M), size=3)
    return z0


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class WmrLayerResult:
    """The WMR layer of a run (rows as the swarm's).

    pose (K, M, 3), v, omega, error (K, M), ref (K, M, 2), wheels (K, M, 2) (reference wheel
    speeds (174) for the kinematic plant, the servo states for the actuated one), U (K, M, 2)."""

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

    def errors(self) -> dict:
        """RMS and max tracking error of each WMR over t ≥ t_start (5 s in the thesis runs)."""
        wdw = self.t >= self.t_start - 1e-12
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

    def robots_safety(self):
        """The robots' closest approach at :func:`robot_safety_threshold`."""
        return self.wmr.safety(robot_safety_threshold(self.scenario))

    def warnings(self) -> list:
        """The swarm model's warnings (:meth:`workbench.results.SimulationResult.warnings`: INCOMPLETE,
        BEST_EFFORT, the members' NEAR_COLLISION, its REGULATION_MISSED / TRACKING_MISSED), then the
        robots': NEAR_COLLISION under :func:`robot_safety_threshold`, their own T, J and centre
        against the same limits, and TRACKING_MISSED for each robot whose RMS tracking error over the
        steady window exceeds :data:`workbench.diagnostics.TRACKING_LIMIT`."""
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
        if self.completed:
            sw = self.swarm
            wmr["robots"] = self.wmr.macroscopic_errors(sw.centre_des, sw.T_des, sw.J_des)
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
                   servo=sc.wmr.servo_source if sc.wmr.plant is Plant.ACTUATED else None)
        s["u_ext_max"] = self.u_ext_max
        s["wmr"] = wmr
        s["warnings"] = warnings_document(self.warnings())
        return s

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
        from workbench.simulation.closed_loop import engine_options
        from workbench.simulation.engine import Engine

        self.scenario = sc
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
        pose, v, om, ref, err, wheels, Uv = (shape(a, r) for a, r in zip(wo, (3, 1, 1, 2, 1, 2, 2)))
        vel = v[..., 0][..., None] * np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], axis=-1)
        z_rob = np.concatenate([pose[..., :2].reshape(K, -1), vel.reshape(K, -1)], axis=1)
        mac = b.swarm.outputs.map(K)(z_rob.T, T.reshape(1, -1), p)
        layer = WmrLayerResult(T, pose, v[..., 0], om[..., 0], ref, err[..., 0], wheels, Uv,
                               int(round(traj.z_end[b.layout.counter])) if np.isfinite(traj.z_end).all() else -1,
                               b.layout.actuated, swarm.steady_state_start, centre=np.asarray(mac[0]).T,
                               T=np.asarray(mac[2]).ravel(), J=np.asarray(mac[4]).ravel(), step_t=step_t,
                               step_min_distance=pad(log.robot_min_distance),
                               step_min_pair=pad_pair(log.robot_min_pair))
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


def t_swarm_study(sc: WmrSwarmScenario, values, compile: Compile | None = None, progress=None) -> list[TSwarmRow]:
    """Run ``sc`` once per re-synchronisation period T_swarm (Section 5.3; the thesis chose
    T_swarm = 1 by trial and error).  ``progress(i, n)`` after each run."""
    import time

    rows = []
    values = list(values)
    for j, T in enumerate(values):
        started = time.perf_counter()
        one = sc.with_overrides({"sync.T_swarm": float(T)})
        loop = WmrSwarmLoop(one, compile)
        setup = time.perf_counter() - started
        r = loop.run()
        s = r.summary()
        ss = s["steady_state"] or {}
        rows.append(TSwarmRow(float(T), tuple(s["wmr"]["rms_error"] or ()), tuple(s["wmr"]["max_error"] or ()),
                              ss.get("T_rms_rel_error"), ss.get("J_rms_rel_error"), ss.get("centre_rms_error"),
                              r.u_ext_max, r.swarm.best_effort_steps, r.wmr.singularity_resets, s["status"],
                              r.wall_time_s, setup, s["wmr"].get("robots") or {}))
        if progress is not None:
            progress(j + 1, len(values))
    return rows


def simulate(settings: WmrSwarmScenario, compile: Compile | None = None, progress=None) -> WmrSwarmResult:
    """The registry's entry point: set up and run a ``wmr-swarm`` scenario."""
    return WmrSwarmLoop(settings, compile).run(progress)


__all__ = ["load", "simulate", "build", "WmrSwarmLoop", "WmrSwarmScenario", "WmrSwarmResult", "Plant",
           "t_swarm_study", "TSwarmRow", "robot_safety_threshold"]
