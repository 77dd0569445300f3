"""One consistent CLI (issue 21): every verb has a short summary, ``--json``, ``--quiet`` and
``--strict``, ``--out`` with ``--force`` where it writes; ``workbench scenarios`` lists and shows
the built-in scenarios; ``feasibility`` needs no ``--grid``; verbs are imported lazily; a JIT
build is announced on stderr.

Everything runs in-process through :func:`workbench.cli.main.main` with tiny runs (the simulate
runs are 0.2 s of simulated time); the one real feasibility map is ``slow``.
"""

import json
import subprocess
import sys
import tomllib
from unittest import mock

import pytest

from workbench.cli.main import VERBS, main
from workbench.config.scenario import (DEFAULT_KIND, builtin_names, defaults_read, from_dict, read_scenario,
                                       scenario_kind)
from workbench.systems import kind_module

TINY = ["--set", "t_final=0.2", "--no-plots", "--quiet"]


def _flat(table: dict, prefix: str = "") -> set[str]:
    """The dotted keys of the scalar (non-table) values of a nested table."""
    out = set()
    for k, v in table.items():
        key = f"{prefix}{k}"
        out |= _flat(v, key + ".") if isinstance(v, dict) else {key}
    return out


def _load(name: str, tables: dict):
    """The settings a scenario's kind loads from ``tables`` (independent of the CLI's own helper)."""
    kind = scenario_kind(tables)
    return from_dict(tables, name) if kind == DEFAULT_KIND else kind_module(kind).load(tables, name)


