"""The three backends of the dual solver (:class:`Loop`): how the Newton iterations
(:func:`~workbench.allocation.dual.newton.newton_step`) and the best effort's blocks enter the
graph.  Each runner has the same four methods: ``newton`` (up to n iterations of one stage),
``unless`` (a block not run when a condition holds), ``repeat`` (a block up to n times, until it
says done) and ``known`` (a condition whose value Python may branch on now)."""

from __future__ import annotations

from enum import Enum

import casadi as ca
import numpy as np

from workbench.allocation.dual.newton import direction, evaluate, full_step, kept, newton_step, searched
from workbench.allocation.dual.ops import CasadiOps
from workbench.allocation.dual.options import DualOptions, FullStepTest, Problem


class Loop(str, Enum):
    """How the Newton iterations of :func:`dual_allocation` enter the graph (the same iteration,
    :func:`newton_step`, and the same stages either way; the answers agree to rounding).

    - ``UNROLLED``: every iteration inlined, frozen with ``if_else`` once converged.  Plain
      expressions: works on SX, MX and DM and can be ``expand()``ed and ``map``ped, but the graph
      grows with the iteration count and (on SX) with N, and every iteration is always computed.
    - ``LOOPED``: one iteration is a Function (SX pieces up to ``options.sx_iteration_max`` variables,
      else MX; the line search behind a short-circuit ``if_else``); the iterations are nested
      ``Function.if_else`` calls (:meth:`Looped.chain`), so that once converged the remaining ones
      are skipped in one test, and stages B and C are skipped when stage A meets (146).  MX only; the graph size does not depend on N or on
      the iteration counts' cost, so it compiles in seconds (:func:`dual_function` with JIT).
    - ``NUMPY``: the same functions on numpy arrays (the products through BLAS), a Python loop that
      stops at convergence, the bisection run only when the full step fails, and stages B and C
      only when stage A does not meet (146).  For large N, where per-element speed decides.
    """

    UNROLLED = "unrolled"
    LOOPED = "looped"
    NUMPY = "numpy"


class Unrolled:
    """Every iteration inlined (:attr:`Loop.UNROLLED`)."""

    def newton(self, data: Problem, target, lam, n: int, options: DualOptions, eps=None, centre=None):
        """n frozen-after-convergence iterations: (λ, u(λ), iterations before convergence, converged)."""
        o = data.ops
        s, F, done = evaluate(data, target, lam, options, eps, centre)
        count = 0
        for _ in range(n):
            lam1, s1, F1, done1 = newton_step(data, target, lam, s, F, options, eps, centre)
            lam, s, F = o.if_else(done, lam, lam1), o.if_else(done, s, s1), o.if_else(done, F, F1)
            count = count + (1 - done)
            done = o.logic_or(done, done1)
        z = s * data.w_inv if centre is None else centre + s * data.w_inv
        return lam, o.clip(z, data.lower, data.upper), count, done

    def unless(self, skip, block, *args):
        """``block(*args)``, always evaluated (the caller selects its result with ``if_else``)."""
        return block(*args)

    def known(self, condition) -> bool:
        """False: an expression is never known while the graph is built."""
        return False

    def repeat(self, block, n: int, done, state: tuple, params: tuple) -> tuple:
        """Up to n ``block(*state, *params) -> (*state, done)``, the state frozen once done."""
        o = CasadiOps
        for _ in range(n):
            *new, done_next = block(*state, *params)
            state = tuple(o.if_else(done, a, b) for a, b in zip(state, new))
            done = o.logic_or(done, done_next)
        return state


class Numeric:
    """Numbers in Python, stopping at convergence (:attr:`Loop.NUMPY`)."""

    def __init__(self, k: int, N: int):
        self.k, self.N = k, N

    def newton(self, data: Problem, target, lam, n: int, options: DualOptions, eps=None, centre=None):
        """At most n iterations: (λ, u(λ), iterations made, converged)."""
        s, F, done = evaluate(data, target, lam, options, eps, centre)
        count = 0
        while count < n and not done:
            lam, s, F, done = newton_step(data, target, lam, s, F, options, eps, centre, short_circuit=True)
            count += 1
        o = data.ops
        z = o.scaled(s, data.w_inv) if centre is None else centre + o.scaled(s, data.w_inv)
        return lam, o.clip(z, data.lower, data.upper), count, bool(done)

    def unless(self, skip, block, *args):
        """``block(*args)`` unless ``skip`` (zeros then, as :meth:`Looped.unless`)."""
        if skip:
            return np.zeros(self.N), np.zeros(self.k), np.zeros(self.k), 0, True
        return block(*args)

    def known(self, condition) -> bool:
        """The condition itself, a number: the caller may stop early on it."""
        return bool(condition)

    def repeat(self, block, n: int, done, state: tuple, params: tuple) -> tuple:
        """Up to n ``block(*state, *params) -> (*state, done)``, stopping once done."""
        for _ in range(n):
            if done:
                break
            *state, done = block(*state, *params)
        return tuple(state)


