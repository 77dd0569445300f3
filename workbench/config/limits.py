"""Sizes refused up front: a run whose arrays cannot fit in memory is an input error, with the
estimate, before anything is built or computed.

The estimate counts what a run keeps (see :class:`~workbench.results.SimulationResult`): per
output row the state (2nM), the inputs (nM) and about 2n + 8 output signals; per integration step
the allocation log (about 6 numbers); and, when written, ``agents.csv`` as text (about 16 bytes a
number).  It is an estimate to refuse the impossible, not a budget.
"""

from __future__ import annotations

from workbench.errors import InputError

#: memory a run may need, by this estimate
MEMORY_LIMIT_BYTES = 4 * 1024**3
_FLOAT = 8
_STEP_LOG = 6
_CSV_BYTES_PER_NUMBER = 16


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


def check_run_size(sim, M: int, n: int) -> None:
    """InputError naming ``simulation.t_final`` or ``simulation.output_every`` if too large."""
    need = run_memory_bytes(sim.n_steps, sim.output_every, M, n)
    if need <= MEMORY_LIMIT_BYTES:
        return
    rows = sim.n_steps // sim.output_every + 1
    step_part = _FLOAT * sim.n_steps * _STEP_LOG
    key = "simulation.t_final" if step_part > need / 2 else "simulation.output_every"
    raise InputError(key, f"{sim.n_steps} steps with {rows} output rows of {M} agents need about "
                          f"{_human(need)} (limit {_human(MEMORY_LIMIT_BYTES)}); shorten t_final or "
                          "raise dt or output_every")
