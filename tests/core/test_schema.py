"""Settings declared once (issue 22, ``workbench/config/schema.py``): the unknown-key sets, the
optional keys of ``--set``, the loaders' defaults and ``workbench scenarios show`` all come from
the declarations -- declaring a setting is all it takes for a file to give it, for ``--set`` to
add it, for the loader to fall back on its default and for ``scenarios show`` to print it."""

import dataclasses
from dataclasses import dataclass

import pytest

from workbench.cli.scenarios import format_toml
from workbench.config import scenario as S
from workbench.config import sections
from workbench.config.schema import REQUIRED, Derived, Setting, Table, number, setting
from workbench.errors import InputError

RAW, _ = S.read_scenario("thesis-3.4")
GAIN = Setting("synthetic_gain", 2.5, check=number(minimum=0), unit="1/s", doc="a setting declared by the test")


@pytest.fixture
def declared(monkeypatch):
    """The [simulation] table with one more setting, declared the one way settings are."""
    table = sections.SIMULATION.with_settings(GAIN)
    monkeypatch.setattr(sections, "SIMULATION", table)
    tables = tuple(table if t.name == "simulation" else t for t in S.ENERGETIC.tables)
    monkeypatch.setattr(S, "ENERGETIC", dataclasses.replace(S.ENERGETIC, tables=tables))
    return table


def _with(**simulation):
    raw = S.apply_overrides(RAW, {})
    raw["simulation"].update(simulation)
    return raw


def test_an_undeclared_key_is_refused_by_the_loader_and_by_set():
    with pytest.raises(InputError) as e:
        S.from_dict(_with(synthetic_gain=3.0))
    assert e.value.key == "simulation.synthetic_gain" and "unknown key (allowed: compile, dt," in e.value.message
    with pytest.raises(InputError, match="unknown key"):
        S.apply_overrides(RAW, {"simulation.synthetic_gain": 3.0})


def test_a_declared_setting_is_accepted_defaulted_shown_and_settable(declared):
    S.from_dict(_with(synthetic_gain=3.0))  # accepted
    with pytest.raises(InputError) as e:
        S.from_dict(_with(synthetic_gain=-1.0))  # validated by its check, named by its key
    assert (e.value.key, e.value.message) == ("simulation.synthetic_gain", "must be >= 0, got -1")
    defaults = S.defaults_read(RAW, lambda raw: S.from_dict(raw, name="thesis-3.4"))
    assert defaults["simulation.synthetic_gain"] == 2.5  # the loader's default is the declared one
    text = format_toml(S.describe_builtin("thesis-3.4"), RAW, defaults)
    assert "\nsynthetic_gain = 2.5  # default\n" in text  # scenarios show prints it
    assert "simulation.synthetic_gain" in S.ENERGETIC.optional_keys()
    assert S.apply_overrides(RAW, {"simulation.synthetic_gain": 1.0})["simulation"]["synthetic_gain"] == 1.0
    with pytest.raises(InputError) as e:
        S.from_dict(_with(nonsense=1))
    assert "synthetic_gain" in e.value.message  # the allowed keys are the declared ones


def test_the_energetic_sets_are_the_declarations():
    assert S.ENERGETIC.optional_tables() == {"allocation", "safety"}
    assert S.ENERGETIC.optional_keys() == {
        "name", "kind", "source", "dimension", "agents.count", "agents.seed", "interaction.family",
        "interaction.cutoff", "interaction.skin", "interaction.max_neighbours", "sliding.switching",
        *(f"allocation.{k}" for k in ("method", "u_max", "u_min", "u_max_transient", "t_transient", "weights", "solver")),
        *(f"simulation.{k}" for k in ("dt", "output_every", "steady_state_fraction", "integrator", "compile")),
        "safety.threshold"}
    # a field's Python default is its declared default (once)
    sim = sections.SimulationSettings(t_final=1.0)
    for s in sections.SIMULATION.settings:
        if s.optional:
            assert s.fallback({}) == getattr(sim, s.attribute) or getattr(sim, s.attribute).value == s.fallback({})
    assert sections.InteractionSettings(values=()).max_neighbours == sections.INTERACTION["max_neighbours"].default


@dataclass(frozen=True)
class _Loop:
    t_final: float = setting(check=number(minimum=0, strict=True), unit="s")
    dt: float = setting(Derived(lambda got: got["t_final"] / 10, "a tenth of t_final"),
                        check=lambda v, key, got: v if v <= got["t_final"] else _refuse(key))
    gain: float = setting(2.0, key="k", check=number())


def _refuse(key):
    raise InputError(key, "after t_final")


def test_a_table_reads_in_declaration_order_with_derived_defaults():
    table = Table.of("loop", _Loop)
    assert [s.key for s in table.settings] == ["t_final", "dt", "k"] and table["t_final"].default is REQUIRED
    assert table.make(_Loop, table.read({"t_final": 2.0})) == _Loop(2.0, dt=0.2, gain=2.0)
    with pytest.raises(InputError, match="loop.t_final: missing"):
        table.read({"k": 1.0})
    with pytest.raises(InputError, match=r"loop.x: unknown key \(allowed: dt, k, t_final\)"):
        table.read({"t_final": 1.0, "x": 1})
    with pytest.raises(InputError, match="loop.dt: after t_final"):
        table.read({"t_final": 1.0, "dt": 2.0})
    assert table.optional_keys() == {"loop.dt", "loop.k"}