def signature(args) -> tuple:
    """The shapes and sparsities of MX arguments: with the block, what a built Function is cached by."""
    return tuple((a.size1(), a.size2(), a.sparsity().hash()) for a in args)


class Looped:
    """One iteration Function, called per iteration and skipped once converged (:attr:`Loop.LOOPED`).

    ``w_inv`` given (a DM) is baked into the iteration Functions (the closed-loop step, whose
    weights are fixed); None makes it an input.
    """

    def __init__(self, k: int, N: int, options: DualOptions, w_inv=None):
        self.k, self.N, self.options, self.w_inv = k, N, options, w_inv
        self._steps, self._chains, self._unless = {}, {}, {}

    def chain(self, proximal: bool, n: int) -> ca.Function:
        """``(done, acc, B, Bᵀ, target, lo, hi[, w⁻¹][, centre, ε]) -> acc``, acc = [λ; s; F; count;
        done]: up to n Newton steps, each made unless ``done`` -- as nested Functions, iteration j
        calling iteration j + 1 (``Function.if_else``), so that once converged the rest is skipped
        in one test instead of n tests and copies of acc (the same steps and the same numbers)."""
        if (proximal, n) not in self._chains:
            step = self._step(proximal)
            mx = [ca.MX.sym(f"in{j}", step.sparsity_in(j)) for j in range(step.n_in())]
            keep = ca.Function(step.name() + "_done", mx, [mx[0]])
            rest = None
            for j in range(n, 0, -1):  # built from the last iteration back
                acc = step(*mx)
                out = acc if rest is None else rest(acc[-1], acc, *mx[1:])
                run = ca.Function(f"{step.name()}_{j}", mx, [out])
                rest = ca.Function.if_else(f"{step.name()}_{j}_unless_done", keep, run)
            self._chains[(proximal, n)] = rest
        return self._chains[(proximal, n)]

    def _step(self, proximal: bool) -> ca.Function:
        """``(acc, B, Bᵀ, target, lo, hi[, w⁻¹][, centre, ε]) -> acc``: one Newton step."""
        if proximal in self._steps:
            return self._steps[proximal]
        k, N = self.k, self.N
        S = ca.SX if N <= self.options.sx_iteration_max else ca.MX
        acc = S.sym("acc", 2 * k + N + 2)
        B, Bt, target = S.sym("B", k, N), S.sym("Bt", N, k), S.sym("target", k)
        lo, hi = S.sym("lo", N), S.sym("hi", N)
        ins = [acc, B, Bt, target, lo, hi]
        if self.w_inv is None:
            w_inv = S.sym("w_inv", N)
            ins.append(w_inv)
            gscale = ca.mmax(w_inv)
        else:
            w_inv = self.w_inv
            gscale = float(ca.mmax(w_inv))
        centre = eps = None
        if proximal:
            centre, eps = S.sym("centre", N), S.sym("eps", k)
            ins += [centre, eps]
        # SX reads B alone (Bᵀ is the same numbers: a second input would only add loads); MX takes
        # the transpose formed once outside the iterations
        data = Problem(B, B.T if S is ca.SX else Bt, lo, hi, w_inv, gscale, k, CasadiOps)
        lam, s, F, count = acc[:k], acc[k : k + N], acc[k + N : 2 * k + N], acc[2 * k + N]
        name = "dual_prox_iteration" if proximal else "dual_iteration"
        self._steps[proximal] = self.split_step(S, name, ins, data, target, lam, s, F, count, eps, centre)
        return self._steps[proximal]

    def split_step(self, S, name, ins, data: Problem, target, lam, s, F, count, eps, centre) -> ca.Function:
        """:func:`newton_step` as an MX Function of pieces built from ``S`` (SX: cheap scalar
        instructions; MX: vector operations), so that the line search is skipped when the full
        step passes: the direction and the test (:func:`direction`, :func:`full_step`), then
        ``Function.if_else``: :func:`kept` or :func:`searched`, from the same inputs."""
        k, N, opts = self.k, self.N, self.options
        d = direction(data, target, s, F, opts, eps, centre)
        accept, aux = full_step(data, target, lam, s, d, F, opts, eps, centre)
        aux = ca.vertcat(*aux) if isinstance(aux, tuple) else aux
        pre = ca.Function(name + "direction", ins, [d, aux, accept])
        d_in, aux_in = S.sym("d", k), S.sym("aux", aux.sparsity())
        if opts.full_step_test is FullStepTest.EVALUATED:
            aux_t = (aux_in[:k], aux_in[k : k + N], aux_in[k + N : 2 * k + N], aux_in[2 * k + N])
        else:
            aux_t = aux_in
        branches = []
        for label, (lam1, s1, F1, done1) in [
                ("full_step", kept(data, target, lam, d_in, aux_t, opts, eps, centre)),
                ("_line_search", searched(data, target, lam, s, d_in, aux_t, opts, eps, centre))]:
            branches.append(ca.Function(name + label, ins + [d_in, aux_in],
                                        [ca.vertcat(lam1, s1, F1, count + 1, done1)]))
        choose = ca.Function.if_else(name + "_step", *branches)
        mx = [ca.MX.sym(f"in{j}", i.sparsity()) for j, i in enumerate(ins)]
        dM, auxM, acceptM = pre(*mx)
        return ca.Function(name, mx, [choose(acceptM, *mx, dM, auxM)])

    def newton(self, data: Problem, target, lam, n: int, options: DualOptions, eps=None, centre=None):
        """n iterations, each skipped once converged: (λ, u(λ), iterations before convergence, converged)."""
        k, N = self.k, self.N
        s, F, done = evaluate(data, target, lam, options, eps, centre)
        acc = ca.vertcat(lam, s, F, 0, done)
        params = [data.B, data.Bt, target, data.lower, data.upper]
        params += [data.w_inv] if self.w_inv is None else []
        params += [] if eps is None else [centre, eps]
        acc = self.chain(eps is not None, n)(acc[-1], acc, *params)
        lam, s = acc[:k], acc[k : k + N]
        z = s * data.w_inv if centre is None else centre + s * data.w_inv
        return lam, CasadiOps.clip(z, data.lower, data.upper), acc[2 * k + N], acc[-1]

    def repeat(self, block, n: int, done, state: tuple, params: tuple) -> tuple:
        """Up to n ``block(*state, *params) -> (*state, done)``, skipped once done: n calls of one
        ``Function.if_else`` of the block (the graph and a JIT's C code hold the block once; a
        skipped call copies the state)."""
        args = (*state, *params)
        key = ("repeat", block, signature(args))
        if key not in self._unless:
            syms = [ca.MX.sym(f"a{i}", a.sparsity()) for i, a in enumerate(args)]
            step = ca.Function(block.__name__, syms, [ca.MX(x) for x in block(*syms)])
            keep = ca.Function(block.__name__ + "_done", syms, syms[: len(state)] + [ca.MX(1)])
            self._unless[key] = ca.Function.if_else(block.__name__ + "_unless_done", keep, step)
        f = self._unless[key]
        for _ in range(n):
            *state, done = f(done, *state, *params)
        return tuple(state)

    def unless(self, skip, block, *args):
        """``block(*args)`` as a Function, not evaluated when ``skip`` holds (zeros then).  One
        Function per block (and argument shapes), called again by later calls: the polish's 40
        steps are 40 calls of one Function, not 40 copies of it (in a JIT's C code too)."""
        key = (block, signature(args))
        if key not in self._unless:
            syms = [ca.MX.sym(f"a{i}", a.sparsity()) for i, a in enumerate(args)]
            outs = [ca.MX(o) for o in block(*syms)]
            name = getattr(block, "__name__", "block")
            run = ca.Function(name, syms, outs)
            zeros = ca.Function(name + "_skipped", syms, [ca.MX.zeros(o.sparsity()) for o in outs])
            self._unless[key] = ca.Function.if_else(name + "_unless", zeros, run)
        return self._unless[key](skip, *args)

    def known(self, condition) -> bool:
        """False: an expression is never known while the graph is built."""
        return False


def runner(loop: Loop, k: int, N: int, options: DualOptions, w_inv):
    """The runner of ``loop`` for a (k, N) problem (``w_inv``: a DM is baked into LOOPED's
    iteration Functions)."""
    if loop is Loop.LOOPED:
        return Looped(k, N, options, w_inv if isinstance(w_inv, ca.DM) else None)
    if loop is Loop.NUMPY:
        return Numeric(k, N)
    return Unrolled()
