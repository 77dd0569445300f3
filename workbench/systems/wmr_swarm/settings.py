"""The settings of a ``kind = "wmr-swarm"`` scenario (Chapter 5) and their parsing (:func:`load`).

A WMR-swarm scenario is an energetic-swarm scenario (Chapter 3, :mod:`workbench.config.scenario`)
with four more sections: ``[wmr]`` (:class:`WmrSettings`), ``[lowlevel]`` (:class:`LowLevelSettings`),
``[sync]`` (:class:`SyncSettings`) and ``[camera]`` (:class:`CameraSettings`).  Errors name the key.
Each setting is declared once, on its settings class or as a :class:`~workbench.config.schema.Setting`
(:mod:`workbench.config.schema`): the tables :data:`WMR`, :data:`LOWLEVEL`, :data:`SYNC`,
:data:`CAMERA` and the file's :data:`SCHEMA` give the allowed keys, the defaults the loader reads
(``workbench scenarios show``) and the keys ``--set`` may add.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from workbench.config import validate as V
from workbench.config.expressions import TimeExpression
from workbench.config.scenario import DEFAULT_KIND, ENERGETIC, Scenario, apply_overrides, from_dict, table_without
from workbench.config.schema import REQUIRED, Setting, Table, choice, flag, number, setting
from workbench.config.sections import POSITIVE, SEED
from workbench.control.gains import GainDesign, GainMethod, design_gains
from workbench.control.lowlevel import XI_MIN, LowLevel, reachable_speed
from workbench.errors import InputError
from workbench.models import wmr as wmr_model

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


def _poses(poses, key, got):
    M = got["M"]
    if not isinstance(poses, list) or len(poses) > M:
        raise InputError(key, f"expected a list of at most {M} poses [x, y, theta]")
    return V.matrix(poses, key, len(poses), 3) if poses else ()


def _disturbance(dist, key, got) -> tuple[Disturbance, tuple[Disturbance, ...]]:
    """(the common disturbance -- WMR 1's when one pair per WMR is given --, the pairs per WMR or ())."""
    M = got["M"]
    if isinstance(dist, list) and dist and all(isinstance(e, list) for e in dist):  # one pair per WMR
        if len(dist) != M or any(len(e) != 2 for e in dist):
            raise InputError(key, f"expected two expressions of t (x and y), or {M} such pairs "
                                  f"(one per WMR), got {len(dist)} entries")
        per_robot = tuple(tuple(TimeExpression.of(e, f"{key}[{i + 1}][{j + 1}]") for j, e in enumerate(pair))
                          for i, pair in enumerate(dist))
        return per_robot[0], per_robot
    if not isinstance(dist, list) or len(dist) != 2:
        raise InputError(key, "expected two expressions of t (x and y), or one such pair per WMR")
    return tuple(TimeExpression.of(e, f"{key}[{j + 1}]") for j, e in enumerate(dist)), ()


def _servo_params(path, key, got):
    path = V.string(path, key)
    if path and got["plant"] is Plant.KINEMATIC:
        raise InputError(key, "the kinematic plant (165) has no servos, so servo parameters would be "
                              "ignored: use wmr.plant = \"actuated\" (--plant actuated), or drop them")
    return path


def _gain_a1(value, key, got):
    a1 = V.number(value, key)
    if a1 == 0:
        raise InputError(key, "a1 = 0 leaves the wheel uncontrollable")
    return a1


_POSITIVE = number(**POSITIVE)
#: ``[wmr.servo]``: (157)'s a1, a2, a3 per wheel, each defaulting to Table 9's
SERVO = Table("wmr.servo", tuple(Setting(k, v, check=_gain_a1 if k.startswith("a1") else number(), doc="(157)")
                                 for k, v in TABLE_9.items()), optional=True)
#: ``wmr.wheel_radius``: both wheels' radius (instead of the two below)
WHEEL_RADIUS = Setting("wheel_radius", None, check=_POSITIVE, unit="m", doc="both wheels (ERRATA 9)")
#: ``wmr.servo_params``: a file of ``workbench identify --json`` replacing [wmr.servo]
SERVO_PARAMS = Setting("servo_params", "", check=_servo_params, doc="identify --json of a WMR (actuated only)")
#: the message of a missing geometry key
_NO_GEOMETRY = "missing (the thesis gives no geometry: ERRATA 9)"


@dataclass(frozen=True)
class WmrSettings:
    """The WMRs: plant, geometry (ERRATA 9: always explicit), initial poses, disturbance, servos.

    ``initial_pose`` lists the poses of the first WMRs (WMR 1: (176)); the others start at
    their member's position, heading along its initial velocity, at the speed ``initial_speed``
    says.  ``servo`` holds (157)'s a1, a2, a3 per wheel (Table 9 unless ``servo_source`` names a
    file of ``identify --json``).  ``anti_windup``: hold the compensator's ξ within ±v_max
    (:func:`workbench.control.lowlevel.reachable_speed`) for the actuated plant.  The fields
    declare their settings in the order the loader reads them (:data:`WMR`).
    """

    plant: Plant = setting(Plant.KINEMATIC, check=choice(Plant), doc="(165) or (156)")
    R_R: float = setting(REQUIRED, check=_POSITIVE, key="wheel_radius_right", unit="m", doc="ERRATA 9", bare=True)
    R_L: float = setting(REQUIRED, check=_POSITIVE, key="wheel_radius_left", unit="m", doc="ERRATA 9", bare=True)
    L: float = setting(REQUIRED, check=_POSITIVE, key="axle_length", unit="m", doc="ERRATA 9", bare=True)
    initial_pose: tuple[Pose, ...] = setting([], check=_poses, unit="m, m, rad", doc="WMR 1's: (176)", bare=True)
    #: every WMR's (or WMR 1's when per_robot is given)
    disturbance: Disturbance = setting(["0", "0"], check=_disturbance, doc="d of eta'' = u + d (ERRATA 10)",
                                       bare=True)
    servo: tuple[float, ...] = field(kw_only=True)  # values in the order of wmr_model.PARAMETERS
    anti_windup: bool = setting(True, check=flag(), doc="xi held within +-v_max")
    voltage_limit: float = setting(2.5, check=number(**POSITIVE, allow_inf=True), unit="V")
    speed_gain: float = setting(20.0, check=number(minimum=0), unit="1/s", doc="the wheel-speed loop")
    sign_epsilon: float = setting(0.01, check=_POSITIVE, unit="rad/s", doc="sgn(w) -> tanh(w/eps) in (157)")
    initial_speed: InitialSpeed = setting(InitialSpeed.REACHABLE, check=choice(InitialSpeed))
    servo_source: str = "Table 9"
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


WMR = Table.of("wmr", WmrSettings, tables=(SERVO,)).with_settings(WHEEL_RADIUS, after="plant") \
    .with_settings(SERVO_PARAMS, after="disturbance")


def _poles(value, key, got):
    poles = V.vector(value, key, 2)
    if any(p >= 0 for p in poles):
        raise InputError(key, f"must be negative (stable), got {list(poles)}")
    return poles


#: how the gains (172) are obtained: ``lowlevel.gains`` and its numbers, defaults those of GainDesign
GAIN_DESIGN = (Setting("gains", GainDesign.method, check=choice(GainMethod), doc="direct (177), place or lqr"),
               Setting("poles", list(GainDesign.poles), check=_poles, doc="place: one axis's closed-loop poles"),
               Setting("kp", GainDesign.kp, check=_POSITIVE, doc="direct: (177)"),
               Setting("kd", GainDesign.kd, check=_POSITIVE, doc="direct: (177)"),
               Setting("Q", list(GainDesign.Q), check=lambda v, key, got: V.vector(v, key, 2, minimum=0),
                       doc="lqr: the diagonal state weight"),
               Setting("R", GainDesign.R, check=_POSITIVE, doc="lqr: the input weight"))


@dataclass(frozen=True)
class LowLevelSettings:
    """Each WMR's low-level law: the controller, its PD gains (172) (from the :data:`GAIN_DESIGN`
    keys of ``[lowlevel]``), the guard (178) and the point-ahead law's D and K_1."""

    controller: LowLevel = setting(LowLevel.DFL, check=choice(LowLevel), doc="(168)-(173) or (74)-(76)")
    design: GainDesign = field(kw_only=True)
    xi_min: float = setting(XI_MIN, check=_POSITIVE, unit="m/s", doc="the guard (178)")
    point_ahead: float = setting(0.05, check=_POSITIVE, unit="m", doc="D of (74) (io)")
    io_gain: float = setting(4.0, check=_POSITIVE, doc="K_1 of (76) (io)")


LOWLEVEL = Table("lowlevel", (*GAIN_DESIGN, *Table.of("lowlevel", LowLevelSettings).settings))


def _t_swarm(value, key, got):
    T_swarm = V.number(value, key, **POSITIVE, allow_inf=True)
    if math.isfinite(T_swarm):
        multiple_of(T_swarm, got["dt"], key)
    return T_swarm


@dataclass(frozen=True)
class SyncSettings:
    """Section 5.3: T_swarm (inf: never; the layers of Section 5.2)."""

    T_swarm: float = setting(math.inf, check=_t_swarm, unit="s", doc="the re-synchronisation period")

    @property
    def enabled(self) -> bool:
        return math.isfinite(self.T_swarm)


SYNC = Table.of("sync", SyncSettings, optional=True)


def _rate(value, key, got):
    rate = V.number(value, key, minimum=0)
    if rate > 0:
        multiple_of(1.0 / rate, got["dt"], f"{key} (its period)")
    return rate


@dataclass(frozen=True)
class CameraSettings:
    """The vision feedback (Section 4.3): frames at ``rate`` Hz (0: off), Gaussian noise."""

    predict: bool = setting(False, check=flag(), doc="dead-reckon between frames")
    rate: float = setting(0.0, check=_rate, unit="Hz", doc="0: off; 25 the lab's webcams")
    seed: int = setting(0, check=SEED.check)
    noise: float = setting(0.005, check=number(minimum=0), unit="m", doc="position standard deviation")
    noise_heading: float = setting(0.01, check=number(minimum=0), unit="rad")

    @property
    def enabled(self) -> bool:
        return self.rate > 0


CAMERA = Table.of("camera", CameraSettings, optional=True)
#: this module's tables of a scenario file (the rest is an energetic-swarm scenario)
TABLES = (WMR, LOWLEVEL, SYNC, CAMERA)
#: this module's sections of a scenario file
SECTIONS = tuple(t.name for t in TABLES)
#: a wmr-swarm scenario file: the energetic swarm's keys and tables and this module's
#: (``--set`` may add what it declares optional: :func:`workbench.config.scenario.apply_overrides`)
SCHEMA = dataclasses.replace(ENERGETIC, tables=(*ENERGETIC.tables, *TABLES))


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
        return load(apply_overrides(self.raw, overrides, schema=SCHEMA), self.name)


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
    """The ``[wmr]`` table, read in :data:`WMR`'s order by hand: ``wheel_radius`` stands for both
    wheels' radii, a missing geometry key is ERRATA 9's error, and ``servo_params`` (a file of
    ``identify --json``) replaces ``[wmr.servo]``."""
    WMR.check_keys(r)
    v = {"M": M}
    v["plant"] = WMR.value(r, "plant")
    both = WMR.value(r, "wheel_radius")
    for k in ("wheel_radius_right", "wheel_radius_left", "axle_length"):
        if both is not None and k != "axle_length":
            v[k] = both
        elif k not in r:
            raise InputError(f"wmr.{k}", _NO_GEOMETRY)
        else:
            v[k] = WMR.value(r, k)
    for k in ("initial_pose", "disturbance", "servo_params"):
        v[k] = WMR.value(r, k, v)
    if v["servo_params"]:
        servo = read_servo_file(v["servo_params"])
    else:
        servo = SERVO.read(V.table(r.get("servo", {}), SERVO.name))
    for k in ("anti_windup", "voltage_limit", "speed_gain", "sign_epsilon", "initial_speed"):
        v[k] = WMR.value(r, k, v)
    v["disturbance"], per_robot = v["disturbance"]
    return WMR.make(WmrSettings, v, servo=tuple(servo[k] for k in wmr_model.PARAMETERS),
                    servo_source=v["servo_params"] or WmrSettings.servo_source, disturbance_per_robot=per_robot)


def _lowlevel(r: dict[str, Any]) -> LowLevelSettings:
    v = LOWLEVEL.read(r)
    method = v["gains"]
    design = GainDesign(method, v["kp"], v["kd"], tuple(v["poles"]), v["Q"], v["R"])
    if method is GainMethod.LQR and design.Q[0] <= 0:
        raise InputError("lowlevel.Q", "q1 must be > 0 (otherwise k_p = 0)")
    try:
        design_gains(design)
    except ValueError as exc:
        raise InputError("lowlevel.gains", str(exc)) from None
    return LOWLEVEL.make(LowLevelSettings, v, design=design)


def multiple_of(value: float, dt: float, key: str) -> int:
    """``value / dt`` as a whole number of steps (>= 1), or an InputError naming ``key``."""
    n = round(value / dt)
    if n < 1 or abs(n * dt - value) > 1e-9 * max(1.0, value):
        raise InputError(key, f"{value:g} s is not a multiple of dt = {dt:g} s")
    return int(n)


def load(raw: dict[str, Any], name: str) -> WmrSwarmScenario:
    """Validate a ``kind = "wmr-swarm"`` scenario (errors name the key)."""
    swarm_raw = table_without(raw, {*SECTIONS, "kind"})
    swarm_raw["kind"] = DEFAULT_KIND.value
    swarm = from_dict(swarm_raw, name=name)
    if swarm.dimension != 2:
        raise InputError("dimension", "WMRs move in the plane: dimension must be 2")
    for table in TABLES:
        if not table.optional and table.name not in raw:
            raise InputError(table.name, "missing section")
    wmr = _wmr(V.table(raw["wmr"], "wmr"), swarm.M)
    low = _lowlevel(V.table(raw["lowlevel"], "lowlevel"))
    if not wmr.v_max > low.xi_min:
        raise InputError("wmr.voltage_limit", f"at {wmr.voltage_limit:g} V the servos reach only {wmr.v_max:.3g} m/s, "
                                              f"not above the guard's xi_min = {low.xi_min:g} m/s (178)")
    dt = swarm.simulation.dt
    sync = SYNC.make(SyncSettings, SYNC.read(V.table(raw.get("sync", {}), "sync"), dt=dt))
    camera = CAMERA.make(CameraSettings, CAMERA.read(V.table(raw.get("camera", {}), "camera"), dt=dt))
    return WmrSwarmScenario(name, swarm, wmr, low, sync, camera, raw=raw)
