"""The WMR swarm's settings declared once (issue 22, ``workbench/config/schema.py``): the keys each
table accepts, the keys ``--set`` may add, the defaults the loader reads (``scenarios show``) and
the settings classes' Python defaults all come from the declarations in
``workbench/systems/wmr_swarm/settings.py``; the scenario kind is a ``ModelKind``."""

import math

import pytest

from workbench.cli.scenarios import format_toml
from workbench.config.scenario import DEFAULT_KIND, ENERGETIC, defaults_read, describe_builtin, read_scenario, \
    scenario_kind
from workbench.config.settings import ModelKind
from workbench.control.gains import GainDesign
from workbench.errors import InputError
from workbench.systems import KINDS, SIMULATE_OPTIONS, kind_module
from workbench.systems import wmr_swarm as W
from workbench.systems.wmr_swarm import settings as WS

RAW, NAME = read_scenario("thesis-5.2")


def _without(**drop):
    """thesis-5.2's tables with the keys ``table=(key, ...)`` left out (a table named with () goes)."""
    raw, _ = read_scenario("thesis-5.2")
    for table, keys in drop.items():
        if keys == ():
            del raw[table]
        for k in keys:
            del raw[table][k]
    return raw


def test_the_tables_accept_the_declared_keys():
    assert WS.WMR.keys() == {"plant", "wheel_radius_right", "wheel_radius_left", "wheel_radius", "axle_length",
                             "initial_pose", "disturbance", "servo", "servo_params", "voltage_limit", "speed_gain",
                             "sign_epsilon", "initial_speed", "anti_windup"}
    assert WS.LOWLEVEL.keys() == {"controller", "gains", "kp", "kd", "poles", "Q", "R", "xi_min", "point_ahead",
                                  "io_gain"}
    assert WS.SYNC.keys() == {"T_swarm"} and WS.CAMERA.keys() == {"rate", "noise", "noise_heading", "seed", "predict"}
    assert WS.SERVO.keys() == set(WS.TABLE_9) and W.SECTIONS == ("wmr", "lowlevel", "sync", "camera")
    raw = _without()
    raw["camera"]["zoom"] = 2
    with pytest.raises(InputError) as e:
        W.load(raw, NAME)
    assert (e.value.key, e.value.message) == ("camera.zoom", "unknown key (allowed: noise, noise_heading, predict, "
                                                             "rate, seed)")


def test_the_file_schema_is_the_energetic_one_and_the_wmr_tables():
    assert W.SCHEMA.tables == (*ENERGETIC.tables, WS.WMR, WS.LOWLEVEL, WS.SYNC, WS.CAMERA)
    assert W.SCHEMA.optional_tables() == {"allocation", "safety", "sync", "camera", "wmr.servo"}
    optional = W.SCHEMA.optional_keys() - ENERGETIC.optional_keys()
    assert {"wmr.axle_length", "wmr.wheel_radius_right", "wmr.wheel_radius_left"}.isdisjoint(optional)  # ERRATA 9
    assert {"wmr.speed_gain", "wmr.wheel_radius", "wmr.servo.a1_R", "lowlevel.kp", "sync.T_swarm",
            "camera.rate"} <= optional


def test_set_may_add_what_the_schema_declares_optional():
    scenario = W.load(_without(wmr=("speed_gain",), camera=()), NAME)
    assert scenario.wmr.speed_gain == 20.0 and scenario.camera == WS.CameraSettings()  # the declared defaults
    changed = scenario.with_overrides({"wmr.speed_gain": 5.0, "camera.rate": 25.0, "camera.noise": 0.01})
    assert changed.wmr.speed_gain == 5.0 and (changed.camera.rate, changed.camera.noise) == (25.0, 0.01)
    with pytest.raises(InputError, match="wmr.nonsense: unknown key"):
        scenario.with_overrides({"wmr.nonsense": 1})
    raw, _ = read_scenario("thesis-5.2", {"wmr.servo.a1_R": 20.0}, schema=W.SCHEMA)  # the table is added
    assert raw["wmr"]["servo"]["a1_R"] == 20.0


def test_the_loader_reads_the_declared_defaults():
    raw = _without(wmr=("speed_gain", "servo", "anti_windup"), lowlevel=("kp", "poles", "xi_min"), sync=(),
                   camera=())
    defaults = defaults_read(raw, lambda tables: W.load(tables, NAME))
    assert defaults["wmr.speed_gain"] == 20.0 and defaults["wmr.anti_windup"] is True
    assert {k: defaults[f"wmr.servo.{k}"] for k in WS.TABLE_9} == WS.TABLE_9  # [wmr.servo]'s, one by one
    assert (defaults["lowlevel.kp"], defaults["lowlevel.poles"]) == (GainDesign.kp, list(GainDesign.poles))
    assert defaults["lowlevel.xi_min"] == WS.LowLevelSettings.xi_min and defaults["sync.T_swarm"] == math.inf
    assert [k for k in defaults if k.startswith("camera.")] == ["camera.predict", "camera.rate", "camera.seed",
                                                                 "camera.noise", "camera.noise_heading"]
    text = format_toml(describe_builtin("thesis-5.2"), raw, defaults)
    assert "\n[wmr.servo]\na1_R = 23.15147  # default\n" in text and "\nspeed_gain = 20.0  # default\n" in text


def test_a_fields_python_default_is_its_declared_default():
    for table, cls in ((WS.SYNC, WS.SyncSettings), (WS.CAMERA, WS.CameraSettings)):
        made = cls()
        for s in table.settings:
            assert s.fallback({}) == getattr(made, s.attribute)
    for s in WS.WMR.settings:
        if s.attribute and s.optional and not isinstance(s.fallback({}), list):
            value = getattr(WS.WmrSettings, s.attribute)
            assert s.fallback({}) == getattr(value, "value", value), s.key


@pytest.mark.parametrize("table, key, value, message", [
    ("wmr", "axle_length", None, "missing (the thesis gives no geometry: ERRATA 9)"),
    ("wmr", "plant", "flying", "must be one of kinematic, actuated, got 'flying'"),
    ("wmr", "anti_windup", 1, "must be true or false, got 1"),
    ("lowlevel", "poles", [1, -1], "must be negative (stable), got [1.0, -1.0]"),
    ("camera", "seed", -1, "must be a whole number >= 0, got -1"),
    ("sync", "T_swarm", 0.0015, "0.0015 s is not a multiple of dt = 0.001 s"),
])
def test_errors_name_the_key(table, key, value, message):
    raw = _without(**({table: (key,)} if value is None else {}))
    if value is not None:
        raw[table][key] = value
    with pytest.raises(InputError) as e:
        W.load(raw, NAME)
    assert (e.value.key, e.value.message) == (f"{table}.{key}", message)


def test_the_kind_is_a_model_kind():
    assert scenario_kind(RAW) is ModelKind.WMR_SWARM and scenario_kind({}) is DEFAULT_KIND
    assert describe_builtin("thesis-5.2").kind is ModelKind.WMR_SWARM
    assert all(isinstance(k, ModelKind) for k in (*KINDS, *SIMULATE_OPTIONS))
    assert set(SIMULATE_OPTIONS) == set(ModelKind) and kind_module(ModelKind.WMR_SWARM) is W
    with pytest.raises(InputError) as e:
        scenario_kind({"kind": "zz"})
    assert e.value.message == "unknown model kind 'zz'; known: energetic-swarm, aggregation, foraging, formation, " \
                              "wmr-swarm"
