"""The settings of a ``kind = "wmr-swarm"`` scenario (Chapter 5) and their parsing (:func:`load`).

A WMR-swarm scenario is an energetic-swarm scenario (Chapter 3, :mod:`workbench.config.scenario`)
with four more sections: ``[wmr]`` (:class:`WmrSettings`), ``[lowlevel]`` (:class:`LowLevelSettings`),
``[sync]`` (:class:`SyncSettings`) and ``[camera]`` (:class:`CameraSettings`).  Errors name the key.
A default declared on a settings class is the parser's default too (read from the class).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from workbench.config import validate as V
from workbench.config.expressions import TimeExpression
from workbench.config.scenario import DEFAULT_KIND, Scenario, from_dict, table_without
from workbench.control.gains import GainDesign, GainMethod, design_gains
from workbench.control.lowlevel import XI_MIN, LowLevel, reachable_speed
from workbench.errors import InputError
from workbench.models import wmr as wmr_model

#: this module's sections of a scenario file (the rest is an energetic-swarm scenario)
SECTIONS = ("wmr", "lowlevel", "sync", "camera")
#: Table 9 (right, left) in the order of :data:`workbench.models.wmr.PARAMETERS`
TABLE_9 = {"a1_R": 23.15147, "a2_R": 0.72736, "a3_R": -0.1642, "a1_L": 30.4327, "a2_L": 0.9131, "a3_L": -0.79022}


class Plant(str, Enum):
    KINEMATIC = "kinematic"  # the unicycle (165)
    ACTUATED = "actuated"  # (156): wheel speeds from (174) through the servos (157)


class InitialSpeed(str, Enum):
    """``wmr.initial_speed``: how fast each robot (and its compensator's ξ) starts."""

    REACHABLE = "reachable"  # its member's ‖v0‖, for the actuated plant capped at v_max (reachable_speed)
    REST = "rest"  # wheels at rest; ξ0 = +ξ_min, the guard's value (173 cannot start at ξ = 0)


#: a WMR's pose ``(x, y, θ)``
Pose = tuple[float, float, float]
#: a disturbance ``(d_x, d_y)``: two expressions of t
Disturbance = tuple[TimeExpression, TimeExpression]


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
    initial_pose: tuple[Pose, ...]
    disturbance: Disturbance  # every WMR's (or WMR 1's when per_robot is given)
    servo: tuple[float, ...]  # values in the order of wmr_model.PARAMETERS
    voltage_limit: float
    speed_gain: float
    sign_epsilon: float
    servo_source: str = "Table 9"
    initial_speed: InitialSpeed = InitialSpeed.REACHABLE
    anti_windup: bool = True
    #: one pair of TimeExpressions per WMR (``wmr.disturbance`` as a list of M pairs); () = common
    disturbance_per_robot: tuple[Disturbance, ...] = ()

    def disturbance_of(self, i: int) -> Disturbance:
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
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def M(self) -> int:
        return self.swarm.M

    def with_overrides(self, overrides: dict[str, Any]) -> WmrSwarmScenario:
        from workbench.config.scenario import apply_overrides

        return load(apply_overrides(self.raw, overrides), self.name)


def read_servo_file(path: str) -> dict[str, float]:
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


def _wmr(r: dict[str, Any], M: int) -> WmrSettings:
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
    source = WmrSettings.servo_source
    servo_params = V.string(r.get("servo_params", ""), "wmr.servo_params")
    if servo_params and plant is Plant.KINEMATIC:
        raise InputError("wmr.servo_params", "the kinematic plant (165) has no servos, so servo parameters would be "
                                             "ignored: use wmr.plant = \"actuated\" (--plant actuated), or drop them")
    if servo_params:
        servo = read_servo_file(servo_params)
        source = servo_params
    else:
        s = V.table(r.get("servo", TABLE_9), "wmr.servo")
        V.no_unknown_keys(s, set(wmr_model.PARAMETERS), "wmr.servo")
        servo = {k: V.number(s.get(k, TABLE_9[k]), f"wmr.servo.{k}") for k in wmr_model.PARAMETERS}
        for k in ("a1_R", "a1_L"):
            if servo[k] == 0:
                raise InputError(f"wmr.servo.{k}", "a1 = 0 leaves the wheel uncontrollable")
    anti = r.get("anti_windup", WmrSettings.anti_windup)
    if not isinstance(anti, bool):
        raise InputError("wmr.anti_windup", f"must be true or false, got {anti!r}")
    settings = WmrSettings(
        plant=plant, R_R=R_R, R_L=R_L, L=L, initial_pose=poses, disturbance=dist,
        servo=tuple(servo[k] for k in wmr_model.PARAMETERS),
        voltage_limit=V.number(r.get("voltage_limit", 2.5), "wmr.voltage_limit", **pos, allow_inf=True),
        speed_gain=V.number(r.get("speed_gain", 20.0), "wmr.speed_gain", minimum=0),
        sign_epsilon=V.number(r.get("sign_epsilon", 0.01), "wmr.sign_epsilon", **pos),
        servo_source=source,
        initial_speed=V.choice(r.get("initial_speed", WmrSettings.initial_speed.value), "wmr.initial_speed",
                               InitialSpeed),
        anti_windup=anti, disturbance_per_robot=per_robot,
    )
    return settings


def _lowlevel(r: dict[str, Any]) -> LowLevelSettings:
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
    d = LowLevelSettings
    return LowLevelSettings(V.choice(r.get("controller", "dfl"), "lowlevel.controller", LowLevel), design,
                            V.number(r.get("xi_min", d.xi_min), "lowlevel.xi_min", **pos),
                            V.number(r.get("point_ahead", d.point_ahead), "lowlevel.point_ahead", **pos),
                            V.number(r.get("io_gain", d.io_gain), "lowlevel.io_gain", **pos))


def multiple_of(value: float, dt: float, key: str) -> int:
    """``value / dt`` as a whole number of steps (>= 1), or an InputError naming ``key``."""
    n = round(value / dt)
    if n < 1 or abs(n * dt - value) > 1e-9 * max(1.0, value):
        raise InputError(key, f"{value:g} s is not a multiple of dt = {dt:g} s")
    return int(n)


def load(raw: dict[str, Any], name: str) -> WmrSwarmScenario:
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
    T_swarm = V.number(s.get("T_swarm", SyncSettings.T_swarm), "sync.T_swarm", minimum=0, strict=True,
                       allow_inf=True)
    if math.isfinite(T_swarm):
        multiple_of(T_swarm, swarm.simulation.dt, "sync.T_swarm")
    return WmrSwarmScenario(name, swarm, wmr, low, SyncSettings(T_swarm),
                            _camera(V.table(raw.get("camera", {}), "camera"), swarm.simulation.dt), raw=raw)


def _camera(c: dict[str, Any], dt: float) -> CameraSettings:
    d = CameraSettings  # the defaults, declared once: on the class
    V.no_unknown_keys(c, {"rate", "noise", "noise_heading", "seed", "predict"}, "camera")
    predict = c.get("predict", d.predict)
    if not isinstance(predict, bool):
        raise InputError("camera.predict", f"must be true or false, got {predict!r}")
    rate = V.number(c.get("rate", d.rate), "camera.rate", minimum=0)
    if rate > 0:
        multiple_of(1.0 / rate, dt, "camera.rate (its period)")
    seed = c.get("seed", d.seed)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("camera.seed", f"must be a whole number >= 0, got {seed!r}")
    return CameraSettings(rate, V.number(c.get("noise", d.noise), "camera.noise", minimum=0),
                          V.number(c.get("noise_heading", d.noise_heading), "camera.noise_heading", minimum=0),
                          seed, predict)


