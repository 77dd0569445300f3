"""Weighted pseudo-inverse allocation, eqs. (51) and (145).

.. math:: u = W^{-1} B^T (B W^{-1} B^T)^{-1} ν

minimises ½ uᵀWu subject to Bu = ν (143).  B loses rank in ordinary states of the swarm (all
velocities equal make B_T = 0; all agents at the centre make B_J = 0), where (145) is undefined.
Both versions here first scale each row of B to unit norm (a row that is numerically zero is
dropped, i.e. its demand is left unmet) and then solve with a damping of 1e-12 relative to the
scaled Gram matrix.  For full-rank B this is (145) to ~1e-12 relative; for rank-deficient B it is
the damped least-squares solution, finite and never NaN.

A diagonal W (the engine's, and ``allocate``'s vector weights) is used as its diagonal: the Gram
matrix B W⁻¹ Bᵀ (k × k, k = 4 for the swarm) is formed from the columns of B scaled by the
diagonal of W⁻¹, and u from Bᵀλ scaled the same way -- O(kN) work and memory for N inputs, never
an N × N matrix (at M = 6000, N = 12 000, a dense W⁻¹ would take 1.15 GB).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

#: rows of B with a norm below this are treated as zero
ROW_TOLERANCE = 1e-12
#: Tikhonov damping of the unit-diagonal Gram matrix
DAMPING = 1e-12


def pseudo_inverse(B: np.ndarray, nu: np.ndarray, W: np.ndarray | None = None,
                   W_inv: np.ndarray | None = None) -> np.ndarray:
    """Numeric (145) for one instant.

    Parameters
    ----------
    B : ndarray, shape (k, N)
    nu : ndarray, shape (k,)
    W : ndarray, shape (N, N) or (N,), optional
        Symmetric positive definite weighting (144), or its diagonal; identity if omitted.
    W_inv : ndarray, shape (N, N) or (N,), optional
        W⁻¹ (or its diagonal) if already known (saves an inversion per call).
    """
    B = np.atleast_2d(np.asarray(B, float))
    nu = np.asarray(nu, float).reshape(-1)
    if W_inv is None:
        if W is None:
            W_inv = np.ones(B.shape[1])
        else:
            W = np.asarray(W, float)
            W_inv = 1.0 / W if W.ndim == 1 else np.linalg.inv(W)
    W_inv = np.asarray(W_inv, float)
    norms = np.linalg.norm(B, axis=1)
    keep = norms > ROW_TOLERANCE
    scale = np.where(keep, 1.0 / np.where(keep, norms, 1.0), 0.0)
    Bs = B * scale[:, None]
    BW = Bs * W_inv if W_inv.ndim == 1 else Bs @ W_inv  # B W⁻¹ (k × N); W⁻¹ symmetric
    G = BW @ Bs.T + DAMPING * np.eye(B.shape[0])
    lam = np.linalg.solve(G, nu * scale)
    return BW.T @ lam if W_inv.ndim == 1 else W_inv @ Bs.T @ lam


def pseudo_inverse_symbolic(B, nu, W_inv):
    """The same as :func:`pseudo_inverse`, as CasADi expressions (for a fused closed-loop step)."""
    k = B.size1()
    norms = ca.sqrt(ca.sum2(B**2))
    scale = ca.if_else(norms > ROW_TOLERANCE, 1.0 / ca.fmax(norms, ROW_TOLERANCE), 0.0)
    Bs = B * ca.repmat(scale, 1, B.size2())
    G = ca.mtimes([Bs, W_inv, Bs.T]) + DAMPING * ca.DM.eye(k)
    from workbench.allocation.dual import spd_solve

    lam = spd_solve(G, nu * scale, k)
    return ca.mtimes([W_inv, Bs.T, lam])
