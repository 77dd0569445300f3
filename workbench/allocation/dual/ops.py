"""The operations the dual solver is written against: one protocol (:class:`Ops`), two
implementations -- :class:`CasadiOps` (CasADi's own functions, for SX, MX and DM) and
:class:`NumpyOps` (the same names on numpy arrays, with the structure of the box exploited).  The
algorithm (:mod:`~workbench.allocation.dual.newton`, :mod:`~workbench.allocation.dual.best_effort`)
calls ``problem.ops`` and never asks which of the two it has."""

from __future__ import annotations

import math
from typing import Protocol

import casadi as ca
import numpy as np
from scipy.linalg.blas import dgemm as _dgemm
from scipy.linalg.lapack import dposv as _dposv

from workbench.allocation.dual.linalg import Rows, face_solve, face_solve_function, spd_solve, spd_solve_function
from workbench.allocation.dual.options import ROW_TOLERANCE

#: vectors up to this size are "small" for :meth:`NumpyOps.dot` (k-vectors; N-vectors are larger)
SMALL = 64


class Ops(Protocol):
    """What the algorithm calls, on vectors of k (multipliers) or N (inputs) entries; ``problem``
    is a :class:`~workbench.allocation.dual.options.Problem`.  Besides the elementwise and
    reduction functions named as CasADi's (``mtimes``, ``fmax``, ``fmin``, ``if_else``, ``norm_2``,
    ``dot``, ``mmin``, ``mmax``, ``sqrt``, ``fabs``, ``diag``, ``vertcat``, ``logic_or``,
    ``logic_and``, ``logic_not``, ``vec``, ``zeros``):"""

    def inputs(self, B, nu, lower, upper, w_inv, warm) -> tuple:
        """The caller's arguments in this namespace's types and shapes."""

    def numel(self, x) -> int:
        """Number of entries of x."""

    def shape(self, x) -> tuple:
        """(rows, columns) of a matrix."""

    def unit_rows(self, B, nu, w_inv) -> tuple:
        """(B of the problem, ν scaled, the row scale, the squared row norms, gram0, row_scale):
        the rows of B scaled to unit norm (:attr:`Problem.B`, ``gram0`` and ``row_scale`` as there)."""

    def times(self, problem, x):
        """B x (the unit-row B)."""

    def times_t(self, problem, x):
        """Bᵀ x (the unit-row B)."""

    def scaled(self, s, w_inv):
        """s ⊙ w⁻¹."""

    def clip(self, z, lower, upper):
        """clip(z, l, ū)."""

    def clipped_product(self, problem, lam, z, plain: bool):
        """B clip(z, l, ū); ``plain``: z = W⁻¹Bᵀλ (no proximal centre)."""

    def gram(self, problem, z):
        """B D W⁻¹ Bᵀ, D = diag(l < z < ū)."""

    def gram_masked(self, problem, mask):
        """B D W⁻¹ Bᵀ, D = diag(mask)."""

    def spd_solve(self, J, b, k: int):
        """x of J x = b, J k × k SPD."""

    def face_solve(self, G, norms, r, k: int):
        """The face's least-squares step (:func:`~workbench.allocation.dual.linalg.face_solve`)."""

    def column_norms(self, problem, n2):
        """‖bⱼ‖ of the original B (n2: the squared row norms)."""

    def bound_span(self, lower, upper):
        """max(1, largest finite |bound|): the scale of the active-bound test."""

    def count(self, mask):
        """Number of nonzero entries."""


