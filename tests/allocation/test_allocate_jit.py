"""allocate's default (``jit=None``): compiled where a C compiler exists, built once per shape into
the disk cache and loaded after; ``jit=False`` never compiles; without a compiler, one warning and
the interpreter (``api.compiles``).

The compiling tests share one small build (the M = 6 kernel, k = 4, N = 12: about a second at the
test run's -O1) in a folder of their own.
"""

import numpy as np
import pytest

from tests.allocation.test_dual import instance, kkt_residual
from workbench.allocation import allocate
from workbench.allocation import api as _api
from workbench.codegen import compile as codegen


def _fresh_kernels(monkeypatch):
    """Empty in-process kernel caches, as in a new process (the disk cache is the test's own)."""
    monkeypatch.setattr(_api, "_KERNELS", {})
    _api._kernel.cache_clear()


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The M = 6 instance's first default call, into an empty cache: (cache, notices, B, ν, U, u_lp)."""
    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    cache = tmp_path_factory.mktemp("allocate-jit")
    B, nu, U, lo = instance(3)
    notices = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("WORKBENCH_CACHE", str(cache))
        _fresh_kernels(mp)
        with codegen.build_notices(notices.append):
            allocate(B, nu, -U, U)
        yield cache, notices, B, nu, U, lo


def test_default_compiles_once_then_reuses_the_cache(built, monkeypatch):
    cache, notices, B, nu, U, _ = built
    assert [n.name for n in notices] == ["allocate_dual_4x12"]  # the first call built it
    libraries = sorted(cache.glob("*.so"))
    assert len(libraries) == 1
    later = []
    with codegen.build_notices(later.append):
        allocate(B, nu, -U, U)  # this process: the kernel in memory
        allocate(B, nu, -0.5 * U, 0.5 * U, warm_start=np.zeros(8))  # same shape, other numbers
        _fresh_kernels(monkeypatch)  # as a new process: loaded from the disk cache
        allocate(B, nu, -U, U)
    assert later == [] and sorted(cache.glob("*.so")) == libraries


def test_compiled_default_agrees_with_the_interpreter(built):
    """The compiled kernel is the same Function, compiled without fast-math and without FMA
    contraction: each operation (+ − × ÷ √, min, max) is IEEE-rounded in the graph's order, as the
    interpreter does.  1e-12 (relative to the bound) leaves room for a libm or compiler that
    differs in the last bit; both answers must meet the KKT conditions of (146) to 1e-9, or, for
    the best effort, have the same status, iterations and residual."""
    _, _, B, nu, U, lo = built
    N = B.shape[1]
    for bound in (U, 0.5 * lo):  # feasible; infeasible (the best effort)
        a, b = allocate(B, nu, -bound, bound), allocate(B, nu, -bound, bound, jit=False)
        assert a.status == b.status and a.iterations == b.iterations
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12 * bound)
        assert abs(a.residual - b.residual) <= 1e-12 * max(1.0, b.residual)
        if b.status == "optimal":
            lower, upper = -bound * np.ones(N), bound * np.ones(N)
            for r in (a, b):
                assert kkt_residual(B, nu, r.u, r.multipliers, lower, upper, np.ones(N)) <= 1e-9
    assert {allocate(B, nu, -U, U).status, allocate(B, nu, -0.5 * lo, 0.5 * lo).status} == {"optimal", "best_effort"}


def test_jit_false_never_compiles(tmp_path, monkeypatch):
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    _fresh_kernels(monkeypatch)

    def refuse(*args, **kwargs):
        raise AssertionError("jit=False compiled")

    monkeypatch.setattr(codegen, "jit", refuse)
    B, nu, U, _ = instance(4)
    notices = []
    with codegen.build_notices(notices.append):
        r = allocate(B, nu, -U, U, jit=False)
    assert r.status == "optimal" and notices == [] and list(tmp_path.iterdir()) == []


def test_without_a_compiler_one_warning_and_the_interpreter(tmp_path, monkeypatch):
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    _fresh_kernels(monkeypatch)
    monkeypatch.setattr(codegen, "compiler", lambda: None)
    monkeypatch.setattr(codegen, "_warned", False)
    B, nu, U, _ = instance(5)
    B2, nu2, U2, _ = instance(6, M=3)
    with pytest.warns(RuntimeWarning, match="no C compiler") as caught:
        a = allocate(B, nu, -U, U)
        a2 = allocate(B2, nu2, -U2, U2)  # another shape: no second warning
    assert len([w for w in caught if issubclass(w.category, RuntimeWarning)]) == 1
    # the interpreter's answer: the very Function jit=False calls
    b, b2 = allocate(B, nu, -U, U, jit=False), allocate(B2, nu2, -U2, U2, jit=False)
    assert np.array_equal(a.u, b.u) and np.array_equal(a2.u, b2.u) and a.status == b.status == "optimal"
    assert list(tmp_path.iterdir()) == []
