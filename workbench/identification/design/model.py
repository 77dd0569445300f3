"""The design model: the smooth surrogate of (157)/(156) by which the levels are chosen.

:func:`design_model` smooths ``sgn(omega)`` of (157) by ``tanh(omega/eps)`` and integrates by RK4
substeps of length ``h``, chosen together so that the substeps *resolve* the smoothing band: at a
level reversal the speed crosses the band ``|omega| < eps`` at a rate of up to ``2 a1 u_max``, i.e.
in ``eps / (a1 u_max)`` seconds, and one substep at full input must move the speed by less than the
band's width ``2 eps`` (:data:`RESOLUTION`). A band crossed inside one substep makes the discrete
Fisher information a rippled function of the levels (where the speed lands in the band within a
substep moves with every level): the line search and the limited-memory Hessian then see noise, and
IPOPT does not converge (the former 5 ms substep with eps = 0.05 rad/s crossed the band in about
0.15 ms: the defaults ended at ``Maximum_Iterations_Exceeded`` after 150 iterations and had not
converged 180 iterations later; now ``Solve_Succeeded`` after 126, see docs/identification.md §7a).
The design model is a smooth surrogate for choosing the levels only: every reported number is the
identification's own model (:func:`~.fisher.predict`), and the correlation cap binds on the design
model's correlations (the predicted ones can differ slightly). Every level obeys ``|U| >= 0.1
u_max`` (:data:`MIN_LEVEL`): with Table 4's negative a3 the smoothed rest state is unstable and a
level near zero lets the optimiser exploit that unphysical exponential sensitivity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.identification.options import Model
from workbench.identification.simulate import SPECS

DESIGN_EPS_MIN = 0.05    # rad/s: narrowest sign smoothing of the design model
DESIGN_SUBSTEP = 0.005   # s: longest RK4 substep of the design model
RESOLUTION = 0.6         # eps >= RESOLUTION a1 u_max h: a substep at full input moves omega < 2 eps
MIN_LEVEL = 0.1          # |U| >= MIN_LEVEL u_max on every segment (see the module docstring)


@dataclass(frozen=True)
class DesignModel:
    """The design model's sign smoothing ``eps`` (rad/s) and RK4 substep ``h`` (s), per camera
    interval ``n_sub`` substeps (see the module docstring)."""

    eps: float
    n_sub: int
    h: float


def design_model(model: Model, rate: float, u_max: float, prior: dict) -> DesignModel:
    """The substep ``h = 1 / (rate n_sub)`` with ``h <= DESIGN_SUBSTEP`` and ``h <= 0.25 / a2``
    (a stable, accurate RK4 step for the damping), then the smoothing
    ``eps = max(DESIGN_EPS_MIN, RESOLUTION a1 u_max h, 2 |a3| h)``: one substep at full input moves
    the speed by less than the band width ``2 eps`` (the substeps resolve the band, see the module
    docstring), and the smoothed Coulomb term's stiffness ``|a3| / eps`` stays below ``0.5 / h``."""
    p = {k: abs(float(v)) for k, v in prior.items()}
    names = SPECS[model].param_names
    a1 = max(p[n] for n in names if n.startswith("a1"))
    a2 = max(p[n] for n in names if n.startswith("a2"))
    a3 = max(p[n] for n in names if n.startswith("a3"))
    h_max = min(DESIGN_SUBSTEP, 0.25 / a2) if a2 > 0 else DESIGN_SUBSTEP
    n_sub = max(1, math.ceil(1.0 / (rate * h_max) - 1e-9))
    h = 1.0 / rate / n_sub
    eps = max(DESIGN_EPS_MIN, RESOLUTION * a1 * u_max * h, 2.0 * a3 * h)
    return DesignModel(float(eps), int(n_sub), float(h))