class CasadiOps:
    """The operations of the algorithm on CasADi types (SX, MX, DM): CasADi's own."""

    mtimes, fmax, fmin, if_else, norm_2, dot = ca.mtimes, ca.fmax, ca.fmin, ca.if_else, ca.norm_2, ca.dot
    mmin, mmax, sqrt, fabs, diag = ca.mmin, ca.mmax, ca.sqrt, ca.fabs, ca.diag
    vertcat, logic_or, logic_and, logic_not, vec = ca.vertcat, ca.logic_or, ca.logic_and, ca.logic_not, ca.vec

    @staticmethod
    def zeros(n):
        return ca.DM.zeros(n, 1)

    @staticmethod
    def inputs(B, nu, lower, upper, w_inv, warm) -> tuple:
        """The arguments as they are (CasADi types)."""
        return B, nu, lower, upper, w_inv, warm

    @staticmethod
    def numel(x) -> int:
        return x.numel()

    @staticmethod
    def unit_rows(B, nu, w_inv) -> tuple:
        """B and ν with rows scaled to unit norm (a zero row stays zero), the scale, the squared
        row norms; no gram0 or row_scale."""
        norms2 = ca.sum2(B * B)
        scale = row_scale(norms2, CasadiOps)
        return B * ca.repmat(scale, 1, B.size2()), nu * scale, scale, norms2, None, None

    @staticmethod
    def spd_solve(J, b, k: int):
        if isinstance(J, ca.MX):  # the same scalar operations as one SX call: one MX instruction, not ~90
            return spd_solve_function(k)(J, b)
        return spd_solve(J, b, k)

    @staticmethod
    def clip(z, lower, upper):
        return ca.fmin(ca.fmax(z, lower), upper)

    @staticmethod
    def times(data, x):
        """B x (the unit-row B of ``data``)."""
        return ca.mtimes(data.B, x)

    @staticmethod
    def times_t(data, x):
        """Bᵀ x (the unit-row B of ``data``)."""
        return ca.mtimes(data.Bt, x)

    @staticmethod
    def column_norms(data, n2):
        """‖bⱼ‖ of the original B, from the unit-row B and the squared row norms n2."""
        return ca.sqrt(ca.mtimes((data.B * data.B).T, n2))

    @staticmethod
    def bound_span(lower, upper):
        """max(1, largest finite |bound|): the scale of the active-bound test."""
        finite_lo = ca.if_else(lower > -math.inf, ca.fabs(lower), 0.0)
        finite_up = ca.if_else(upper < math.inf, ca.fabs(upper), 0.0)
        return ca.fmax(1.0, ca.fmax(ca.mmax(finite_lo), ca.mmax(finite_up)))

    @staticmethod
    def gram(data, z):
        """B D W⁻¹ Bᵀ, D = diag(l < z < ū)."""
        return CasadiOps.gram_masked(data, (z > data.lower) * (z < data.upper))

    @staticmethod
    def gram_masked(data, mask):
        """B D W⁻¹ Bᵀ, D = diag(mask)."""
        return ca.mtimes(data.B, data.Bt * ca.repmat(mask * data.w_inv, 1, data.B.size1()))

    @staticmethod
    def face_solve(G, norms, r, k: int):
        """:func:`face_solve` (one SX call on MX)."""
        if isinstance(G, ca.MX):
            return face_solve_function(k)(G, norms, r)
        return face_solve(G, norms, r, k)

    @staticmethod
    def clipped_product(data, lam, z, plain: bool):
        """B clip(z, l, ū)."""
        return ca.mtimes(data.B, CasadiOps.clip(z, data.lower, data.upper))

    @staticmethod
    def scaled(s, w_inv):
        """s ⊙ w⁻¹ (a baked unit W⁻¹ is simplified away by CasADi itself)."""
        return s * w_inv

    @staticmethod
    def shape(x):
        return x.size1(), x.size2()

    @staticmethod
    def count(mask):
        return ca.sum1(mask)


