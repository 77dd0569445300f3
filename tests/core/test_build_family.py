"""One library for the Functions a run calls (codegen/compile.py ``jit_many``, ``build_units``;
simulation/kernels.py ``Family``): generated together, cached or not as a whole, several C units
compiled side by side and linked, an interrupted build leaving nothing behind."""

import ctypes
import time
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from workbench.codegen import compile as C
from workbench.codegen import processes


def _needs_compiler():
    if C.compiler() is None:
        pytest.skip("no C compiler")


def _pair():
    x = ca.SX.sym("x", 3)
    inner = ca.Function("inner", [x], [ca.sin(x) * x + 1.5])
    y = ca.MX.sym("y", 3)
    outer = ca.Function("outer", [y], [inner(inner(y)) / 3])
    return inner, outer


def test_a_family_is_one_library_cached_as_a_whole(tmp_path):
    _needs_compiler()
    inner, outer = _pair()
    assert C.cached_jit_many([inner, outer], tmp_path) is None  # nothing compiled by a lookup
    built = C.jit_many([inner, outer], tmp_path)
    assert [p.name for p in tmp_path.glob("*.so")] == [built.library.name]
    assert built.library.name.startswith("inner+outer-")
    v = np.array([0.3, -1.2, 2.5])
    for fn, compiled in zip((inner, outer), built.functions):
        assert np.array_equal(np.asarray(compiled(v)), np.asarray(fn(v)))  # same IEEE operations
    found = C.cached_jit_many([inner, outer], tmp_path)
    assert found is not None and found.library == built.library
    assert C.cached_jit_many([inner], tmp_path) is None  # a part of a family is not cached on its own


def test_units_compile_side_by_side_into_one_library(tmp_path):
    _needs_compiler()
    units = (C.Unit("double wb_fam_a(double x) { return 2.0 * x; }\n", ("-O1",), "a"),
             C.Unit("double wb_fam_a(double x);\ndouble wb_fam_b(double x) { return wb_fam_a(x) + 1.0; }\n", (), "b"))
    seen = []
    with C.build_notices(seen.append):
        lib = C.build_units(units, "a+b", tmp_path)
        assert C.build_units(units, "a+b", tmp_path) == lib  # cached: silent
    assert len(seen) == 1 and len(seen[0].units) == 2 and seen[0].estimate_s > 0
    assert "a+b once" in seen[0].line()
    so = ctypes.CDLL(str(lib))
    so.wb_fam_b.restype, so.wb_fam_b.argtypes = ctypes.c_double, [ctypes.c_double]
    assert so.wb_fam_b(3.0) == 7.0
    assert set(C.json.loads((tmp_path / C.RATE_FILE).read_text())) == {"O1", "O3"}  # each unit's rate


def test_an_interrupted_family_build_kills_every_compiler_and_leaves_nothing(tmp_path, monkeypatch):
    _needs_compiler()
    started = []
    real_popen = processes.subprocess.Popen

    def popen(*args, **kw):
        started.append(real_popen(*args, **kw))
        return started[-1]

    def interrupt(_):
        raise KeyboardInterrupt

    monkeypatch.setattr(processes.subprocess, "Popen", popen)
    # Ctrl-C while the two compilers run (processes' own clock only: subprocess's waits keep theirs)
    monkeypatch.setattr(processes, "time", SimpleNamespace(perf_counter=time.perf_counter, sleep=interrupt))
    units = (C.Unit("double wb_int_a(double x) { return x; }\n", (), "a"),
             C.Unit("double wb_int_b(double x) { return x; }\n", (), "b"))
    with pytest.raises(KeyboardInterrupt):
        C.build_units(units, "a+b", tmp_path)
    assert len(started) == 2 and all(p.returncode is not None for p in started)  # both killed and reaped
    assert not list(tmp_path.glob("*.so")) and not list(tmp_path.glob(".*.tmp"))


def test_a_window_compiles_its_step_row_and_chunk_as_one_library_and_auto_loads_it(tmp_path, monkeypatch):
    """JIT: one library for the step, the row and the chunk; AUTO: that library where the cache
    holds it (every Function compiled), else every Function interpreted."""
    _needs_compiler()
    from workbench.config.scenario import load_scenario
    from workbench.config.settings import Compile
    from workbench.simulation.kernels import StepKey
    from workbench.systems.closed_loop import ClosedLoop

    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.05, "allocation.method": "pinv"})
    cold = ClosedLoop(sc, compile=Compile.AUTO)
    assert not cold.engine.step_function().class_name() == "External" and not list(tmp_path.glob("*.so"))
    jit = ClosedLoop(sc, compile=Compile.JIT)
    libs = list(tmp_path.glob("*.so"))
    assert len(libs) == 1 and libs[0].name.startswith("step-")
    warm = ClosedLoop(sc, compile=Compile.AUTO)
    assert warm.engine.step_function().class_name() == "External" and warm.engine.kernels.row(False).class_name() == "External"
    assert StepKey(False, True) in warm.engine.kernels._built
    a, b = jit.run(), warm.run()
    assert np.array_equal(a.x, b.x) and len(list(tmp_path.glob("*.so"))) == 1
