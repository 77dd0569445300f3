"""The suite holds on any machine (issue 20) and a JIT build ends with its command (issue 25).

- The JIT cache key (``workbench.codegen.compile.cache_key``) changes with each of its parts:
  the code, the flags (the ``WORKBENCH_JIT_MARCH`` target among them), the compiler's path and
  ``--version`` output, CasADi's version and, for ``-march=native``, the CPU -- unit tests with
  monkeypatch, no compilation.
- ``WORKBENCH_JIT_MARCH``: checked, and a generic (``x86-64``) build rounds as the native one
  and the interpreter do (bit for bit: both sides run here, in this test).
- OpenBLAS honours ``OPENBLAS_CORETYPE`` (the kernel family numpy's BLAS runs, read from the
  loaded library itself, as threadpoolctl does): ``.ci/run`` runs the fast tier and the
  allocation, engine, lanes and JIT tests a second time with another kernel family and the
  generic target (``python tests/test_portability.py --alternative-kernel`` names the family).
- SIGINT or SIGTERM during a JIT build leaves no compiler process running 1 s after the command
  has exited (the compiler's process group is killed, ``processes.run_compilers``).
"""

from __future__ import annotations

import ctypes
import os
import platform
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from workbench.codegen import compile as C
from workbench.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
#: OpenBLAS's corename query, as the libraries name it (plain, 64-bit-integer and scipy-openblas builds)
_CORENAME = ("openblas_get_corename", "openblas_get_corename64_", "scipy_openblas_get_corename64_",
             "scipy_openblas_get_corename")
#: the kernel family the second CI pass asks for: Haswell (AVX2, no AVX-512: what an AMD EPYC runs,
#: where the recorded golden file failed), or Sandybridge (AVX) on a machine that runs Haswell already
ALTERNATIVES = ("Haswell", "Sandybridge")


# --------------------------------------------------------------------------- the cache key
@pytest.fixture
def key_parts(monkeypatch):
    """A fixed compiler (path and version) and CPU, so that cache_key runs no subprocess; each
    library at its own optimisation level (the suite's WORKBENCH_JIT_OPTIMISATION unset)."""
    monkeypatch.delenv(C.MARCH_VARIABLE, raising=False)
    monkeypatch.delenv(C.OPTIMISATION_VARIABLE, raising=False)
    monkeypatch.setattr(C, "compiler", lambda: "/usr/bin/cc")
    monkeypatch.setattr(C, "compiler_version", lambda cc: "cc (Debian 12.2.0-14) 12.2.0")
    monkeypatch.setattr(C, "_cpu_tag", lambda: "cpu-a")
    return monkeypatch


def test_cache_key_changes_with_each_part(key_parts):
    """Code, flags, target, compiler path, compiler version, CasADi version and (native) CPU: each
    changes the key; the same parts give the same key."""
    mp = key_parts
    code = "double f(double x) { return x; }"
    base = C.cache_key(code, C.flags())
    assert C.cache_key(code, C.flags()) == base
    assert "-march=native" in C.flags() and len(base) == 24
    changed = {"code": C.cache_key(code + " ", C.flags()),
               "extra flags": C.cache_key(code, C.flags(("-fno-math-errno",)))}
    mp.setattr(C, "compiler", lambda: "/opt/other/cc")
    changed["compiler path"] = C.cache_key(code, C.flags())
    mp.setattr(C, "compiler", lambda: "/usr/bin/cc")
    mp.setattr(C, "compiler_version", lambda cc: "cc (Debian 13.1.0-1) 13.1.0")
    changed["compiler version"] = C.cache_key(code, C.flags())
    mp.setattr(C, "compiler_version", lambda cc: "cc (Debian 12.2.0-14) 12.2.0")
    version = ca.__version__
    mp.setattr(C.ca, "__version__", version + ".test")
    changed["casadi version"] = C.cache_key(code, C.flags())
    mp.setattr(C.ca, "__version__", version)
    assert C.cache_key(code, C.flags()) == base  # every part back
    mp.setattr(C, "_cpu_tag", lambda: "cpu-b")
    changed["cpu (native)"] = C.cache_key(code, C.flags())
    mp.setenv(C.MARCH_VARIABLE, "x86-64")
    changed["target"] = generic = C.cache_key(code, C.flags())
    mp.setattr(C, "_cpu_tag", lambda: "cpu-a")
    assert C.cache_key(code, C.flags()) == generic  # generic code does not depend on the CPU
    assert len({base, *changed.values()}) == len(changed) + 1, changed


