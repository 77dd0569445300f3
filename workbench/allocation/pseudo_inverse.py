"""Weighted pseudo-inverse allocation, eqs. (51) and (145).

.. math:: u = W^{-1} B^T (B W^{-1} B^T)^{-1} ν

minimises ½ uᵀWu subject to Bu = ν (143).  B loses rank in ordinary states of the swarm (all
velocities equal make B_T = 0; all agents at the centre make B_J = 0), where (145) is undefined.
Both versions here first scale each row of B to unit norm (a row that is numerically zero is
dropped, i.e. its demand is left unmet) and then solve with a damping of 1e-12 relative to the
scaled Gram matrix.  For full-rank B this is (145) to ~1e-12 relative; for rank-deficient B it is
the damped least-squares solution, finite and never NaN.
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
    W : ndarray, shape (N, N), optional
        Symmetric positive definite weighting (144); identity if omitted.
    W_inv : ndarray, optional
        W⁻¹ if already known (saves an inversion per call).
    """
    B = np.atleast_2d(np.asarray(B, float))
    nu = np.asarray(nu, float).reshape(-1)
    if W_inv is None:
        W_inv = np.eye(B.shape[1]) if W is None else np.linalg.inv(np.asarray(W, float))
    norms = np.linalg.norm(B, axis=1)
    keep = norms > ROW_TOLERANCE
    scale = np.where(keep, 1.0 / np.where(keep, norms, 1.0), 0.0)
    Bs = B * scale[:, None]
    G = Bs @ W_inv @ Bs.T + DAMPING * np.eye(B.shape[0])
    lam = np.linalg.solve(G, nu * scale)
    return W_inv @ Bs.T @ lam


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
