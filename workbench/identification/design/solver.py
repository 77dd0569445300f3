"""The IPOPT loop of an experiment design and its interrupt handling.

A single experiment of ``duration`` seconds from rest, sampled by a camera at ``rate`` Hz, with a
piecewise-constant input of ``segments`` levels (each held over a whole number of camera frames,
``|U| <= u_max``, zero-order held like the data).  :func:`design_solver` is IPOPT over the levels
(limited-memory Hessian), maximising ``log det`` of the design model's reduced information
(:mod:`.fisher`) under a cap on the predicted correlations (``|corr_ij| <= max_correlation``,
default 0.85, as nonlinear constraints: unconstrained, a D-optimal 15 s servo experiment holds
long constant levels whose ramps fix a1/a2 very precisely but leave corr(a1, a2) at 0.998) and
``|U| >= MIN_LEVEL u_max``.  :func:`design_experiment` runs up to ``starts`` deterministic starts,
stopping at the first that converges to a feasible design.

**Interruption**: SIGINT and SIGTERM (the CLI turns SIGTERM into :class:`KeyboardInterrupt`) stop
IPOPT through CasADi's interrupt check; a start that IPOPT ended with ``User_Requested_Stop`` is
never taken as a result: :func:`design_experiment` raises :class:`KeyboardInterrupt`.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time

import casadi as ca
import numpy as np

from workbench.errors import InputError
from workbench.identification.design.fisher import (baseline_experiments, fisher_function, logdet_chol, predict,
                                                    relative_scale, sym_inv)
from workbench.identification.design.model import MIN_LEVEL
from workbench.identification.design.options import DesignOptions
from workbench.identification.design.results import DesignResult, SolverStatus, StartReport
from workbench.identification.experiments import Schedule
from workbench.identification.simulate import SPECS, nuisance_names
from workbench.interrupts import StopRequest


def _segments(n: int, K: int) -> np.ndarray:
    """Segment of each sample: ``floor(k K / (n - 1))`` (the last sample repeats the last level)."""
    return np.minimum((np.arange(n) * K) // (n - 1), K - 1)


def design_solver(opts: DesignOptions, seg: np.ndarray):
    """IPOPT over the levels ``x[i + nu j] = L[i, j]`` (input ``i``, segment ``j``): minimise
    ``-log det`` of the design model's reduced information subject to the correlation cap and
    ``|L| >= MIN_LEVEL u_max``."""
    spec = SPECS[opts.model]
    n, K, nu, k = opts.samples, opts.segments, spec.nu, spec.np
    p = opts.prior_vector
    Lv = ca.MX.sym("L", nu * K)
    L = ca.reshape(Lv, nu, K)
    U = L[:, [int(j) for j in seg]]                 # the held level of each sample (no K x n matrix)
    q = np.zeros(len(nuisance_names(opts.model, opts.output)))
    F = fisher_function(opts, n)(U, p, q)
    D = ca.DM(np.r_[relative_scale(p), np.ones(q.size)])
    Fs = ca.diag(D) @ F @ ca.diag(D)
    Fpp, Fpq, Fqq = Fs[:k, :k], Fs[:k, k:], Fs[k:, k:]
    R = Fpp - Fpq @ sym_inv(Fqq, q.size) @ Fpq.T if q.size else Fpp
    obj = -logdet_chol(R, k)
    C = sym_inv(R, k)
    rho2 = opts.max_correlation ** 2
    g = ca.vertcat(*[C[i, j] ** 2 / (C[i, i] * C[j, j]) - rho2 for i in range(k) for j in range(i + 1, k)],
                   MIN_LEVEL ** 2 - (Lv / opts.u_max) ** 2)
    return ca.nlpsol("design", "ipopt", {"x": Lv, "f": obj, "g": g},
                     {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                      "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": opts.max_iter,
                      "ipopt.tol": 1e-6, "show_eval_warnings": False, "expand": True})


#: what CasADi writes on Python's stderr when an interrupt ends IPOPT (the stop is reported once,
#: by the caller: the CLI's one line)
_CASADI_INTERRUPT_WARNING = 'WARNING("KeyboardInterruptException")'


@contextlib.contextmanager
def _without_casadis_interrupt_warning():
    """CasADi's output during the block (it writes through Python's ``sys.stderr``) passed on
    after it, less its warning line about the interrupt."""
    buffer = io.StringIO()
    try:
        with contextlib.redirect_stderr(buffer):
            yield
    finally:
        kept = [ln for ln in buffer.getvalue().splitlines(keepends=True) if _CASADI_INTERRUPT_WARNING not in ln]
        sys.stderr.write("".join(kept))


def design_experiment(opts: DesignOptions, progress=None) -> DesignResult:
    """See :func:`_design`.  SIGINT and SIGTERM raise :class:`KeyboardInterrupt` while it runs,
    even outside the CLI (:class:`workbench.interrupts.StopRequest`): CasADi ends IPOPT
    *normally* on the exception and swallows it, so the request's record is how an interrupted
    start is told from a finished one.

    ``progress(done, total, note)``, if given, is called as each IPOPT start begins and ends
    (``total`` = ``opts.starts``; the run stops at the first start that converges)."""
    with StopRequest().installed() as stop:
        result = _design(opts, stop, progress)
    if stop.requested:
        raise KeyboardInterrupt
    return result


def _design(opts: DesignOptions, stop: StopRequest, progress=None) -> DesignResult:
    """Maximise log det of the parameters' Fisher information over the input levels.

    Starts run in order until one converges (:class:`SolverStatus`) to a feasible design; if none
    does, the feasible end with the largest ``log det`` is kept and the result carries a
    ``solver_not_converged`` warning.  A start IPOPT ended because of SIGINT/SIGTERM raises
    :class:`KeyboardInterrupt` (an interrupted optimisation is never a result)."""
    spec = SPECS[opts.model]
    n, K, nu = opts.samples, opts.segments, spec.nu
    seg = _segments(n, K)
    solver = design_solver(opts, seg)
    reports, xs = [], []
    for s in range(opts.starts):
        if progress is not None:
            progress(s, opts.starts, f"IPOPT start {s + 1} of at most {opts.starts}")
        t0 = time.perf_counter()
        with _without_casadis_interrupt_warning():
            sol = solver(x0=_start(nu, K, opts.u_max, s), lbx=-opts.u_max, ubx=opts.u_max, lbg=-np.inf, ubg=0)
        stats = solver.stats()
        ipopt_status = str(stats.get("return_status", ""))
        status = SolverStatus.from_ipopt(ipopt_status)
        if stop.requested or status is SolverStatus.INTERRUPTED:
            raise KeyboardInterrupt   # never a result
        f = float(sol["f"])
        rep = StartReport(s, status, ipopt_status, int(stats.get("iter_count", 0)), -f if math.isfinite(f) else -math.inf,
                          float(np.max(np.asarray(sol["g"]), initial=-1.0)), time.perf_counter() - t0)
        reports.append(rep)
        xs.append(np.asarray(sol["x"]).ravel())
        if rep.status.converged and rep.feasible and math.isfinite(rep.log_det):
            break
    if progress is not None:
        progress(opts.starts, opts.starts, f"{len(reports)} start(s) run")
    usable = [i for i, r in enumerate(reports) if r.feasible and math.isfinite(r.log_det)]
    if not usable:
        raise InputError("max_correlation", f"no schedule of {K} segments found with every |correlation| <= "
                         f"{opts.max_correlation:g} at these prior parameters; allow more segments or a larger "
                         f"max_correlation")
    converged = [i for i in usable if reports[i].status.converged]
    chosen = converged[0] if converged else max(usable, key=lambda i: reports[i].log_det)
    levels = np.clip(xs[chosen].reshape((nu, K), order="F").T, -opts.u_max, opts.u_max)
    bounds = np.r_[[np.flatnonzero(seg == j)[0] for j in range(K)], n - 1] / opts.rate
    sched = Schedule("design", opts.model, tuple(map(float, bounds)), tuple(tuple(map(float, r)) for r in levels))
    pred = predict(opts, [(sched, opts.duration)])
    base = baseline_experiments(opts)
    return DesignResult(sched, pred, predict(opts, base), tuple(e for e, _ in base), opts, tuple(reports), chosen)


def _start(nu: int, K: int, u_max: float, s: int) -> np.ndarray:
    """Deterministic multi-level starts: alternating signs with several amplitudes."""
    amps = np.array([1.0, -0.35, 0.6, -0.8, 0.2, -0.5])
    j = np.arange(K)
    rows = []
    for i in range(nu):
        a = np.roll(amps, s + 2 * i)[j % amps.size] * (1 if (s + i) % 2 == 0 else -1)
        rows.append(0.9 * u_max * a)
    return np.column_stack(rows).T.ravel(order="F")