def test_optimisation_is_the_last_o_flag_and_part_of_the_key(key_parts):
    """FAST_BUILD adds -O1 after BASE_FLAGS' -O3 (gcc takes the last -O), FAST_CODE adds nothing;
    the two give different cache keys, so a library is never loaded for the other level."""
    code = "double f(double x) { return x; }"
    fast_code, fast_build = (C.flags(o.value) for o in (C.Optimisation.FAST_CODE, C.Optimisation.FAST_BUILD))
    assert fast_code == C.flags() and [f for f in fast_code if f.startswith("-O")] == ["-O3"]
    assert [f for f in fast_build if f.startswith("-O")] == ["-O3", "-O1"]
    assert C.cache_key(code, fast_code) != C.cache_key(code, fast_build)
    key_parts.setenv(C.OPTIMISATION_VARIABLE, "fast-build")  # what the test suite runs
    assert C.flags() == fast_build and C.flags(C.Optimisation.FAST_BUILD.value) == fast_build
    key_parts.setenv(C.OPTIMISATION_VARIABLE, "fastest")
    with pytest.raises(InputError) as err:
        C.flags()
    assert err.value.key == C.OPTIMISATION_VARIABLE and "fastest" in str(err.value)


def test_the_dual_step_is_built_fast_and_the_lanes_and_pinv_fast_code(monkeypatch):
    """The engine asks for FAST_BUILD for the dual step's row and chunk, FAST_CODE for the pinv
    step (no compilation here: jit_many is replaced by a recorder)."""
    from workbench.config.scenario import load_scenario
    from workbench.config.settings import Compile
    from workbench.simulation import kernels as K
    from workbench.systems.closed_loop import ClosedLoop

    asked = {}
    monkeypatch.setattr(K, "jit_many", lambda fns, **kw: asked.update({f.name(): kw["optimisation"] for f in fns})
                        or C.Compiled(tuple(fns), None))
    for method, want in (("saturated", C.Optimisation.FAST_BUILD), ("pinv", C.Optimisation.FAST_CODE)):
        asked.clear()
        sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.01, "allocation.method": method})
        ClosedLoop(sc, compile=Compile.JIT).engine.prepare()
        assert asked and set(asked.values()) == {want}, (method, asked)


def test_compiler_version_is_asked_once_per_process(monkeypatch):
    calls = []

    def run(argv, **kw):
        calls.append(argv)
        return subprocess.CompletedProcess(argv, 0, "fakecc 1.0\n", "")

    C.compiler_version.cache_clear()
    monkeypatch.setattr(C.subprocess, "run", run)
    try:
        assert C.compiler_version("/x/cc") == C.compiler_version("/x/cc") == "fakecc 1.0"
        assert calls == [["/x/cc", "--version"]]
    finally:
        C.compiler_version.cache_clear()


def test_compiler_version_of_a_real_compiler():
    cc = C.compiler()
    if cc is None:
        pytest.skip("no C compiler")
    assert C.compiler_version(cc) and C.compiler_version(cc) in C.compiler_version(cc)  # non-empty, cached


# --------------------------------------------------------------------------- the target
@pytest.mark.parametrize("value, want", [(None, "native"), ("", "native"), ("x86-64", "x86-64"),
                                         ("x86-64-v3", "x86-64-v3"), (" skylake-avx512 ", "skylake-avx512")])