# --------------------------------------------------------------------------- scenarios
def test_scenarios_lists_every_builtin(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == builtin_names()  # one line each, the config's own list
    for ln, name in zip(lines, builtin_names()):
        assert ln.split()[1] == scenario_kind(read_scenario(name)[0])  # the kind the file names
        assert len(ln.split()) > 2  # and a description
    assert main(["scenarios", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [d["name"] for d in doc] == builtin_names() and all(d["description"] for d in doc)


@pytest.mark.parametrize("name", builtin_names())
def test_scenarios_show_is_toml_with_every_key(name, capsys):
    """The printed TOML parses, holds every key of the file and every default the loader reads
    (or names it in a comment when it has no value), and loads to the same settings."""
    assert main(["scenarios", "show", name]) == 0
    text = capsys.readouterr().out
    shown = tomllib.loads(text)
    raw, _ = read_scenario(name)
    assert _flat(raw) <= _flat(shown)
    defaults = defaults_read(raw, lambda t: _load(name, t))
    for key, value in defaults.items():
        leaf = key.rsplit(".", 1)[-1]
        if value is None:
            assert f"# {leaf} = ..." in text, key
        elif value != {}:
            assert key in _flat(shown), key
    assert _load(name, shown) == _load(name, raw)


def test_a_wmr_swarm_shows_every_table_of_its_swarm_part(capsys):
    """The WMR swarm hands its swarm part to the energetic loader: the tables that loader falls
    back on (``[safety]``, left out of thesis-5.2's file) are shown too, as for thesis-3.4 (they
    were lost: the part was a plain copy, whose reads defaults_read did not see)."""
    def tables(name):
        assert main(["scenarios", "show", name]) == 0
        return {ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("[")}

    swarm, wmr = tables("thesis-3.4"), tables("thesis-5.2")
    assert "[safety]" in swarm and swarm <= wmr, swarm - wmr


def test_scenarios_show_defaults_are_live_keys(capsys):
    """A key marked ``# default`` is a real key: changing it in the printed TOML changes what loads
    (so the round trip above is not vacuous)."""
    assert main(["scenarios", "show", "thesis-3.4"]) == 0
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if ln.startswith("steady_state_fraction") and ln.endswith("# default"))
    edited = text.replace(line, "steady_state_fraction = 0.25")
    original, changed = _load("x", tomllib.loads(text)), _load("x", tomllib.loads(edited))
    assert changed.simulation.steady_state_fraction == 0.25 != original.simulation.steady_state_fraction
    assert changed != original


def test_scenarios_show_unknown_name_is_one_line_exit_2(capsys):
    assert main(["scenarios", "show", "no-such-scenario"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "no-such-scenario" in cap.err
    assert cap.err.startswith("workbench scenarios: error: ")
    assert main(["scenarios", "show"]) == 2  # no NAME
    assert capsys.readouterr().err.count("\n") == 1


# --------------------------------------------------------------------------- simulate
def test_simulate_json_is_the_summary_document(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", *TINY, "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    on_disk = json.loads((out / "summary.json").read_text())
    assert doc == {**on_disk, "out": str(out)}
    assert doc["status"] == "completed" and doc["t_final"] == 0.2


def test_simulate_prints_a_short_summary_by_default(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", *TINY, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    lines = text.strip().splitlines()
    assert 3 <= len(lines) < 20
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] in lines[0] and s["scenario"] in lines[0]
    assert any(ln.startswith("closest approach:") for ln in lines)
    assert any("steady window" in ln and "T (97)" in ln and "J (101)" in ln for ln in lines)
    assert str(out) in lines[-1]
    with pytest.raises(json.JSONDecodeError):
        json.loads(text)


# --------------------------------------------------------------------------- feasibility
class _Started(Exception):
    """Raised in place of the map: the argv passed every check."""


def test_feasibility_runs_without_grid(tmp_path):
    """No --grid: the map starts (replaced here); --grid is still accepted (a no-op)."""
    for extra in ([], ["--grid"]):
        argv = ["feasibility", "--T", "5", "--J", "5", "--set", "t_final=4", "--no-plots", "--quiet",
                "--out", str(tmp_path / f"map{len(extra)}"), *extra]
        with mock.patch("workbench.feasibility.grid._run", side_effect=_Started):
            with pytest.raises(_Started):
                main(argv)


@pytest.mark.slow  # one real point of the map (5-30 s by machine, compiled by default)
def test_feasibility_map_of_one_point_without_grid(tmp_path, capsys):
    out = tmp_path / "map"
    assert main(["feasibility", "--T", "5", "--J", "5", "--set", "t_final=4", "--workers", "1", "--no-plots",
                 "--out", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    assert [(p["T_des"], p["J_des"]) for p in doc["points"]] == [(5.0, 5.0)]
    assert (out / "feasibility.csv").is_file()
    # the point's line (progress inside a point, which shows only on a long one: test_point_progress.py)
    assert "T=5 J=5 u_sat_min=" in cap.err


# --------------------------------------------------------------------------- every verb
@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_verb_has_json_quiet_strict_and_force_with_out(verb, capsys):
    with pytest.raises(SystemExit) as exc:
        main([verb, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--json", "--quiet", "--strict"):
        assert flag in text, (verb, flag)
    if "--out" in text:
        assert "--force" in text, verb


def test_help_lists_every_verb_without_importing_them():
    """``workbench --help`` names each verb with its help and imports none of the verb modules
    (nor numpy, CasADi): the parser declares the verbs from the table."""
    code = ("import sys, contextlib, io\n"
            "from workbench.cli.main import main\n"
            "buf = io.StringIO()\n"
            "with contextlib.redirect_stdout(buf):\n"
            "    try:\n        main(['--help'])\n    except SystemExit:\n        pass\n"
            "print(repr(buf.getvalue()))\n"
            "print(sorted(m for m in sys.modules if m.startswith('workbench.cli.') or m in ('numpy', 'casadi')))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    help_text, imported = p.stdout.strip().splitlines()
    for verb in VERBS:
        assert verb in help_text
    assert eval(imported) == ["workbench.cli.main"]  # noqa: S307 - our own repr of a list of names


# --------------------------------------------------------------------------- design-experiment
DESIGN = ["design-experiment", "servo", "--duration", "1.2", "--segments", "6", "--max-iter", "30",
          "--max-correlation", "0.9999", "--quiet"]


def test_design_experiment_out_onto_a_file_needs_force(tmp_path, capsys):
    target = tmp_path / "mine.csv"
    target.write_text("keep me\n")
    assert main([*DESIGN, "--out", str(target)]) == 2
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and "--out" in cap.err and "--force" in cap.err
    assert target.read_text() == "keep me\n"


def test_design_experiment_table_columns_stay_apart(tmp_path, capsys):
    """With --force the schedule replaces the file; every row of the parameter table is five
    separate fields (name, prior, SE design, SE step pair, ratio), each a number -- no two columns
    run together however large the ratio (it was ``29932.51e+04``)."""
    target = tmp_path / "schedule.csv"
    target.write_text("old\n")
    assert main([*DESIGN, "--out", str(target), "--force"]) in (0, 3)
    text = capsys.readouterr().out
    assert target.read_text().startswith("t,U")
    lines = text.splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("parameter"))
    rows = lines[head + 1: head + 4]
    assert [r.split()[0] for r in rows] == ["a1", "a2", "a3"]
    for r in rows:
        fields = r.split()
        assert len(fields) == 5, r
        for x in fields[1:]:
            float(x)


# --------------------------------------------------------------------------- generate-data
def test_generate_data_json(tmp_path, capsys):
    out = tmp_path / "servo.csv"
    assert main(["generate-data", "servo", "--experiment", "IC1", "--duration", "1", "--out", str(out), "--quiet",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    n_rows = len(out.read_text().strip().splitlines()) - 1
    assert doc["out"] == str(out) and doc["rows"] == n_rows and doc["experiments"] == ["IC1"]
    assert set(doc["truth"]) == {"a1", "a2", "a3"}


# --------------------------------------------------------------------------- the JIT notice
def test_a_cold_jit_build_is_announced_once(tmp_path, capsys):
    """build_library tells the listener before compiling what is not cached (and only then); the
    CLI's jit_notices prints it as one stderr line, none with --quiet."""
    from types import SimpleNamespace

    from workbench.cli._common import jit_notices
    from workbench.codegen.compile import CompilerUnavailable, build_library, build_notices, compiler

    if compiler() is None:
        pytest.skip("no C compiler")
    code = "double wb_notice_test(double x) { return 2.0 * x; }\n"
    seen = []
    with build_notices(seen.append):
        try:
            build_library(code, "notice_test", folder=tmp_path)
        except CompilerUnavailable as exc:  # pragma: no cover - a broken toolchain
            pytest.skip(str(exc))
        build_library(code, "notice_test", folder=tmp_path)  # cached: silent
    assert len(seen) == 1 and seen[0].name == "notice_test" and seen[0].folder == tmp_path
    assert seen[0].code_bytes >= len(code) and seen[0].estimate_s > 0
    capsys.readouterr()
    for quiet, folder in ((False, tmp_path / "a"), (True, tmp_path / "b")):
        with jit_notices(SimpleNamespace(verb="simulate", quiet=quiet)):
            build_library(code, "notice_test", folder=folder)
        err = capsys.readouterr().err
        if quiet:
            assert err == ""
        else:
            assert err.count("\n") == 1 and err.startswith("workbench simulate: compiling notice_test once")
            assert str(folder) in err and "WORKBENCH_CACHE" in err
