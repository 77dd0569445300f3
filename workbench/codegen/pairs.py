"""The pair kernel of large swarms: u^in (91) and the closest pair in one compiled C Function.

``pairs(x (n × M), params, lists (M·K)) -> (u_in (n × M), closest [d_min, i, j])``, over Verlet
neighbour lists of K slots an agent (``K > 0``) or over all pairs (``K == 0``).  The loops over
agents and slots are C (``templates/pairs.c``); the pair law -- the family's ``g_a - g_r`` of (92)
with its mask, :func:`workbench.models.interaction.pair_law` -- is generated from its SX Function
by :func:`~workbench.codegen.lanes.vector_c` and acts on W slots at once (the lane width of the
JIT target: 4 doubles with AVX2).  The C does not grow with M: a cold build takes about a second.

It is the compiled form of two MX expressions, which stay the interpreted form (no compiler,
``--no-jit``) and the kernel's reference in the tests:
:func:`~workbench.models.interaction.internal_inputs_neighbours` (or ``_all_pairs``) and
:func:`~workbench.simulation.separation.closest_pair_neighbours` (or ``_all_mx``).  The closest
pair is theirs exactly (the same squared distances, compared in the same order); u^in sums each
agent's slots in W partial sums instead of one, a difference of rounding only (1e-15 relative).

Why one Function: the step uses u^in at its starting state three times (the controller, RK4's
first stage, and the closest approach of the log, :mod:`~workbench.simulation.separation`); the
step's MX graph holds one call for all three (common subexpressions,
:meth:`StepBuilder.fused <workbench.simulation.step.StepBuilder.fused>`).
"""

from __future__ import annotations


import casadi as ca

from workbench.codegen.compile import CompilerUnavailable, Unit, family_library, template, warn_unavailable
from workbench.codegen.lanes import LANE_FLAGS, lane_width, vector_c

#: the exported name of the kernel in its library (``templates/pairs.c``)
NAME = "pairs"


def source(law: ca.Function, n: int, M: int, K: int) -> Unit:
    """The C unit of the kernel for ``M`` agents in ``n`` dimensions, ``K`` list slots an agent
    (0: all pairs) and the pair law ``law`` (``(r², params) -> factor``, SX, its cut-off in it)."""
    defines = {"WB_W": lane_width(), "NDIM": n, "NAG": M, "NSLOT": K, "NPAR": law.numel_in(1)}
    code = ("".join(f"#define {k} {v}\n" for k, v in defines.items()) + template("prelude.c")
            + vector_c(law, "wb_law") + template("pairs.c"))
    return Unit(code, LANE_FLAGS, NAME)


def kernel(law: ca.Function, n: int, M: int, K: int, *, cached_only: bool = False) -> tuple[ca.Function, Unit] | None:
    """The compiled kernel (built once, then from the cache) and its C unit -- which a library
    compiled from Functions that call the kernel links in (their generated C calls it by
    :data:`NAME`) -- or None: without a compiler (one warning), or with ``cached_only`` when the
    cache does not hold it."""
    unit = source(law, n, M, K)
    try:  # the one library builder (and cache lookup) of codegen.compile, with this unit only
        lib = family_library((), units=(unit,), name=f"pairs_{'all' if K == 0 else 'lists'}_{M}",
                             cached_only=cached_only)
    except CompilerUnavailable as exc:
        if not cached_only:
            warn_unavailable(f"JIT unavailable ({exc}); running interpreted")
        return None
    if lib is None:
        return None
    return ca.external(NAME, str(lib)), unit


__all__ = ["NAME", "kernel", "source"]
