"""The dual solver inside the closed-loop step (W⁻¹ baked in): :func:`step_allocators` (stage A
LOOPED with its glue in SX, the full solver, and keep) and :func:`step_stage_a_unrolled`, the
branch-free stage A that the lane kernels vectorise.  The built Functions are cached per
(k, N, W⁻¹, tolerance, iteration counts)."""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from workbench.allocation.dual.loops import Loop, Looped
from workbench.allocation.dual.newton import evaluate
from workbench.allocation.dual.ops import CasadiOps
from workbench.allocation.dual.options import EXTRA_RESIDUAL_WEIGHTS, POLISH_STEPS, DualOptions, Problem, warm_size
from workbench.allocation.dual.solver import dual_allocation, result


def stage_a_looped(k: int, N: int, w_inv: ca.DM, options: DualOptions) -> ca.Function:
    """Stage A ((146) with ν, no best effort) LOOPED, with its glue in SX: an SX prologue (unit rows,
    the first evaluation), the LOOPED iteration Functions (skipped once converged), an SX epilogue
    (u(λ), the result).  Only data moves in MX between them, so it does exactly the SX operations of
    the UNROLLED stage A -- bit for bit, at the cost of the iterations actually made (tested in
    ``tests/core/test_lanes.py``)."""
    S = ca.SX
    B, nu, lo, hi, warm = S.sym("B", k, N), S.sym("nu", k), S.sym("lo", N), S.sym("hi", N), S.sym("warm", warm_size(k))
    Bs, nus, scale = CasadiOps.unit_rows(B, nu, w_inv)[:3]
    gscale = float(ca.mmax(w_inv))
    data = Problem(Bs, Bs.T, lo, hi, w_inv, gscale, k, CasadiOps)
    s0, F0, done0 = evaluate(data, nus, warm[:k], options)
    prologue = ca.Function("stage_a_prologue", [B, nu, lo, hi, warm],
                           ca.cse([Bs, Bs.T, nus, ca.vertcat(warm[:k], s0, F0, 0, done0)]))
    acc = S.sym("acc", 2 * k + N + 2)
    lam, s_ = acc[:k], acc[k : k + N]
    u = CasadiOps.clip(s_ * w_inv, lo, hi)
    r = result(B, nu, lo, hi, u, lam, ca.vertcat(lam, warm[k : 2 * k]), acc[2 * k + N], acc[-1], scale, options,
               CasadiOps)
    epilogue = ca.Function("stage_a_epilogue", [B, nu, lo, hi, warm, acc],
                           ca.cse([r.u, r.warm, r.iterations, r.converged]))
    M = ca.MX
    Bm, num, um, lom, him, warmm = (M.sym("B", k, N), M.sym("nu", k), M.sym("u", N), M.sym("lo", N), M.sym("hi", N),
                                    M.sym("warm", warm_size(k)))
    Bsm, Btm, nusm, accm = prologue(Bm, num, lom, him, warmm)
    accm = Looped(k, N, options, w_inv).chain(False, options.max_iterations)(accm[-1], accm, Bsm, Btm, nusm, lom, him)
    return ca.Function("dual_short", [Bm, num, um, lom, him, warmm], epilogue(Bm, num, lom, him, warmm, accm))


@lru_cache(maxsize=32)
def _step_allocators(k: int, N: int, w_inv_key: bytes, tol: float, short: int, full: int):
    w_inv = ca.DM(np.frombuffer(w_inv_key, dtype=float))
    M = ca.MX
    B, nu, u_in = M.sym("B", k, N), M.sym("nu", k), M.sym("u", N)
    lo, hi, warm = M.sym("lo", N), M.sym("hi", N), M.sym("warm", warm_size(k))
    sig = [B, nu, u_in, lo, hi, warm]
    opts = DualOptions(max_iterations=full, feasibility_tolerance=tol, residual_extra_weights=EXTRA_RESIDUAL_WEIGHTS,
                       residual_polish_steps=POLISH_STEPS)
    r = dual_allocation(B, nu, lo, hi, w_inv, warm, opts, Loop.LOOPED)
    full_fn = ca.Function("dual_full", sig, [r.u, r.warm, r.iterations, r.converged])
    short_fn = stage_a_looped(k, N, w_inv, _stage_a_options(tol, short))
    keep = ca.Function("keep", sig, [u_in, warm, 0, 1])
    return short_fn, full_fn, keep


def _stage_a_options(tol: float, iterations: int) -> DualOptions:
    return DualOptions(max_iterations=iterations, feasibility_tolerance=tol, best_effort=False)


@lru_cache(maxsize=32)
def _stage_a_unrolled(k: int, N: int, w_inv_key: bytes, tol: float, short: int) -> ca.Function:
    w_inv = ca.DM(np.frombuffer(w_inv_key, dtype=float))
    S = ca.SX
    B, nu, u_in = S.sym("B", k, N), S.sym("nu", k), S.sym("u", N)
    lo, hi, warm = S.sym("lo", N), S.sym("hi", N), S.sym("warm", warm_size(k))
    r = dual_allocation(B, nu, lo, hi, w_inv, warm, _stage_a_options(tol, short), Loop.UNROLLED)
    return ca.Function("dual_short_unrolled", [B, nu, u_in, lo, hi, warm],
                       ca.cse([r.u, r.warm, r.iterations, r.converged]))


def step_stage_a_unrolled(k: int, N: int, w_inv, tol: float, short: int) -> ca.Function:
    """Stage A of :func:`step_allocators` UNROLLED: one branch-free SX Function of the same
    signature, equal to the step's LOOPED ``short`` bit for bit (the same SX operations; the
    iterations after convergence frozen instead of skipped, the bisection selected out instead of
    skipped) -- what the lane kernels of :mod:`workbench.codegen.lanes` vectorise."""
    w = np.ascontiguousarray(np.asarray(w_inv, float).reshape(-1))
    return _stage_a_unrolled(int(k), int(N), w.tobytes(), float(tol), int(short))


def step_allocators(k: int, N: int, w_inv, tol: float, short: int, full: int):
    """The dual solver for the closed-loop step (W⁻¹ baked in): ``(short, full, keep)`` Functions of
    one signature ``(B, ν, u, lo, hi, warm) -> (u, warm, iterations, converged)``:

    * ``short``: stage A alone with ``short`` iterations, LOOPED with its glue in SX
      (:func:`stage_a_looped`): converged iterations and full-step bisections skipped, and bit
      for bit the UNROLLED :func:`step_stage_a_unrolled` that the batch kernels vectorise;
    * ``full``: the full solver (best effort included) with ``full`` iterations, LOOPED (MX; run
      only when stage A did not meet (146));
    * ``keep``: u and warm unchanged."""
    w = np.ascontiguousarray(np.asarray(w_inv, float).reshape(-1))
    return _step_allocators(int(k), int(N), w.tobytes(), float(tol), int(short), int(full))
