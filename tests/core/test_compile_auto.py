"""``simulation.compile = auto``, the default (issue 24): compiled where it pays.

- a map, a study's sweep, a batch: compile (``resolve(..., pays=True)`` is ``JIT``);
- one run: the compiled step if the cache holds it, else interpreted -- unless it has at least
  ``JIT_PAYS_STEPS`` steps, then it compiles cold;
- no C compiler: interpreted, one warning where it would have compiled;
- ``--jit`` / ``--no-jit`` force either, and contradict each other and ``--set simulation.compile``.
"""

from __future__ import annotations

import warnings
from unittest import mock

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.codegen import compile as C
from workbench.config.scenario import load_scenario
from workbench.config.settings import JIT_PAYS_STEPS, Compile
from workbench.simulation import jit_policy
from workbench.systems.closed_loop import ClosedLoop


def test_the_default_is_auto():
    assert load_scenario("thesis-3.4").simulation.compile is Compile.AUTO
    from workbench.feasibility import FeasibilitySettings

    assert FeasibilitySettings.from_scenario(load_scenario("thesis-3.4")).compile is Compile.AUTO


def test_resolve_keeps_what_is_forced_and_compiles_auto_where_it_pays():
    if C.compiler() is None:
        pytest.skip("no C compiler")
    for pays in (True, False):
        assert jit_policy.resolve(Compile.NONE, pays=pays) is Compile.NONE
        assert jit_policy.resolve(Compile.JIT, pays=pays) is Compile.JIT
    assert jit_policy.resolve(Compile.AUTO, pays=True) is Compile.JIT
    assert jit_policy.resolve(Compile.AUTO, pays=False) is Compile.AUTO
    assert jit_policy.for_run(Compile.AUTO, JIT_PAYS_STEPS) is Compile.JIT
    assert jit_policy.for_run(Compile.AUTO, JIT_PAYS_STEPS - 1) is Compile.AUTO


def test_auto_without_a_compiler_is_the_interpreter_with_one_warning_where_it_would_compile(monkeypatch):
    monkeypatch.setattr(C, "compiler", lambda: None)
    monkeypatch.setattr(C, "_warned", False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert jit_policy.resolve(Compile.AUTO, pays=False) is Compile.NONE  # it would not have compiled: silent
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert jit_policy.resolve(Compile.AUTO, pays=True) is Compile.NONE
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert jit_policy.resolve(Compile.AUTO, pays=True) is Compile.NONE  # once per process


@pytest.mark.slow  # a cold JIT build of the thesis-3.4 pinv step (-O1, a few seconds)
def test_one_short_run_uses_the_compiled_step_only_once_it_is_cached(tmp_path, monkeypatch):
    """A short run under AUTO with an empty cache compiles nothing and runs interpreted; after a
    JIT run of the same scenario it loads the compiled libraries (no build); all three runs give
    the same bits (compiled code rounds as the interpreter does: no fast-math, no FMA contraction;
    both sides run here, in this test)."""
    if C.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.5})
    cold = ClosedLoop(sc)
    assert cold.compile is Compile.AUTO and not cold.engine.step_function().is_a("External")
    a = cold.run()
    assert not list(tmp_path.glob("*.so")), "AUTO compiled a short run cold"
    b = ClosedLoop(sc, compile=Compile.JIT).run()
    libs = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.so")}
    assert libs
    notices = []
    with C.build_notices(notices.append):
        warm = ClosedLoop(sc)
        c = warm.run()
    assert warm.engine.step_function().is_a("External") and not notices
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.so")} == libs  # loaded, not rebuilt
    for r in (b, c):
        np.testing.assert_array_equal(r.x, a.x)
        np.testing.assert_array_equal(r.u, a.u)


def test_a_map_compiles_by_default():
    """The feasibility map's loop gets ``JIT`` from the default ``AUTO`` (with a compiler)."""
    if C.compiler() is None:
        pytest.skip("no C compiler")
    from workbench.feasibility import FeasibilitySettings
    from workbench.feasibility import point as P

    settings = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"simulation.t_final": 1.0}))
    seen = []

    class Loop:
        def __init__(self, scenario, compile=None, family=None):
            seen.append(compile)

        def set_targets(self, T, J):
            return True

    with mock.patch("workbench.systems.closed_loop.ClosedLoop", Loop), mock.patch.dict(P._LOOPS, clear=True):
        P._loop_for(settings, 5.0, 5.0)
    assert seen == [Compile.JIT]


@pytest.mark.parametrize("argv, key", [
    (["simulate", "--jit", "--no-jit"], "--no-jit"),
    (["simulate", "--no-jit", "--set", "simulation.compile=jit"], "--no-jit"),
    (["simulate", "--jit", "--set", "simulation.compile=none"], "--jit"),
    (["feasibility", "--jit", "--no-jit"], "--no-jit"),
])
def test_jit_flags_contradicting_each_other_or_set_are_refused(argv, key, tmp_path, capsys):
    try:
        code = main([*argv, "--out", str(tmp_path / "out")])
    except SystemExit as exc:  # argparse: one or the other
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0], err
    assert not (tmp_path / "out").exists()


def test_no_jit_runs_interpreted(tmp_path):
    seen = []
    real = ClosedLoop.__init__

    def spy(self, scenario, controller=None, compile=None):
        real(self, scenario, controller, compile)
        seen.append(self.compile)

    with mock.patch.object(ClosedLoop, "__init__", spy):
        assert main(["simulate", "--no-jit", "--no-plots", "--quiet", "--set", "t_final=0.05",
                     "--out", str(tmp_path / "run")]) in (0, 3)
    assert seen == [Compile.NONE]


def test_a_map_without_a_compiler_warns_once_in_one_line(tmp_path, monkeypatch, capsys):
    """No C compiler: the map decides how its step runs once, in the parent (not in each worker),
    and the CLI prints the library's warning as one line; the map runs interpreted."""
    from workbench.feasibility import grid as G

    monkeypatch.setattr(C, "compiler", lambda: None)
    monkeypatch.setattr(C, "_warned", False)
    seen = []

    def fake_run(settings, *a, **k):
        seen.append(settings.compile)
        raise KeyboardInterrupt  # stop here: nothing computed (exit 130)

    monkeypatch.setattr(G, "_run", fake_run)
    code = main(["feasibility", "--T", "5", "--J", "5", "--no-plots", "--out", str(tmp_path / "map")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert code == 130 and seen == [Compile.NONE]
    assert err == ["workbench feasibility: warning: no C compiler found (set CC or install gcc): running "
                   "interpreted, which is slower"], err