def test_march_setting(monkeypatch, value, want):
    if value is None:
        monkeypatch.delenv(C.MARCH_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(C.MARCH_VARIABLE, value)
    assert C.march() == want
    assert f"-march={want}" in C.flags() and "-ffp-contract=off" in C.flags()


def test_cpu_flags_follow_the_target(monkeypatch):
    """Native code may use this CPU's extensions (the lanes' vector width follows them); generic
    code none beyond the baseline (2 doubles a lane)."""
    from workbench.codegen import lanes

    monkeypatch.setattr(C, "_cpuinfo", lambda: "model name\t: test\nflags\t\t: sse2 avx2 avx512f\n")
    monkeypatch.delenv(C.MARCH_VARIABLE, raising=False)
    assert C.cpu_flags() == {"sse2", "avx2", "avx512f"} and lanes.lane_width() == 8
    monkeypatch.setenv(C.MARCH_VARIABLE, "x86-64")
    assert C.cpu_flags() == frozenset() and lanes.lane_width() == 2


@pytest.mark.parametrize("value", ["-O0", "native -ffast-math", "x86-64;rm", "=native"])
def test_bad_march_is_an_input_error(monkeypatch, value):
    """A value that is not one target word never reaches the compiler's command line."""
    monkeypatch.setenv(C.MARCH_VARIABLE, value)
    with pytest.raises(InputError) as err:
        C.flags()
    assert err.value.key == C.MARCH_VARIABLE


def _special_function() -> ca.Function:
    """Clips, products, a square root and a division: operations the targets compile differently
    (SSE2 or AVX-512 instructions) but must round alike."""
    x = ca.SX.sym("x", 6)
    y = ca.fmax(ca.fmin(x * x[::-1] - 0.3, 2.0), -1.5) / (1.0 + ca.sqrt(ca.fabs(x)))
    return ca.Function("portable_special", [x], [ca.vertcat(y, ca.dot(x, y), ca.exp(x[0]) * ca.log1p(ca.fabs(x[1])))])


def test_generic_target_rounds_as_native_and_interpreted(tmp_path, monkeypatch):
    """``WORKBENCH_JIT_MARCH=x86-64`` and ``native``, and native at -O1 (the test suite's
    ``WORKBENCH_JIT_OPTIMISATION=fast-build``), build three libraries (three keys) whose results
    are the interpreter's bit for bit (no FMA contraction, no fast-math on any), on random and
    special values; a target the compiler refuses is an InputError naming the variable."""
    if C.compiler() is None:
        pytest.skip("no C compiler")
    f = _special_function()
    rng = np.random.default_rng(20)
    inputs = [rng.normal(scale=3.0, size=6) for _ in range(50)]
    inputs += [np.array([0.0, -0.0, np.inf, -np.inf, 1e-310, 2.0]), np.array([np.nan, 1.0, -1.0, 0.5, 1e300, -1e-300])]
    want = [np.asarray(f(v)).ravel() for v in inputs]
    built = {}
    for target, level in (("native", "per-library"), ("x86-64", "per-library"), ("native", "fast-build")):
        monkeypatch.setenv(C.MARCH_VARIABLE, target)
        monkeypatch.setenv(C.OPTIMISATION_VARIABLE, level)  # -O3, and -O1 as the test suite builds
        g = C.jit(f, tmp_path)
        built[target, level] = set(tmp_path.glob("*.so")) - set().union(*built.values())
        for v, w in zip(inputs, want):
            np.testing.assert_array_equal(np.asarray(g(v)).ravel(), w)
    assert all(len(libs) == 1 for libs in built.values()), built
    monkeypatch.setenv(C.MARCH_VARIABLE, "no-such-cpu")
    with pytest.raises(InputError) as err:
        C.jit(f, tmp_path)
    assert err.value.key == C.MARCH_VARIABLE and "no-such-cpu" in str(err.value)
    assert not list(tmp_path.glob(".*.tmp"))


# --------------------------------------------------------------------------- OpenBLAS kernels
@dataclass(frozen=True)
class OpenBLAS:
    """One OpenBLAS library mapped into this process: its file, the kernel family it runs
    (corename) and whether it was built with ``DYNAMIC_ARCH`` (only such a build picks its kernels
    at load time, and only it honours ``OPENBLAS_CORETYPE``).  A fixed-target build -- CasADi bundles
    one, ``libcasadi-tp-openblas.so``, built for ``CORE2`` -- runs the same kernels on every x86-64
    machine, so no second pass is needed for it."""

    path: str
    core: str
    dynamic: bool


def _query(lib, suffix: str) -> str | None:
    for prefix in ("openblas_get_", "scipy_openblas_get_"):
        for tail in ("", "64_"):
            fn = getattr(lib, prefix + suffix + tail, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return None


def openblas_libraries() -> list[OpenBLAS]:
    """Every OpenBLAS mapped in this process after importing numpy and scipy.linalg (numpy and
    scipy each bundle one; others may be loaded by then, CasADi's among them), read from the
    libraries themselves (``openblas_get_corename`` and ``openblas_get_config``, as threadpoolctl
    does)."""
    import numpy  # noqa: F401 - loads numpy's OpenBLAS
    import scipy.linalg  # noqa: F401 - and scipy's

    with open("/proc/self/maps") as fh:
        mapped = {line.split()[-1] for line in fh if len(line.split()) >= 6}
    found = []
    for path in sorted(p for p in mapped if "openblas" in os.path.basename(p).lower() and ".so" in p):
        lib = ctypes.CDLL(path)
        core, config = _query(lib, "corename"), _query(lib, "config")
        if core is not None:
            found.append(OpenBLAS(path, core, "DYNAMIC_ARCH" in (config or "").split()))
    return found


def openblas_cores() -> list[str]:
    """The kernel family of every dynamic-architecture OpenBLAS loaded (see :class:`OpenBLAS`)."""
    return [lib.core for lib in openblas_libraries() if lib.dynamic]


def alternative_kernel() -> str:
    """The kernel family for the second pass: the first of :data:`ALTERNATIVES` this machine does
    not run already."""
    running = {c.lower() for c in openblas_cores()}
    return next(a for a in ALTERNATIVES if a.lower() not in running)


def _cores_in_subprocess(coretype: str | None) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    if coretype:
        env["OPENBLAS_CORETYPE"] = coretype
    code = "from tests.test_portability import openblas_cores; print(','.join(openblas_cores()))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().split(",")


_X86_LINUX = pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64") or not sys.platform.startswith("linux"),
                                reason="OpenBLAS kernel families of x86-64 Linux")


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
@_X86_LINUX
def test_openblas_honours_another_kernel_family():
    """numpy's and scipy's OpenBLAS run the kernel family OPENBLAS_CORETYPE names (the second CI
    pass depends on it), and it is another family than the one this machine picks by itself; if
    this process was started with OPENBLAS_CORETYPE (the second pass), every dynamic-architecture
    OpenBLAS loaded in it runs that family, whatever other tests of this worker loaded before."""
    default = _cores_in_subprocess(None)
    if not default or default == [""]:
        pytest.skip("numpy does not use OpenBLAS here")
    other = next(a for a in ALTERNATIVES if a.lower() not in {c.lower() for c in default})
    assert _cores_in_subprocess(other) == [other] * len(default), (default, other)
    asked = os.environ.get("OPENBLAS_CORETYPE")
    if asked:
        assert {c.lower() for c in openblas_cores()} == {asked.lower()}, openblas_libraries()


@_X86_LINUX
def test_casadis_openblas_is_a_fixed_target_build():
    """The OpenBLAS CasADi bundles (loaded here by its LAPACK-backed linear solver) is a
    fixed-target build: it reports the same kernel family whatever OPENBLAS_CORETYPE says, so the
    second pass cannot move it and need not.  If a CasADi release ships a dynamic build instead,
    this fails, and the second pass's assertion above then covers that library too."""
    A = ca.DM([[4.0, 1.0], [1.0, 3.0]])
    x = ca.solve(A, ca.DM([1.0, 2.0]), "lapackqr")  # loads libcasadi-tp-openblas where CasADi links it
    np.testing.assert_allclose(np.asarray(A @ x).ravel(), [1.0, 2.0], rtol=0, atol=1e-14)
    casadis = [lib for lib in openblas_libraries() if "casadi" in os.path.basename(lib.path).lower()]
    if not casadis:
        pytest.skip("this CasADi build does not map an OpenBLAS of its own")
    assert all(not lib.dynamic for lib in casadis), casadis


# --------------------------------------------------------------------------- interrupting a build
def _proc_table() -> dict[int, tuple[int, int, str, str]]:
    """{pid: (ppid, pgrp, state, comm)} of every process (Linux /proc)."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        table[int(entry)] = (int(fields[1]), int(fields[2]), fields[0], comm)
    return table


def _descendants(root: int, table) -> set[int]:
    out, todo = set(), [root]
    while todo:
        parent = todo.pop()
        for pid, (ppid, *_rest) in table.items():
            if ppid == parent and pid not in out:
                out.add(pid)
                todo.append(pid)
    return out


def _interrupt_during_compile(argv, env, sig, cwd) -> tuple[int, set[int], set[int]]:
    """Start ``argv`` (in a session of its own), wait until one of its descendants is a compiler
    proper (``cc1``, ``as``, ...: a grandchild of the command), send ``sig`` to the command alone,
    and return (its exit code, the descendants seen, the processes left 1 s after the exit among
    them and in their process groups or the command's)."""
    # a session of its own: the groups collected below are never this test runner's
    proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    seen, groups = set(), {proc.pid}
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            table = _proc_table()
            below = _descendants(proc.pid, table)
            compilers = {p for p in below if table[p][3] in ("cc1", "cc1plus", "as", "ld", "collect2", "clang")
                         and table[p][0] != proc.pid}
            if compilers:
                seen |= below
                groups |= {table[p][1] for p in below}
                break
            time.sleep(0.01)
        assert seen, f"no compiler started: {proc.poll()} {proc.stderr.read() if proc.poll() is not None else ''}"
        time.sleep(0.2)
        table = _proc_table()
        seen |= _descendants(proc.pid, table)
        groups |= {table[p][1] for p in seen if p in table}
        proc.send_signal(sig)
        code = proc.wait(timeout=60)
        time.sleep(1.0)
        table = _proc_table()
        left = {p for p, (_, pgrp, state, _) in table.items() if state != "Z" and (p in seen or pgrp in groups)}
        return code, seen, left
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p, (_, pgrp, _, _) in _proc_table().items():  # never leave a compiler behind, even on failure
            if (p in seen or pgrp in groups) and pgrp != os.getpgrp() and p != os.getpid():
                try:
                    os.kill(p, signal.SIGKILL)
                except OSError:
                    pass


def _big_source() -> str:
    """C code that takes -O3 well over ten seconds (the build is interrupted long before)."""
    lines = ["#include <math.h>"]
    for f in range(200):
        lines.append(f"double f{f}(const double* x) {{ double a = x[0];")
        lines += [f"  a = sin(a * {i + 1}.5 + x[{i % 7}]) * cos(a - {f}.25) + a * a / (1.0 + a * a);" for i in range(60)]
        lines.append("  return a; }")
    return "\n".join(lines)


_BUILD = """
import sys
from dataclasses import dataclass
from pathlib import Path
from workbench.codegen.compile import build_library
try:
    build_library(Path(sys.argv[1]).read_text(), "interrupted", folder=Path(sys.argv[2]))
except KeyboardInterrupt:
    sys.exit(130)
"""

_linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="process table of /proc")


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
@_linux
def test_sigint_during_a_build_leaves_no_compiler(tmp_path):
    """build_library interrupted by SIGINT once the compiler proper runs: exit 130 at once, no
    process of the compiler's group left 1 s later, no partial library in the cache folder."""
    if C.compiler() is None:
        pytest.skip("no C compiler")
    src = tmp_path / "big.c"
    src.write_text(_big_source())
    cache = tmp_path / "cache"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code, seen, left = _interrupt_during_compile([sys.executable, "-c", _BUILD, str(src), str(cache)], env,
                                                 signal.SIGINT, ROOT)
    assert code == 130
    assert seen and not left, (seen, left)
    assert not cache.exists() or not [p for p in cache.iterdir() if not p.name.endswith(".lock")]


_CONCURRENT = """
import sys
from pathlib import Path
from workbench.codegen.compile import build_library, build_notices
with build_notices(lambda notice: print("notice", notice.name, file=sys.stderr)):
    print(build_library("double twice(double x) { return 2 * x; }", "concurrent", folder=Path(sys.argv[1])))
"""


@_linux
def test_concurrent_builds_of_one_library_compile_it_once(tmp_path):
    """Three processes that need the same library at the same moment (a map's workers, two test
    workers): the compiler runs once (the lock beside the library) and only that process
    announces the build; the others wait and load the same file.  The compiler is a wrapper that logs each compile and takes 1 s, so the three
    overlap."""
    cc = C.compiler()
    if cc is None:
        pytest.skip("no C compiler")
    log = tmp_path / "compiles.log"
    wrapper = tmp_path / "slowcc"
    wrapper.write_text(f"#!/bin/sh\ncase \"$*\" in *' -o '*) echo compile >> {log}; sleep 1;; esac\n"
                       f"exec {cc} \"$@\"\n")
    wrapper.chmod(0o755)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CC": str(wrapper)}
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", _CONCURRENT, str(cache)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert len({out.strip() for out, _ in outs}) == 1  # one library, the same path for all
    assert log.read_text().split() == ["compile"]
    assert sum(err.count("notice concurrent") for _, err in outs) == 1  # the one that compiles says so
    assert len(list(cache.glob("concurrent-*.so"))) == 1


def test_a_killed_builds_partial_library_is_removed_by_the_next_build(tmp_path):
    """A build killed by SIGKILL leaves its ``.NAME-KEY.so.PID.tmp`` (no cleanup runs); the next
    build of that library, holding its lock, removes it."""
    if C.compiler() is None:
        pytest.skip("no C compiler")
    code = "double thrice(double x) { return 3 * x; }"
    lib = C.library_path(code, "stale", folder=tmp_path)
    tmp_path.mkdir(exist_ok=True)
    stale = tmp_path / f".{lib.name}.999999.tmp"
    stale.write_bytes(b"half a library")
    other = tmp_path / ".someone-else.so.1.tmp"  # another library's: not this build's business
    other.write_bytes(b"")
    assert C.build_library(code, "stale", folder=tmp_path) == lib and lib.is_file()
    assert not stale.exists() and other.exists()


@_linux
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_simulate_jit_leaves_no_compiler(tmp_path, sig):
    """``workbench simulate --jit`` with a cold cache, interrupted while its first library compiles
    (issue 25: 4 compiler processes were still running 2 s after the command's exit): exit 130,
    no compiler process left 1 s later.  Slow: the CLI's start and the step's graph come first."""
    if C.compiler() is None:
        pytest.skip("no C compiler")
    env = {**os.environ, "WORKBENCH_CACHE": str(tmp_path / "cache")}
    argv = [sys.executable, "-m", "workbench", "simulate", "--jit", "--no-plots", "--quiet", "--out",
            str(tmp_path / "run"), "--set", "simulation.t_final=0.5"]
    code, seen, left = _interrupt_during_compile(argv, env, sig, tmp_path)
    assert code == 130
    assert seen and not left, (seen, left)


if __name__ == "__main__":
    if sys.argv[1:] == ["--alternative-kernel"]:
        print(alternative_kernel())
    else:
        print(f"usage: python {Path(__file__).name} --alternative-kernel", file=sys.stderr)
        sys.exit(2)
