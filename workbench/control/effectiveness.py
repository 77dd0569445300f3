"""Control-effectiveness rows and drift terms by automatic differentiation.

For a macroscopic output ``y(x, v)`` of the swarm, differentiate along the dynamics (88):

- relative degree 1 (``y`` depends on ``v``, e.g. the temperature T):
  ``ẏ = ∂y/∂x·v + ∂y/∂v·v̇``;
- relative degree 2 (``y`` depends on ``x`` only, e.g. the centre x̄ and the potential J):
  ``ẏ = ∂y/∂x·v`` and ``ÿ = ∂ẏ/∂x·v + ∂ẏ/∂v·v̇``.

Because v̇ is affine in u^ext and in d, the highest derivative splits exactly into

.. math:: y^{(r)} = \\text{drift}(x, v) + B(x, v)\\,u + D(x, v)\\,d ,

with ``B = ∂y^{(r)}/∂u``, ``D = ∂y^{(r)}/∂d`` and ``drift = y^{(r)}|_{u=0, d=0}``.  For the thesis's
three outputs this reproduces B_c (134), B_T (136), B_J (138) and the drifts ζ (105),
(σ+ψ)/M (116) and ξ̃ (125); the tests check that to 1e-9.  A new output needs no derivation by
hand: give its expression and its relative degree.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from workbench.models.swarm import SwarmModel


@dataclass(frozen=True)
class OutputDerivatives:
    """The symbolic derivative structure of one macroscopic output.

    Attributes
    ----------
    value : casadi.SX
        ``y``, shape (k, 1).
    rate : casadi.SX
        ``ẏ``, shape (k, 1).
    drift : casadi.SX
        The part of ``y^{(r)}`` free of u^ext and d, shape (k, 1).
    B : casadi.SX
        Control effectiveness ``∂y^{(r)}/∂u``, shape (k, nM), columns ordered as u of (132).
    D : casadi.SX
        Disturbance effectiveness ``∂y^{(r)}/∂d``, shape (k, nM).
    relative_degree : int
    """

    value: ca.SX
    rate: ca.SX
    drift: ca.SX
    B: ca.SX
    D: ca.SX
    relative_degree: int


def differentiate_output(model: SwarmModel, y, relative_degree: int) -> OutputDerivatives:
    """Differentiate ``y(x, v)`` along (88) and split the result into drift, B and D.

    Parameters
    ----------
    model : SwarmModel
    y : casadi.SX
        Output expression in ``model.x``, ``model.v`` and the parameters.
    relative_degree : {1, 2}
        2 requires ``y`` to be independent of ``model.v``.
    """
    y = ca.vec(y)
    x, v, u, d = (ca.vec(s) for s in (model.x, model.v, model.u, model.d))
    vdot = ca.vec(model.acceleration())
    if relative_degree == 1:
        rate = ca.mtimes(ca.jacobian(y, x), v) + ca.mtimes(ca.jacobian(y, v), vdot)
        top = rate
    elif relative_degree == 2:
        if ca.depends_on(y, v):
            raise ValueError("an output of relative degree 2 must not depend on the velocities")
        rate = ca.mtimes(ca.jacobian(y, x), v)
        top = ca.mtimes(ca.jacobian(rate, x), v) + ca.mtimes(ca.jacobian(rate, v), vdot)
    else:
        raise ValueError("relative_degree must be 1 or 2")
    zero = ca.SX.zeros(u.shape)
    B = ca.jacobian(top, u)
    D = ca.jacobian(top, d)
    drift = ca.substitute(top, ca.vertcat(u, d), ca.vertcat(zero, zero))
    return OutputDerivatives(value=y, rate=rate, drift=drift, B=B, D=D, relative_degree=relative_degree)
