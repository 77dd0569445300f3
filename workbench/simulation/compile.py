"""Optional JIT compilation of engine Functions with the machine's C compiler, cached on disk.

``jit(fn)`` generates C code for a ``casadi.Function`` (``Function.generate``), hashes the code
together with the compiler flags and the CPU, compiles it once into a shared library under the
cache folder and loads it with ``casadi.external``.  A second call with the same Function -- in
this process or a later one -- loads the cached library without compiling.

The cache folder is ``$WORKBENCH_CACHE`` if set, else ``$XDG_CACHE_HOME/workbench/jit`` (default
``~/.cache/workbench/jit``).  Without a working C compiler the Function is returned as it is
(interpreted) and :func:`jit` warns once, in one line.
"""

from __future__ import annotations

import hashlib
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import warnings
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from workbench.config.settings import Compile  # noqa: F401 - re-exported

#: flags of every compilation: no -ffast-math (NaN and Inf must survive for the divergence check) and no
#: FMA contraction, so compiled and interpreted runs round alike.  ``-fno-semantic-interposition``: the
#: generated code's helpers (``casadi_sq``, ``casadi_fmax``, ...) are exported symbols, which ``-fPIC``
#: alone calls through the PLT, never inlined; with it they are inlined (the pinv step ran 2.8× faster)
FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-semantic-interposition", "-fPIC", "-shared")

#: fmax/fmin inline, with glibc's results (C99: the other operand when one is NaN; x when x >= y,
#: resp. x <= y, so fmax(+0, -0) = +0 and fmax(-0, +0) = -0, as glibc gives).  Without it every
#: CasADi clip is two calls into libm (tests/core/test_lanes.py checks the results bit for bit
#: against CasADi's interpreted evaluation on special values)
INLINE_MINMAX = r"""
static inline double wb_fmax1(double x, double y) { return (x >= y || y != y) ? x : y; }
static inline double wb_fmin1(double x, double y) { return (x <= y || y != y) ? x : y; }
#define fmax wb_fmax1
#define fmin wb_fmin1
"""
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
    """The CPU's feature flags (e.g. ``avx512f``), as /proc/cpuinfo lists them."""
    flags = next((line for line in _cpuinfo().splitlines() if line.startswith("flags")), "")
    return frozenset(flags.partition(":")[2].split())


@lru_cache(maxsize=1)
def _cpu_tag() -> str:
    """What -march=native depends on: the CPU model and flags."""
    return hashlib.sha256((platform.machine() + _cpuinfo()).encode()).hexdigest()[:16]


_warned = False


def _warn_once(message: str) -> None:
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def jit(fn: ca.Function, folder: Path | None = None) -> ca.Function:
    """``fn`` compiled to machine code (cached on disk), or ``fn`` itself without a compiler.

    Parameters
    ----------
    fn : casadi.Function
        Any Function CasADi can generate C code for (SX, MX, map, mapaccum, ...).
    folder : Path, optional
        Cache folder (default :func:`cache_dir`).
    """
    try:
        return _compiled(fn, folder or cache_dir())
    except CompilerUnavailable as exc:
        _warn_once(f"JIT unavailable ({exc}); running interpreted")
        return fn


def _compiled(fn: ca.Function, folder: Path) -> ca.Function:
    name = fn.name()
    with tempfile.TemporaryDirectory(prefix="workbench-jit-") as tmp:
        src = Path(tmp) / f"{name}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        lib = build_library(src.read_text(), name, folder=folder)
    return ca.external(name, str(lib))


def build_library(code: str, name: str, extra_flags: tuple[str, ...] = (), folder: Path | None = None) -> Path:
    """The shared library of C source ``code`` (:func:`runtime_patched`), compiled once with
    :data:`FLAGS` (+ ``extra_flags``) and cached under ``folder`` (default
    :func:`cache_dir`), keyed by a hash of the code, the flags,
    the compiler and the CPU.  Raises :class:`CompilerUnavailable` without a working compiler."""
    cc = compiler()
    if cc is None:
        raise CompilerUnavailable("no C compiler found (set CC or install gcc)")
    folder = folder or cache_dir()
    flags = (*FLAGS, *extra_flags)
    code = runtime_patched(code)
    key = hashlib.sha256((code + " ".join(flags) + cc + _cpu_tag()).encode()).hexdigest()[:24]
    lib = folder / f"{name}-{key}.so"
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="workbench-cc-") as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(code)
        partial = folder / f".{lib.name}.{os.getpid()}.tmp"
        proc = subprocess.run([cc, *flags, str(src), "-o", str(partial), "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            partial.unlink(missing_ok=True)
            first = (proc.stderr.strip().splitlines() or ["unknown error"])[0]
            raise CompilerUnavailable(f"{Path(cc).name} failed: {first}")
        os.replace(partial, lib)  # atomic: concurrent workers never load a half-written library
    return lib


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

    def __call__(self, *args) -> list[np.ndarray]:
        floats = self._floats
        for i, (view, src) in enumerate(zip(self._views, args)):
            if type(src) is float:
                last = floats[i]
                if last is not None and last == src and math.copysign(1.0, last) == math.copysign(1.0, src):
                    continue
                floats[i] = src
            else:
                floats[i] = None
            try:
                view[...] = src
            except ValueError:  # another layout of the same numbers (e.g. a column, or flat)
                np.copyto(self.ins[i], np.ravel(src, order="F"))
        self._eval()
        return [o.reshape(s, order="F").copy() for o, s in zip(self.outs, self.shapes)]


def describe() -> str:
    """One line: compiler and cache folder (for benchmarks and --version)."""
    return f"compiler {compiler() or 'none'}, flags {' '.join(FLAGS)}, cache {cache_dir()} ({sys.platform})"
