"""Sizes refused up front: a run whose arrays cannot fit in memory is an input error, with the
estimate, before anything is built or computed.

The estimate counts what a run keeps (see :class:`~workbench.results.SimulationResult`): per
output row the state (2nM), the inputs (nM) and about 2n + 8 output signals; per integration step
the allocation log (about 6 numbers); and, when written, ``agents.csv`` as text (about 16 bytes a
number).  It is an estimate to refuse the impossible, not a budget.

:func:`check_swarm_memory` adds what is built before the first step, from M, n, the interaction
(all pairs or neighbour lists) and the allocation (:func:`swarm_memory_parts`), calibrated on
measured peaks (RSS, this machine, ``t_final = 0.002`` to ``0.01``).  All pairs: M = 1000 / 2000 /
3000 in 2-D: 0.47 / 1.36 / 2.50 GB, quadratic in M, when the kernel (91) and the closest-pair search
were M × M matrix expressions (about 12n + 8 temporaries); since issue 24 they are per-agent scans
(no M × M temporaries) and the all-pairs estimate over-counts (kept: it refuses only what the O(M²)
work per step would make impractical anyway).  Neighbour lists (``swarm-1000`` scaled
at its density, K = 96): M = 5000 / 10 000 / 20 000: 0.50 / 0.85 / 1.55 GB, linear in M (about
70 kB an agent: the lists, the gathered neighbour states and CasADi's work vectors).  The
weighting W of (144) is kept as its diagonal (N numbers, :class:`~workbench.simulation.engine.Engine`);
only the reference solvers (qpOASES, IPOPT) build it and their dense QP as N × N matrices (N = nM),
and a full M × M weighting is kept, expanded and inverted.  The budget is :data:`MEMORY_LIMIT_BYTES`
(4 GiB), or the environment variable ``WORKBENCH_MAX_MEMORY_BYTES`` (bytes, or with a K/M/G/T
suffix: ``16G``).
"""

from __future__ import annotations

import os
import re

from workbench.errors import InputError

#: memory a run may need, by this estimate (default; see :func:`memory_limit`)
MEMORY_LIMIT_BYTES = 4 * 1024**3
#: environment variable overriding :data:`MEMORY_LIMIT_BYTES`
MEMORY_ENV = "WORKBENCH_MAX_MEMORY_BYTES"
#: the interpreter, NumPy and CasADi before a run builds anything (measured: about 0.1-0.2 GB)
_BASELINE_BYTES = 300 * 1024**2
#: the largest finite input bound |u| accepted (``allocation.u_max``, ``u_min``,
#: ``u_max_transient``, ``--u-max``): the thesis's bounds are at most 100 (Table 13: 25; Fig. 14);
#: a bound of 10⁶ already never binds for its swarms, and larger ones only lose precision in (146)
MAX_INPUT_BOUND = 1e6
_FLOAT = 8
_STEP_LOG = 6
_CSV_BYTES_PER_NUMBER = 16
#: bytes per neighbour slot and coordinate-sized field, calibrated (module docstring: 70 kB an agent at K = 96, n = 2)
_NEIGHBOUR_SLOT_BYTES = 92


def run_memory_bytes(n_steps: int, output_every: int, M: int, n: int) -> int:
    """Estimated bytes kept by one closed-loop run (arrays and the written agents.csv)."""
    rows = n_steps // output_every + 1
    per_row = 3 * n * M + 2 * n + 8
    arrays = _FLOAT * (rows * per_row + n_steps * _STEP_LOG)
    csv_text = _CSV_BYTES_PER_NUMBER * rows * M * (2 + 3 * n)
    return arrays + csv_text


