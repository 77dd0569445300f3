"""The small linear algebra of the dual solver, on k × k matrices (k = n + 2 rows of B), written
out entry by entry so that it is the same on SX, MX and DM (and expandable, with no linear-solver
plugin): the Cholesky solve of the Newton system (:func:`spd_solve`, also the pseudo-inverse's)
and the least-squares step on a face by Jacobi rotations (:func:`face_solve`)."""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from workbench.allocation.dual.options import FACE_RANK_TOLERANCE

#: cyclic Jacobi sweeps of :func:`face_solve` (k ≤ 6 converges to rounding in fewer)
JACOBI_SWEEPS = 8


class Rows:
    """Nested lists indexed as ``J[i, j]``."""

    def __init__(self, rows):
        self.rows = rows

    def __getitem__(self, ij):
        return self.rows[ij[0]][ij[1]]


def spd_solve(J, b, k: int, sqrt=ca.sqrt, stack=lambda x: ca.vertcat(*x)):
    """Solve J x = b for a small (k × k) SPD J by a Cholesky factorisation written out entry by
    entry (identical on SX, MX and DM, and expandable: no linear-solver plugin; on floats for
    numpy): the Newton system ``(B D W⁻¹Bᵀ + (ε + δ)I) d = −F`` on the dual of (146), and the
    damped Gram system ``(B W⁻¹Bᵀ + δI) λ = ν`` of the pseudo-inverse (145)."""
    L = [[None] * k for _ in range(k)]
    for j in range(k):
        acc = J[j, j] - sum(L[j][m] * L[j][m] for m in range(j)) if j else J[j, j]
        L[j][j] = sqrt(acc)
        for i in range(j + 1, k):
            acc = J[i, j] - sum(L[i][m] * L[j][m] for m in range(j)) if j else J[i, j]
            L[i][j] = acc / L[j][j]
    y = [None] * k
    for i in range(k):
        y[i] = (b[i] - sum(L[i][m] * y[m] for m in range(i))) / L[i][i] if i else b[i] / L[i][i]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum(L[m][i] * x[m] for m in range(i + 1, k))) / L[i][i] if i < k - 1 else y[i] / L[i][i]
    return stack(x)


@lru_cache(maxsize=8)
def spd_solve_function(k: int) -> ca.Function:
    """:func:`spd_solve` as an SX Function ``(J, b) -> x`` (the MX iteration's k × k solve)."""
    J, b = ca.SX.sym("J", k, k), ca.SX.sym("b", k)
    return ca.Function(f"spd_solve_{k}", [J, b], [spd_solve(J, b, k)])


def jacobi_sweep(A, V, k: int):
    """One cyclic sweep of Jacobi rotations on the symmetric A (lists of k lists), accumulated into
    V; branch-free (a rotation whose off-diagonal entry is negligible is the identity)."""
    A = [list(row) for row in A]
    V = [list(row) for row in V]
    for p in range(k - 1):
        for q in range(p + 1, k):
            apq = A[p][q]
            skip = ca.fabs(apq) <= 1e-18 * ca.sqrt(ca.fabs(A[p][p] * A[q][q])) + 1e-300
            theta = (A[q][q] - A[p][p]) / (2.0 * ca.if_else(skip, 1.0, apq))
            t = ca.if_else(theta >= 0, 1.0, -1.0) / (ca.fabs(theta) + ca.sqrt(theta * theta + 1.0))
            t = ca.if_else(skip, 0.0, t)
            c = 1.0 / ca.sqrt(t * t + 1.0)
            sn = t * c
            for row in range(k):
                arp, arq = A[row][p], A[row][q]
                A[row][p], A[row][q] = c * arp - sn * arq, sn * arp + c * arq
            for col in range(k):
                apc, aqc = A[p][col], A[q][col]
                A[p][col], A[q][col] = c * apc - sn * aqc, sn * apc + c * aqc
            for row in range(k):
                vrp, vrq = V[row][p], V[row][q]
                V[row][p], V[row][q] = c * vrp - sn * vrq, sn * vrp + c * vrq
    return A, V


@lru_cache(maxsize=8)
def jacobi_sweeps_function(k: int) -> ca.Function:
    """``JACOBI_SWEEPS`` sweeps as one SX sweep Function folded (a loop in the graph and in C)."""
    A, V = ca.SX.sym("A", k, k), ca.SX.sym("V", k, k)
    A1, V1 = jacobi_sweep([[A[i, j] for j in range(k)] for i in range(k)],
                           [[V[i, j] for j in range(k)] for i in range(k)], k)
    sweep = ca.Function(f"jacobi_sweep_{k}", [ca.vertcat(ca.vec(A), ca.vec(V))],
                        [ca.vertcat(ca.vec(ca.blockcat(A1)), ca.vec(ca.blockcat(V1)))])
    return sweep.fold(JACOBI_SWEEPS)


def face_solve(Gs, norms, r, k: int, sweeps=None):
    """y with G y = P r, the least-squares solution of the face's system: G = S Gs S (Gs the unit-row
    B D W⁻¹ Bᵀ of the face's columns, S = diag(``norms``), the original rows), P the orthogonal
    projection onto range(G); then Bᵀy (on the face) is the least-norm step to the face's least
    residual.  G is decomposed by cyclic Jacobi rotations (``JACOBI_SWEEPS``, branch-free): on a
    graded G (rows of B differ in norm by 10³ and more) Jacobi keeps the small eigenvalues'
    relative accuracy (Demmel & Veselić 1992), which a Cholesky of G + δI or a tridiagonal
    eigensolver does not; an eigenvalue is zero below ``FACE_RANK_TOLERANCE`` relative to the
    diagonal's weight on its eigenvector (rank-deficient faces are the usual case: a face of the
    least residual has fewer than k columns).  ``sweeps``: the folded sweeps Function (the MX and
    numeric path, :func:`face_solve_function`), else the sweeps inlined (SX)."""
    A = [[norms[i] * Gs[i, j] * norms[j] for j in range(k)] for i in range(k)]
    diag0 = [A[i][i] for i in range(k)]
    V = [[1.0 if i == j else 0.0 for j in range(k)] for i in range(k)]
    if sweeps is None:
        for _ in range(JACOBI_SWEEPS):
            A, V = jacobi_sweep(A, V, k)
    else:
        out = sweeps(ca.vertcat(ca.vec(ca.blockcat(A)), ca.vec(ca.blockcat(V))))
        A = [[out[i + j * k] for j in range(k)] for i in range(k)]
        V = [[out[k * k + i + j * k] for j in range(k)] for i in range(k)]
    y = [0.0] * k
    for i in range(k):
        lam = A[i][i]
        weight = sum(V[j][i] * V[j][i] * diag0[j] for j in range(k))
        keep = lam > FACE_RANK_TOLERANCE * weight
        coef = ca.if_else(keep, sum(V[j][i] * r[j] for j in range(k)) / ca.if_else(keep, lam, 1.0), 0.0)
        y = [y[j] + coef * V[j][i] for j in range(k)]
    return ca.vertcat(*y)


@lru_cache(maxsize=8)
def face_solve_function(k: int) -> ca.Function:
    """:func:`face_solve` as one Function ``(Gs, norms, r) -> y`` (MX: the sweeps folded)."""
    G, norms, r = ca.MX.sym("Gs", k, k), ca.MX.sym("norms", k), ca.MX.sym("r", k)
    return ca.Function(f"face_solve_{k}", [G, norms, r], [face_solve(G, norms, r, k, jacobi_sweeps_function(k))])