class NumpyOps:
    """The same operations on numpy arrays (vectors 1-D), named as CasADi's (:attr:`Loop.NUMPY`).

    The unit-row B is implicit here: ``data.B`` is the caller's matrix and the unit-row one is
    diag(``data.row_scale``) B (:meth:`unit_rows`), applied to the k-vectors and k × k matrices
    around each product -- no scaled copy of B, one memory pass less per call."""

    fmax, fmin, sqrt, fabs, diag = np.maximum, np.minimum, np.sqrt, np.abs, np.diag
    logic_or, logic_and, logic_not = np.logical_or, np.logical_and, np.logical_not
    mmin, mmax, zeros = np.min, np.max, np.zeros

    @staticmethod
    def mtimes(a, b):
        return a @ b

    @staticmethod
    def inputs(B, nu, lower, upper, w_inv, warm) -> tuple:
        """Float arrays; ν and warm 1-D, bounds and weights 1-D of 1 entry when uniform (numpy
        broadcasts them: fewer memory passes)."""
        B, nu, lower, upper, w_inv, warm = (np.asarray(x, float) for x in (B, nu, lower, upper, w_inv, warm))
        lower, upper, w_inv = (np.reshape(x, -1) for x in (lower, upper, w_inv))
        return B, nu.reshape(-1), lower, upper, w_inv, warm.reshape(-1)

    @staticmethod
    def numel(x) -> int:
        return x.size

    @staticmethod
    def unit_rows(B, nu, w_inv) -> tuple:
        """Without a scaled copy of B: (B itself, ν scaled, the row scale, the squared row norms,
        gram0 = the unit-row B W⁻¹ Bᵀ, the row scale again as ``row_scale``).  B W⁻¹ Bᵀ is formed
        once per call by BLAS gemm (:func:`gemm_t`); with W = I its diagonal gives the row norms
        (no pass of its own; with W ≠ I, B Bᵀ is formed for them and B W⁻¹ Bᵀ after it)."""
        G = gemm_t(B, B)
        norms2 = np.diag(G).copy()
        scale = row_scale(norms2, NumpyOps)
        if not unit(w_inv):
            G = gemm_t(B * w_inv, B)
        return B, nu * scale, scale, norms2, G * np.multiply.outer(scale, scale), scale

    @staticmethod
    def spd_solve(J, b, k: int):
        """Cholesky solve by LAPACK dposv; if J is not numerically SPD, the entry-by-entry
        Cholesky of :func:`spd_solve` on Python floats, whose NaN the caller sees."""
        _, x, info = _dposv(J, b)
        return x if info == 0 else spd_solve(Rows(J.tolist()), b.tolist(), k, math.sqrt, np.array)

    @staticmethod
    def if_else(c, a, b):
        return (a if c else b) if np.ndim(c) == 0 else np.where(c, a, b)

    @staticmethod
    def norm_2(x):  # only ever of k-vectors (F, λ, ν): BLAS at that size is one call, unthreaded
        return math.sqrt(float(np.dot(x, x)))

    @staticmethod
    def dot(a, b):
        """aᵀb: BLAS ddot for k-vectors (one call); over N ``einsum``, not ddot (threaded OpenBLAS
        level-1 calls stall on a busy machine)."""
        return float(np.dot(a, b)) if a.size <= SMALL else float(np.einsum("i,i->", a, b))

    @staticmethod
    def times(data, x):
        """B x of the unit-row B: diag(row_scale) (B x)."""
        return data.row_scale * (data.B @ x)

    @staticmethod
    def times_t(data, x):
        """Bᵀ x of the unit-row B: Bᵀ (row_scale ⊙ x)."""
        return data.Bt @ (data.row_scale * x)

    @staticmethod
    def column_norms(data, n2):
        """‖bⱼ‖ of the original B (``data.B`` is the original here; n2 unused)."""
        return np.sqrt(np.einsum("ij,ij->j", data.B, data.B))

    @staticmethod
    def bound_span(lower, upper):
        """max(1, largest finite |bound|) (bounds of 1 or N entries)."""
        span = 1.0
        for x, finite in ((lower, lower > -math.inf), (upper, upper < math.inf)):
            if x.size == 1:  # a uniform bound (allocate's scalars): a Python float, not a reduction
                span = max(span, abs(float(x[0]))) if finite[0] else span
            elif finite.any():
                span = max(span, float(np.max(np.abs(x[finite]))))
        return span

    @staticmethod
    def gram(data, z):
        """B D W⁻¹ Bᵀ, D = diag(l < z < ū): the all-free Gram matrix ``data.gram0`` less the columns
        at a bound when they are the fewer (the usual case once the box is active: a few k × k
        updates instead of a pass over B), else formed directly."""
        B, w_inv = data.B, data.w_inv
        bound = data.bounds.indices(z, data.lower, data.upper)
        outer = np.multiply.outer(data.row_scale, data.row_scale)
        if data.gram0 is not None and 2 * bound.size <= z.size:
            Bb = B[:, bound]
            return data.gram0 - ((Bb if unit(w_inv) else Bb * w_inv[bound]) @ Bb.T) * outer
        return NumpyOps.gram_masked(data, (z > data.lower) * (z < data.upper), outer)

    @staticmethod
    def gram_masked(data, mask, outer=None):
        """B D W⁻¹ Bᵀ, D = diag(mask), formed directly (``outer``: row_scale ⊗ row_scale, if known)."""
        outer = np.multiply.outer(data.row_scale, data.row_scale) if outer is None else outer
        return gemm_t(data.B * (mask if unit(data.w_inv) else mask * data.w_inv), data.B) * outer

    @staticmethod
    def face_solve(G, norms, r, k: int):
        """:func:`face_solve` by its SX Function, evaluated on numbers (the same operations)."""
        return np.asarray(face_solve_function(k)(G, norms, r)).reshape(-1)

    @staticmethod
    def clipped_product(data, lam, z, plain: bool):
        """B clip(z, l, ū).  With z = W⁻¹Bᵀλ (``plain``: no proximal centre) it is
        B W⁻¹Bᵀλ − B_b (z_b − clip(z_b)) over the components b at a bound: ``data.gram0`` λ and a
        product with the few bound columns (when they are the fewer) instead of the clip and a
        matrix-vector product over all N."""
        if plain and data.gram0 is not None:
            bound = data.bounds.indices(z, data.lower, data.upper)
            if 2 * bound.size <= z.size:
                zb = z[bound]
                excess = zb - np.clip(zb, at(data.lower, bound), at(data.upper, bound))
                return data.gram0 @ lam - data.row_scale * (data.B[:, bound] @ excess)
        return data.row_scale * (data.B @ np.clip(z, data.lower, data.upper))

    @staticmethod
    def scaled(s, w_inv):
        """s ⊙ w⁻¹, s itself when W = I (a pass over N saved)."""
        return s if unit(w_inv) else s * w_inv

    @staticmethod
    def clip(z, lower, upper):  # one pass
        return np.clip(z, lower, upper)

    @staticmethod
    def vertcat(*xs):
        return np.concatenate([np.reshape(x, -1) for x in xs])

    @staticmethod
    def vec(x):
        return np.reshape(x, -1)

    @staticmethod
    def shape(x):
        return x.shape

    @staticmethod
    def count(mask):
        return np.count_nonzero(mask)


def gemm_t(X, Y):
    """X Yᵀ for (k, N) C-ordered X, Y by BLAS dgemm on their (N, k) Fortran-ordered transposes:
    no copy, and not numpy's ``B @ B.T`` syrk path (several times slower, docs/allocation.md)."""
    return _dgemm(1.0, X.T, Y.T, trans_a=True)


def at(x, index):
    """x[index] for a vector of N entries, x itself for one entry (broadcast)."""
    return x if x.size == 1 else x[index]


def unit(w_inv) -> bool:
    """W⁻¹ = I given as one number (numpy: allocate's uniform weights are broadcast)."""
    return w_inv.size == 1 and w_inv[0] == 1.0


def row_scale(norms2, o):
    """1/‖b_i‖, 0 for a row of norm ≤ ROW_TOLERANCE (its demand dropped)."""
    norms = o.sqrt(norms2)
    return o.if_else(norms > ROW_TOLERANCE, 1.0 / o.fmax(norms, ROW_TOLERANCE), 0.0)
