"""Optional JIT compilation of engine Functions with the machine's C compiler, cached on disk.

``jit(fn)`` generates C code for a ``casadi.Function`` (``Function.generate``), compiles it once
into a shared library under the cache folder and loads it with ``casadi.external``.  A second
call with the same Function -- in this process or a later one -- loads the cached library without
compiling.

Settings (environment variables):

``WORKBENCH_CACHE``
    The cache folder; else ``$XDG_CACHE_HOME/workbench/jit`` (default ``~/.cache/workbench/jit``).
``WORKBENCH_JIT_MARCH``
    The target of the generated machine code, passed as ``-march=VALUE`` (:func:`march`).
    Default ``native``: the instructions of this CPU (AVX-512 where it has them).  ``x86-64``
    gives generic code that runs on any x86-64 processor (SSE2 only; what a library built for
    another machine would run), e.g. ``x86-64-v3`` the AVX2 level.  Only the instruction set
    changes: every target compiles without fast-math and without FMA contraction, so each
    rounds as the interpreter does (``.ci/run`` runs the engine's tests with ``x86-64``).
    A value the compiler refuses is an :class:`~workbench.errors.InputError` naming the variable.
``CC``
    The C compiler (else ``cc``, ``gcc`` or ``clang`` on PATH).

The cache key (:func:`cache_key`) is a SHA-256 of the code, the flags (target included), the
compiler's path and its ``--version`` output (read once per process), CasADi's version and, for
``-march=native``, the CPU's model and feature flags: a compiler upgrade, another CasADi or
another target never loads a stale library.  Processes that need the same library at once
compile it once: a lock file beside it (:mod:`.processes`) makes the others wait and load it.
``jit_many(fns, units=...)`` compiles several Functions (one ``CodeGenerator``: what they share
once) and further C units, side by side, into one library.

Each compiler runs in a process group of its own (:mod:`.processes`): when the command is
interrupted (Ctrl-C, SIGTERM -- which the CLI turns into the same ``KeyboardInterrupt``) or the
build fails, the whole group (driver, ``cc1``, ``as``, ``ld``) is killed and reaped before the
exception goes on, and the partial library is removed; nothing keeps compiling after the command
has exited.

Without a working C compiler the Function is returned as it is (interpreted) and :func:`jit`
warns once, in one line.

The library never prints.  A caller that wants to say so before a cold build (the CLI prints
"compiling ... once, about N s; cached in DIR") listens with :func:`build_notices`: the listener
gets a :class:`BuildNotice` (name, size of the C code, estimated seconds, cache folder) right
before the compiler starts, for each library that is not in the cache yet.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import warnings
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Callable, Iterator

import casadi as ca
import numpy as np

from workbench.codegen.processes import build_lock, run_compilers
from workbench.errors import InputError

#: flags of every compilation besides the target (:func:`flags`): no -ffast-math (NaN and Inf must
#: survive for the divergence check) and no FMA contraction, so compiled and interpreted runs round
#: alike.  ``-fno-semantic-interposition``: the generated code's helpers (``casadi_sq``,
#: ``casadi_fmax``, ...) are exported symbols, which ``-fPIC`` alone calls through the PLT, never
#: inlined; with it they are inlined (the pinv step ran 2.8× faster)
BASE_FLAGS = ("-O3", "-ffp-contract=off", "-fno-semantic-interposition", "-fPIC", "-shared")

#: the environment variable of the code's target (``-march=``) and its default
MARCH_VARIABLE = "WORKBENCH_JIT_MARCH"
DEFAULT_MARCH = "native"
_MARCH_VALUE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*\Z")
#: seconds allowed for ``$CC --version``
_VERSION_TIMEOUT = 30.0

def template(name: str) -> str:
    """The C text of ``templates/NAME`` (package data of :mod:`workbench.codegen`), exactly as
    written: each template is spliced into generated code as it is, so its first and last newlines
    are part of it (a template starts with an empty line where it must begin a line of its own)."""
    return resources.files(__package__).joinpath("templates", name).read_text(encoding="ascii")


#: fmax/fmin inline, with glibc's results (C99: the other operand when one is NaN; x when x >= y,
#: resp. x <= y, so fmax(+0, -0) = +0 and fmax(-0, +0) = -0, as glibc gives).  Without it every
#: CasADi clip is two calls into libm (tests/core/test_lanes.py checks the results bit for bit
#: against CasADi's interpreted evaluation on special values)
INLINE_MINMAX = template("inline_minmax.c")
_MATH_H = "#include <math.h>\n"

#: CasADi's dense product ``casadi_mtimes_dense`` (z += x·y) sums each entry of z over k in its
#: innermost loop: one dependent chain of additions at a time, 4 cycles an addition.  With the
#: j and k loops swapped every entry still sums its terms in the same order (the same bits; it is
#: the order of CasADi's interpreted sparse product), but the inner loop runs over independent
#: entries, which the compiler vectorises: the Gram matrix B D Bᵀ of the dual solver at N = 1 200
#: was a 16-chain, 77 000-cycle product
MTIMES_DENSE = ("""      for (j=0; j<nrow_x; ++j) {
        for (k=0; k<ncol_x; ++k) {
          z[j + i*nrow_x] += x[j + k*nrow_x] * y[k + i*ncol_x];""", """      for (k=0; k<ncol_x; ++k) {
        for (j=0; j<nrow_x; ++j) {
          z[j + i*nrow_x] += x[j + k*nrow_x] * y[k + i*ncol_x];""")


def runtime_patched(code: str) -> str:
    """``code`` with :data:`INLINE_MINMAX` after its ``#include <math.h>`` and CasADi's dense
    product in the loop order of :data:`MTIMES_DENSE` (each where present)."""
    if _MATH_H in code:  # after <math.h>, whose own declarations must keep the libm names
        code = code.replace(_MATH_H, _MATH_H + INLINE_MINMAX, 1)
    return code.replace(*MTIMES_DENSE)


class CompilerUnavailable(RuntimeError):
    """No C compiler could build the generated code."""


def march() -> str:
    """The code's target: ``$WORKBENCH_JIT_MARCH`` (default ``native``), checked to be one word
    (letters, digits, ``._+-``; not an option) -- else an InputError naming the variable."""
    value = os.environ.get(MARCH_VARIABLE, "").strip() or DEFAULT_MARCH
    if not _MARCH_VALUE.match(value):
        raise InputError(MARCH_VARIABLE, f"{value!r} is not a -march target (one word such as native, x86-64, "
                                         "x86-64-v3, skylake-avx512)")
    return value


#: environment variable that builds every library with :attr:`Optimisation.FAST_BUILD` (-O1):
#: ``fast-build``; unset (or ``per-library``) leaves each library its own level.  The test suite
#: sets it (tests/conftest.py): its cold builds then take less than half as long, and the numbers
#: are the same bit for bit (tests/test_portability.py compares the two levels)
OPTIMISATION_VARIABLE = "WORKBENCH_JIT_OPTIMISATION"


def build_everything_fast() -> bool:
    """``$WORKBENCH_JIT_OPTIMISATION`` read: True for ``fast-build``, False when unset or
    ``per-library``; any other value is an InputError naming the variable."""
    value = os.environ.get(OPTIMISATION_VARIABLE, "").strip()
    if value not in ("", "per-library", "fast-build"):
        raise InputError(OPTIMISATION_VARIABLE, f"{value!r}: expected fast-build or per-library")
    return value == "fast-build"


def flags(extra_flags: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The flags of a compilation: :data:`BASE_FLAGS`, ``-march=`` :func:`march`, ``extra_flags``
    (and ``-O1`` last under ``WORKBENCH_JIT_OPTIMISATION=fast-build``)."""
    out = (*BASE_FLAGS[:1], f"-march={march()}", *BASE_FLAGS[1:], *extra_flags)
    if build_everything_fast() and [f for f in out if f.startswith("-O")][-1] != "-O1":
        out = (*out, *Optimisation.FAST_BUILD.value)
    return out


def cache_dir() -> Path:
    """The folder that holds compiled libraries."""
    if os.environ.get("WORKBENCH_CACHE"):
        return Path(os.environ["WORKBENCH_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "workbench" / "jit"


@lru_cache(maxsize=1)
def compiler() -> str | None:
    """The C compiler to use (``$CC``, else cc/gcc/clang on PATH), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


@lru_cache(maxsize=8)
def compiler_version(cc: str) -> str:
    """The compiler's ``--version`` output (stdout and stderr, stripped), read once per process and
    compiler; '' if it does not answer (the cache key then still holds the compiler's path)."""
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=_VERSION_TIMEOUT,
                              stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError):
        return ""
    return (proc.stdout + proc.stderr).strip()


@lru_cache(maxsize=1)
def _cpuinfo() -> str:
    """The first processor's ``model name`` and ``flags`` lines of /proc/cpuinfo ('' elsewhere)."""
    text = ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("model name", "flags")):
                    text += line
                if line.strip() == "":
                    break
    except OSError:
        pass
    return text


def cpu_flags() -> frozenset[str]:
    """The feature flags (e.g. ``avx512f``) the compiled code may use: the CPU's, as /proc/cpuinfo
    lists them, for ``-march=native``; none beyond the baseline for any other target (generic code
    is not assumed to have this CPU's extensions; x86-64's SSE2 is in every level).  The lane
    kernels choose their vector width by it (``lanes.lane_width``: 2 doubles on a generic target,
    instead of 8-wide vectors the compiler would have to emulate)."""
    if march() != DEFAULT_MARCH:
        return frozenset()
    line = next((line for line in _cpuinfo().splitlines() if line.startswith("flags")), "")
    return frozenset(line.partition(":")[2].split())


@lru_cache(maxsize=1)
def _cpu_tag() -> str:
    """What -march=native depends on: the CPU model and flags."""
    return hashlib.sha256((platform.machine() + _cpuinfo()).encode()).hexdigest()[:16]


_warned = False


def warn_unavailable(message: str) -> None:
    """Warn that the code runs interpreted (a :class:`RuntimeWarning` naming why) -- once per
    process, whichever caller asks first: :func:`jit` without a working compiler, or
    :func:`workbench.simulation.jit_policy.resolve` where ``AUTO`` would have compiled."""
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(message, RuntimeWarning, stacklevel=3)


class Optimisation(Enum):
    """How hard the C compiler optimises a library: the flag added after :data:`BASE_FLAGS`'s
    ``-O3`` (the last ``-O`` wins).  Neither changes a bit of the results (``-ffp-contract=off``,
    no fast-math: IEEE arithmetic in the order written; tests/core/test_engine.py compares them).

    Measured on the thesis-3.4 dual step (0.53 MB of C, this 2-core machine, gcc 12):

    - ``FAST_CODE`` (-O3): 27 s to compile, 2.5 ms per 500 steps at U = 25;
    - ``FAST_BUILD`` (-O1): 12 s to compile, 2.7 ms (3-8 % slower a step).

    The engine builds the scalar dual step (its row and chunk libraries, where the step's time
    goes to branches and the dual's small loops) with ``FAST_BUILD``, and everything else --
    the pseudo-inverse step, the lane kernels, whose SIMD loops -O1 does not vectorise (2x slower
    there) -- with ``FAST_CODE``."""

    FAST_CODE = ()
    FAST_BUILD = ("-O1",)


@dataclass(frozen=True)
class Unit:
    """One translation unit of a library: C source and the flags it adds to :func:`flags` (e.g.
    its own optimisation).  A library of several units compiles them side by side, one compiler
    each, and links them (:func:`build_units`)."""

    code: str
    extra_flags: tuple[str, ...] = ()
    #: what the unit holds, for the library's name (e.g. ``lanes_dual``)
    name: str = ""


@dataclass(frozen=True)
class Compiled:
    """What :func:`jit_many` gives: the Functions as they run (compiled, or as given without a
    compiler) and the library that holds them and the further units (None: not compiled)."""

    functions: tuple[ca.Function, ...]
    library: Path | None


def jit(fn: ca.Function, folder: Path | None = None, *,
        optimisation: Optimisation = Optimisation.FAST_CODE) -> ca.Function:
    """``fn`` compiled to machine code (cached on disk), or ``fn`` itself without a compiler.

    Parameters
    ----------
    fn : casadi.Function
        Any Function CasADi can generate C code for (SX, MX, map, mapaccum, ...).
    folder : Path, optional
        Cache folder (default :func:`cache_dir`).
    optimisation : Optimisation
        The compiler's optimisation (:class:`Optimisation`; part of the cache key).
    """
    return jit_many([fn], folder, optimisation=optimisation).functions[0]


def jit_many(fns, folder: Path | None = None, *, optimisation: Optimisation = Optimisation.FAST_CODE,
             units: tuple[Unit, ...] = (), name: str | None = None) -> Compiled:
    """The Functions ``fns`` compiled as ONE library, with the C ``units`` linked in: their code
    is generated by one ``CodeGenerator``, so what they share (a step inside its row, the row
    inside its chunk) is emitted and compiled once, and the library is cached or not as a whole.
    Each compiled Function is ``casadi.external(name, library)`` (the names must differ); the
    library is called ``name`` (default: the Functions' and units' names joined by ``+``).
    Without a compiler: ``fns`` as given, one warning, and no library."""
    fns = tuple(fns)
    try:
        lib = family_library(fns, folder, optimisation=optimisation, units=units, name=name)
    except CompilerUnavailable as exc:
        warn_unavailable(f"JIT unavailable ({exc}); running interpreted")
        return Compiled(fns, None)
    return Compiled(tuple(ca.external(f.name(), str(lib)) for f in fns), lib)


def cached_jit(fn: ca.Function, folder: Path | None = None, *,
               optimisation: Optimisation = Optimisation.FAST_CODE) -> ca.Function | None:
    """``fn`` compiled if its library is in the cache already (what :func:`jit` would load), else
    None: nothing is compiled.  Costs the C code's generation (milliseconds: 0.04 s for the
    0.5 MB dual step of thesis-3.4) and a hash.  None without a compiler, too."""
    found = cached_jit_many([fn], folder, optimisation=optimisation)
    return None if found is None else found.functions[0]


def cached_jit_many(fns, folder: Path | None = None, *, optimisation: Optimisation = Optimisation.FAST_CODE,
                    units: tuple[Unit, ...] = (), name: str | None = None) -> Compiled | None:
    """:func:`jit_many`'s library if the cache holds it (nothing is compiled), else None -- also
    without a compiler."""
    fns = tuple(fns)
    try:
        lib = family_library(fns, folder, optimisation=optimisation, units=units, name=name, cached_only=True)
    except CompilerUnavailable:
        return None
    return None if lib is None else Compiled(tuple(ca.external(f.name(), str(lib)) for f in fns), lib)


def family_library(fns, folder: Path | None = None, *, optimisation: Optimisation = Optimisation.FAST_CODE,
                   units: tuple[Unit, ...] = (), name: str | None = None, cached_only: bool = False) -> Path | None:
    """The library of the Functions ``fns`` (one unit, at ``optimisation``) and ``units``, called
    ``name`` (default: theirs joined, ``step+row+chunk200``): built by :func:`build_units` -- or,
    ``cached_only``, its path if the cache holds it, else None.  Raises :class:`CompilerUnavailable`."""
    fns = tuple(fns)
    name = name or "+".join([f.name() for f in fns] + [u.name for u in units])
    parts = ((Unit(_source(fns), optimisation.value),) if fns else ()) + tuple(units)
    if cached_only:
        lib = _target(parts, name, folder)[0]
        return lib if lib.exists() else None
    return build_units(parts, name, folder)


def _source(fns) -> str:
    """The C code CasADi generates for ``fns`` (one ``CodeGenerator``: one file, no header)."""
    with tempfile.TemporaryDirectory(prefix="workbench-jit-") as tmp:
        src = Path(tmp) / f"{fns[0].name()}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        for fn in fns:
            cg.add(fn)
        cg.generate(tmp + os.sep)
        return src.read_text()


def cache_key(code: str, build_flags: tuple[str, ...]) -> str:
    """The cache key of C source ``code`` compiled with ``build_flags`` (:func:`flags`): a SHA-256
    (24 hex digits) of the code, the flags, the compiler's path and ``--version`` output
    (:func:`compiler_version`), CasADi's version and -- when the target is ``native``, whose code
    depends on the CPU -- the CPU's model and feature flags.  Raises :class:`CompilerUnavailable`
    without a compiler."""
    cc = compiler()
    if cc is None:
        raise CompilerUnavailable("no C compiler found (set CC or install gcc)")
    cpu = _cpu_tag() if "-march=native" in build_flags else ""
    parts = (code, " ".join(build_flags), cc, compiler_version(cc), f"casadi {ca.__version__}", cpu)
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:24]


def library_path(code: str, name: str, extra_flags: tuple[str, ...] = (), folder: Path | None = None) -> Path:
    """Where :func:`build_library` keeps the library of ``code`` (it may not exist yet): under
    ``folder`` (default :func:`cache_dir`), named by :func:`cache_key`.  Raises
    :class:`CompilerUnavailable` without a compiler."""
    return _target((Unit(code, extra_flags),), name, folder)[0]


def _target(units: tuple[Unit, ...], name: str, folder: Path | None) -> tuple[Path, list[str], list[tuple]]:
    """(the library's path, each unit's patched code, each unit's build flags) of
    :func:`library_path`, each computed once for :func:`build_units`.  One unit is keyed by
    :func:`cache_key` of its code and flags; several by their codes and flags in order."""
    codes = [runtime_patched(u.code) for u in units]
    unit_flags = [flags(u.extra_flags) for u in units]
    if len(units) == 1:
        key = cache_key(codes[0], unit_flags[0])
    else:
        key = cache_key("\0unit\0".join(codes), tuple(f"{i}:{f}" for i, fl in enumerate(unit_flags) for f in fl))
    return (folder or cache_dir()) / f"{name}-{key}.so", codes, unit_flags


def build_library(code: str, name: str, extra_flags: tuple[str, ...] = (), folder: Path | None = None) -> Path:
    """The shared library of C source ``code`` (:func:`runtime_patched`), compiled once with
    :func:`flags` (+ ``extra_flags``) and cached under ``folder`` (default :func:`cache_dir`) by
    :func:`cache_key`.  Raises :class:`CompilerUnavailable` without a working compiler, and an
    InputError naming ``WORKBENCH_JIT_MARCH`` if the compiler refuses that target."""
    return build_units((Unit(code, extra_flags),), name, folder)


def build_units(units: tuple[Unit, ...], name: str, folder: Path | None = None) -> Path:
    """:func:`build_library` of several translation units: each compiled by a compiler of its own,
    side by side (``-c``, each with its flags), then linked into one library -- one lock, one
    notice, one atomic replace, as for one unit."""
    lib, codes, unit_flags = _target(tuple(units), name, folder)
    if lib.exists():
        return lib
    folder = lib.parent
    folder.mkdir(parents=True, exist_ok=True)
    with build_lock(folder / f".{lib.name}.lock"), tempfile.TemporaryDirectory(prefix="workbench-cc-") as tmp:
        if lib.exists():  # another process built it while this one waited for the lock
            return lib
        levels = [("-O1" in u.extra_flags) for u in units]
        listener = _BUILD_LISTENER.get()  # told by the one process that compiles (a map's two workers: one line)
        if listener is not None:
            sizes = [len(c.encode()) for c in codes]
            listener(BuildNotice(name, sum(sizes), folder, levels[0], measured_rate(folder, levels[0]),
                                 tuple((n, fast, measured_rate(folder, fast)) for n, fast in zip(sizes, levels))
                                 if len(units) > 1 else ()))
        for stale in folder.glob(f".{lib.name}.*.tmp"):  # a build killed (SIGKILL) before its cleanup:
            stale.unlink(missing_ok=True)                # nobody else builds this library while we hold the lock
        partial = folder / f".{lib.name}.{os.getpid()}.tmp"
        try:
            _compile(codes, unit_flags, levels, Path(tmp), partial, folder)
            os.replace(partial, lib)  # atomic: concurrent workers never load a half-written library
        finally:
            partial.unlink(missing_ok=True)
    return lib


def _compile(codes: list[str], unit_flags: list[tuple], levels: list[bool], tmp: Path, out: Path, folder: Path) -> None:
    """Compile the units into the library ``out``: one unit directly; several side by side, then
    linked.  Each unit's seconds a byte are recorded (:func:`record_rate`)."""
    cc = compiler()
    srcs = [tmp / f"unit{i}.c" for i in range(len(codes))]
    for src, code in zip(srcs, codes):
        src.write_text(code)
    if len(codes) == 1:
        argvs = [[cc, *unit_flags[0], str(srcs[0]), "-o", str(out), "-lm"]]
    else:
        objs = [src.with_suffix(".o") for src in srcs]
        argvs = [[cc, *[f for f in fl if f != "-shared"], "-c", str(src), "-o", str(obj)]
                 for fl, src, obj in zip(unit_flags, srcs, objs)]
    for (returncode, stderr, seconds), code, fast in zip(run_compilers(argvs, tmp), codes, levels):
        _check_compiled(cc, returncode, stderr)
        record_rate(folder, fast, seconds / max(1, len(code.encode())))
    if len(codes) > 1:
        (returncode, stderr, _), = run_compilers([[cc, "-shared", "-fPIC", *map(str, objs), "-o", str(out), "-lm"]], tmp)
        _check_compiled(cc, returncode, stderr)


def _check_compiled(cc: str, returncode: int, stderr: str) -> None:
    if returncode != 0:
        first = (stderr.strip().splitlines() or ["unknown error"])[0]
        if march() != DEFAULT_MARCH and ("march" in stderr or "target CPU" in stderr):  # gcc, clang
            raise InputError(MARCH_VARIABLE, f"{Path(cc).name} refuses -march={march()}: {first}")
        raise CompilerUnavailable(f"{Path(cc).name} failed: {first}")


#: seconds of compilation per byte of generated C, for the estimate of :class:`BuildNotice` until
#: this machine has built a library (then :func:`measured_rate`): gcc -O3 with :data:`BASE_FLAGS`
#: took 39-47 µs a byte on the thesis-3.4 pinv libraries (64-92 kB, 2.5-4.4 s each) on the 2-core
#: Intel VM of the early sessions at load 3, and 3-6 µs a byte on the 2-core AMD EPYC of the later
#: ones: an order of magnitude, which is why the estimate is measured where it can be
COMPILE_SECONDS_PER_BYTE = 4.5e-5
#: the same at -O1 (:attr:`Optimisation.FAST_BUILD`): 12 s against 27 s at -O3 on the 0.53 MB dual step
COMPILE_SECONDS_PER_BYTE_O1 = 2.0e-5
#: the file beside the libraries holding the last measured seconds a byte, per optimisation
RATE_FILE = "build-rate.json"


def _rate_key(fast_build: bool) -> str:
    return "O1" if fast_build else "O3"


def measured_rate(folder: Path, fast_build: bool) -> float | None:
    """Seconds of compilation per byte of C that the last build at this optimisation took in
    ``folder`` (:data:`RATE_FILE`), or None if none was recorded (or the file is unreadable: the
    estimate is only a hint, so a damaged file is ignored and rewritten by the next build)."""
    try:
        rate = json.loads((folder / RATE_FILE).read_text()).get(_rate_key(fast_build))
    except (OSError, ValueError, AttributeError):
        return None
    return float(rate) if isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0 else None


def record_rate(folder: Path, fast_build: bool, seconds_per_byte: float) -> None:
    """Keep ``seconds_per_byte`` of the build just done as :func:`measured_rate` (atomic
    replace; best effort: the estimate must never fail a build)."""
    rates = {}
    with contextlib.suppress(OSError, ValueError):
        loaded = json.loads((folder / RATE_FILE).read_text())
        rates = loaded if isinstance(loaded, dict) else {}
    rates[_rate_key(fast_build)] = seconds_per_byte
    partial = folder / f".{RATE_FILE}.{os.getpid()}.tmp"
    with contextlib.suppress(OSError):
        partial.write_text(json.dumps(rates))
        os.replace(partial, folder / RATE_FILE)
    partial.unlink(missing_ok=True)


def _rate(fast_build: bool, measured: float | None) -> float:
    if measured is not None:
        return measured
    return COMPILE_SECONDS_PER_BYTE_O1 if fast_build else COMPILE_SECONDS_PER_BYTE


@dataclass(frozen=True)
class BuildNotice:
    """A library about to be compiled (not in the cache): what :func:`build_notices` listeners get."""

    name: str
    code_bytes: int
    folder: Path
    fast_build: bool = False
    #: seconds a byte measured on this machine's last build at this optimisation (:func:`measured_rate`)
    seconds_per_byte: float | None = None
    #: a library of several units (:func:`build_units`): ``(bytes, fast_build, seconds_per_byte)``
    #: of each, compiled side by side
    units: tuple[tuple[int, bool, float | None], ...] = ()

    @property
    def estimate_s(self) -> float:
        """Rough wall time of the build: the measured :attr:`seconds_per_byte`, else
        :data:`COMPILE_SECONDS_PER_BYTE` (or :data:`COMPILE_SECONDS_PER_BYTE_O1` for a ``FAST_BUILD``);
        for several units, the longest unit's (they compile side by side)."""
        units = self.units or ((self.code_bytes, self.fast_build, self.seconds_per_byte),)
        return max(size * _rate(fast, rate) for size, fast, rate in units)

    def line(self) -> str:
        """``compiling NAME once (SIZE of C), about N s; cached in DIR``."""
        size = f"{self.code_bytes / 1e6:.1f} MB" if self.code_bytes >= 1e6 else f"{self.code_bytes / 1e3:.0f} kB"
        return (f"compiling {self.name} once ({size} of C), about {max(1, round(self.estimate_s))} s; "
                f"cached in {self.folder} (WORKBENCH_CACHE)")


#: the listener of the current context (:func:`build_notices`); a context variable, so threads and
#: nested callers each see their own, and it is unset again when the ``with`` block ends
_BUILD_LISTENER: contextvars.ContextVar[Callable[[BuildNotice], None] | None] = \
    contextvars.ContextVar("workbench_build_listener", default=None)


@contextlib.contextmanager
def build_notices(listener: Callable[[BuildNotice], None]) -> Iterator[None]:
    """Within the block, ``listener(notice)`` is called before each library is compiled (a cache
    miss of :func:`build_library`, hence of :func:`jit`); cached libraries are silent."""
    token = _BUILD_LISTENER.set(listener)
    try:
        yield
    finally:
        _BUILD_LISTENER.reset(token)


class FastCall:
    """A Function called through CasADi's buffer API: numbers in and out of numpy arrays, with no
    DM conversion (the Python overhead of a call is then a few microseconds)."""

    def __init__(self, fn: ca.Function):
        if any(fn.nnz_out(i) != fn.numel_out(i) for i in range(fn.n_out())) or \
                any(fn.nnz_in(i) != fn.numel_in(i) for i in range(fn.n_in())):
            ins = [ca.MX.sym(f"i{i}", fn.size_in(i)) for i in range(fn.n_in())]  # dense in and out
            fn = ca.Function(fn.name() + "_dense", ins, [ca.densify(o) for o in fn.call(ins)])
        self.fn = fn
        self.buf, self._eval = fn.buffer()
        self.ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.shapes = [(fn.size1_out(i), fn.size2_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.ins):
            self.buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outs):
            self.buf.set_res(i, memoryview(a))
        # the input buffers as the Function sees them (column-major; vectors 1-D), so that one
        # assignment per input copies -- or broadcasts a scalar -- without a temporary
        self._views = [a if 1 in fn.size_in(i) else a.reshape(fn.size_in(i), order="F")
                       for i, a in enumerate(self.ins)]
        # the float last broadcast into each input buffer (None: an array was copied): the same
        # float again, bit for bit, is not rewritten (a constant bound or weight: ~0.5 µs each)
        self._floats = [None] * fn.n_in()
        # the output buffers in their shapes (column-major views, made once: a call copies them)
        self._results = [o.reshape(s, order="F") for o, s in zip(self.outs, self.shapes)]

    def __call__(self, *args) -> list[np.ndarray]:
        floats = self._floats
        for i, (view, src) in enumerate(zip(self._views, args)):
            if type(src) is float:
                last = floats[i]  # (None == src is False; the sign matters for a zero only)
                if last == src and (src != 0.0 or math.copysign(1.0, last) == math.copysign(1.0, src)):
                    continue
                floats[i] = src
            else:
                floats[i] = None
            try:
                view[...] = src
            except ValueError:  # another layout of the same numbers (e.g. a column, or flat)
                np.copyto(self.ins[i], np.ravel(src, order="F"))
        self._eval()
        return [r.copy() for r in self._results]


def describe() -> str:
    """One line: compiler and cache folder (for benchmarks and --version)."""
    return f"compiler {compiler() or 'none'}, flags {' '.join(flags())}, cache {cache_dir()} ({sys.platform})"