def _human(nbytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if nbytes < 1024 or unit == "TiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    return f"{nbytes:.3g} TiB"  # pragma: no cover


def memory_limit() -> int:
    """The memory budget in force: ``WORKBENCH_MAX_MEMORY_BYTES`` if set (a positive number of
    bytes, optionally with a binary suffix K, M, G or T, e.g. ``16G``), else
    :data:`MEMORY_LIMIT_BYTES`."""
    text = os.environ.get(MEMORY_ENV, "").strip()
    if not text:
        return MEMORY_LIMIT_BYTES
    match = re.fullmatch(r"(\d+(?:\.\d*)?)\s*([KMGT]?)(?:i?B)?", text, flags=re.IGNORECASE)
    if match is None:
        raise InputError(MEMORY_ENV, f"expected a number of bytes (e.g. 4294967296 or 16G), got {text!r}")
    value = float(match.group(1)) * 1024 ** " KMGT".index(match.group(2).upper() or " ")
    if not 1 <= value < 2**63:
        raise InputError(MEMORY_ENV, f"expected a number of bytes >= 1, got {text!r}")
    return int(value)


def swarm_memory_parts(M: int, n: int, *, all_pairs: bool, neighbours: int | None, reference_qp: bool,
                       full_weights: bool) -> dict[str, int]:
    """Estimated bytes of the largest arrays an energetic swarm (Ch. 3, and the swarm under a
    wmr-swarm) builds before its first step, by what builds them (see the module docstring).

    ``all_pairs``: u^in (91) over all pairs as matrix expressions (M ≥ 40 without a cut-off);
    ``neighbours``: the capacity K of the neighbour lists (with a cut-off), else None;
    ``reference_qp``: (146) by qpOASES or IPOPT (dense N × N QP); ``full_weights``: W given as an
    M × M matrix (kept, expanded to N × N and inverted)."""
    N = n * M
    parts = {}
    if all_pairs:
        parts["the all-pairs interaction (91) and closest-pair search, M x M"] = _FLOAT * (12 * n + 8) * M * M
    if neighbours is not None:
        parts["the neighbour-list interaction (91) and closest-pair search, linear in M"] = \
            _NEIGHBOUR_SLOT_BYTES * M * neighbours * (2 * n + 4)
    if reference_qp:
        parts["the dense QP of (146) and W (qpOASES/IPOPT), N x N"] = 5 * _FLOAT * N * N
    if full_weights:
        parts["the full weighting matrix W (expanded and inverted)"] = 3 * _FLOAT * N * N
    return parts


def check_swarm_memory(parts: dict[str, int], run_bytes: int, M: int, n: int, key: str = "agents.count") -> None:
    """InputError naming ``key`` (what sets M) when the build (``parts``), the run's arrays
    (``run_bytes``, :func:`run_memory_bytes`) and the baseline exceed :func:`memory_limit`; the
    message gives the estimate and its largest part."""
    limit = memory_limit()
    need = _BASELINE_BYTES + run_bytes + sum(parts.values())
    if need <= limit:
        return
    what, size = max(parts.items(), key=lambda kv: kv[1])
    raise InputError(key, f"a swarm of M = {M} agents in {n}-D needs about {_human(need)} by estimate (largest: "
                          f"{what}, {_human(size)}), over the memory budget of {_human(limit)}; use fewer agents "
                          f"(or set {MEMORY_ENV} to raise the budget)")


def check_run_size(sim, M: int, n: int) -> None:
    """InputError naming ``simulation.t_final`` or ``simulation.output_every`` if too large."""
    need = run_memory_bytes(sim.n_steps, sim.output_every, M, n)
    if need <= memory_limit():
        return
    rows = sim.n_steps // sim.output_every + 1
    step_part = _FLOAT * sim.n_steps * _STEP_LOG
    key = "simulation.t_final" if step_part > need / 2 else "simulation.output_every"
    raise InputError(key, f"{sim.n_steps} steps with {rows} output rows of {M} agents need about "
                          f"{_human(need)} (limit {_human(memory_limit())}, {MEMORY_ENV}); shorten t_final or "
                          "raise dt or output_every")
