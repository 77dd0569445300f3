"""Issue 22: the identification model is the ``Model`` enum (values ``servo``/``wmr``, what the
CSV, JSON and CLI carry), and an ``IdentifyOptions`` error names what the caller typed: the field
from Python, the flag from the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from workbench.cli.main import main
from workbench.errors import InputError
from workbench.identification import IdentifyOptions, Model, generate, load_data
from workbench.identification.design import DesignOptions
from workbench.identification.experiments import EXPERIMENTS, parse_experiment

ROOT = Path(__file__).resolve().parents[2]
SERVO_MULTI = ROOT / "data" / "identification" / "servo_multi.csv"
WMR_IC6 = ROOT / "data" / "identification" / "wmr_ic6.csv"


def test_data_and_specs_hold_members_and_text_is_the_value():
    data = load_data(SERVO_MULTI)
    assert data.model is Model.SERVO and load_data(WMR_IC6).model is Model.WMR
    assert load_data(SERVO_MULTI, "servo").model is Model.SERVO          # the text is accepted
    assert EXPERIMENTS["IC4"].model is Model.WMR and parse_experiment("step:0.3", "servo").model is Model.SERVO
    opts = DesignOptions("servo", duration=1.2, segments=6)
    assert opts.model is Model.SERVO and opts.to_dict()["model"] == "servo"
    assert json.dumps({"m": Model.WMR.value}) == '{"m": "wmr"}'


@pytest.mark.parametrize("call", [lambda: load_data(SERVO_MULTI, "servos"), lambda: generate("bogus", ["IC1"]),
                                  lambda: DesignOptions("bogus")])
def test_an_unknown_model_is_an_input_error_naming_model(call):
    with pytest.raises(InputError) as exc:
        call()
    assert exc.value.key == "model" and "expected servo or wmr" in exc.value.message


def test_messages_carry_the_value():
    with pytest.raises(InputError) as exc:
        parse_experiment("IC4", Model.SERVO)
    assert "is a wmr experiment" in exc.value.message and "Model." not in exc.value.message


@pytest.mark.parametrize("kw, field", [({"loss": "huber:-1"}, "loss"), ({"loss": "bogus"}, "loss"),
                                       ({"eps": 0}, "eps"), ({"eps_start": 5.0}, "eps_start"),
                                       ({"interval": 2.0}, "interval"), ({"substeps": 0}, "substeps"),
                                       ({"method": "bogus"}, "method"), ({"shooting": "bogus"}, "shooting"),
                                       ({"method": "thesis", "shooting": "multiple"}, "shooting"),
                                       ({"method": "thesis", "initial": {"a1": 300.0}}, "initial")])
def test_identify_options_errors_name_the_field_from_python(kw, field):
    with pytest.raises(InputError) as exc:
        IdentifyOptions(**kw)
    assert exc.value.key == field


@pytest.mark.parametrize("kw, key", [({"fix": {"a1": -1.0}}, "fix a1"), ({"initial": {"a2": -5.0}}, "initial a2"),
                                     ({"fix": {"a1": 1.0, "a2": 1.0, "a3": 1.0}}, "fix")])
def test_parameter_setup_errors_name_the_field_from_python(kw, key):
    with pytest.raises(InputError) as exc:
        IdentifyOptions(**kw).parameter_setup(("a1", "a2", "a3"))
    assert exc.value.key == key


@pytest.mark.parametrize("argv, key", [(["--loss", "huber:-1"], "--loss"), (["--epsilon", "0"], "--epsilon"),
                                       (["--interval", "2"], "--interval"), (["--fix", "a1=-1"], "--fix a1"),
                                       (["--fix", "a1=1,a2=1,a3=1"], "--fix")])
def test_the_cli_names_the_flag(argv, key, capsys):
    assert main(["identify", str(SERVO_MULTI), "--quiet", *argv]) == 2
    assert f"workbench identify: error: {key}: " in capsys.readouterr().err
