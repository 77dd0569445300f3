"""The classic swarm models of Section 2.1, eqs. (1)-(41), as symbolic CasADi expressions.

- Aggregation (1)-(8): ``ẋ_i = Σ_{j≠i} g(x_i - x_j)`` with the Gazi-Passino function (2) and
  ERRATA 1 (``exp(-‖y‖²/c)``), i.e. :class:`workbench.models.interaction.Gaussian` through
  :func:`workbench.models.interaction.internal_inputs` (one pairwise kernel for every model).
- The classes of attraction/repulsion functions (9)-(22): the Gaussian is the *linear attraction,
  bounded repulsion* class (12)-(15) (``g_a = a``, ``g_r(r) r ≤ b sqrt(c/2) e^{-1/2}``);
  :class:`LinearUnbounded` is the *linearly bounded attraction, unbounded repulsion* class
  (18)-(19) with the private-area radius ``c1`` (``g_r = b/(r - c1)²``; ``c1 = 0`` gives (19)
  exactly, ``c1 > 0`` makes ``g_r(r) r → ∞`` as ``r → c1⁺``).
- Formation (23)-(34): agents ``m_i ẍ_i + f_i = u_i`` (23) with ``M_i = m_i I``; pair potentials
  ``J^{ij}`` (:class:`FormationPotential`) whose unique minimum in ``r = ‖x_i - x_j‖`` sits at
  ``d_ij`` (34); the sliding variable ``s_i = ẋ_i + ∇_{x_i} J`` (27).
- Foraging (35)-(41): ``ẋ_i = -∇σ(x_i) + Σ_{j≠i} g(x_i - x_j)``, with the plane (37), quadratic
  (38) and multimodal Gaussian (41) profiles or any σ(y) given as an expression.

Nothing numeric is baked in: every coefficient is a symbol, valued by the system builder
(:mod:`workbench.systems.classic`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from workbench.models.interaction import Gaussian, InteractionFamily, internal_inputs

__all__ = ["Gaussian", "LinearUnbounded", "CLASSIC_FAMILIES", "aggregation_velocity", "centre",
           "PlaneProfile", "QuadraticProfile", "GaussianProfile", "ExpressionProfile", "profile_gradients",
           "foraging_velocity", "FormationPotential", "formation_gradients"]


@dataclass(frozen=True)
class LinearUnbounded(InteractionFamily):
    """Linearly bounded attraction, unbounded repulsion, (18)-(19): ``g_a = a``, ``g_r = b/(r - c1)²``.

    With ``c1 = 0`` this is ``g_r = b/r²``, the equality case of (19), and the bound (22)
    ``e_rms ≤ sqrt(b/(2a))`` applies.  With the private-area radius ``c1 > 0``,
    ``g_r(r) r → ∞`` as ``r → c1⁺`` (agents never come closer than c1), but (19) no longer holds
    near c1 and the thesis gives no size bound for it.
    """

    parameter_names: tuple[str, ...] = ("a", "b", "c1")

    def magnitudes(self, r, params):
        a, b, c1 = params
        return a + 0 * r, b / (r - c1) ** 2

    def balance_distance(self, values):
        """``a (r - c1)² = b`` → ``δ = c1 + sqrt(b/a)``."""
        return values["c1"] + (values["b"] / values["a"]) ** 0.5


#: interaction families of the first-order classic models (name -> class)
CLASSIC_FAMILIES: dict[str, type[InteractionFamily]] = {"gaussian": Gaussian, "linear-unbounded": LinearUnbounded}


def centre(x):
    """The swarm centre x̄ (4) of positions ``x`` (n × M)."""
    return ca.sum2(x) / x.shape[1]


def aggregation_velocity(x, family: InteractionFamily, params):
    """Right-hand side of (1) (= (11)): ``ẋ_i = Σ_{j≠i} g(x_i - x_j)``, shape (n, M)."""
    return internal_inputs(x, family, params)


# --------------------------------------------------------------------------- profiles (35)-(41)
class Profile:
    """An attractant/repellent profile σ̄(y) (35); subclasses give :meth:`value`."""

    def value(self, y, params):
        """σ̄(y) for one position ``y`` (n × 1) and the profile's parameter symbols."""
        raise NotImplementedError

    def gradient(self, y, params):
        """∇σ̄(y) by automatic differentiation."""
        return ca.jacobian(self.value(y, params), y).T


@dataclass(frozen=True)
class PlaneProfile(Profile):
    """(37): ``σ̄(y) = a_σᵀ y + b_σ``; params ``[a_σ (n); b_σ]``; the centre moves at ``-a_σ``."""

    n: int

    def value(self, y, params):
        return ca.dot(params[: self.n], y) + params[self.n]


@dataclass(frozen=True)
class QuadraticProfile(Profile):
    """(38): ``σ̄(y) = A_σ/2 ‖y - c_σ‖² + b_σ``; params ``[A_σ; c_σ (n); b_σ]``."""

    n: int

    def value(self, y, params):
        return params[0] / 2 * ca.sumsqr(y - params[1 : 1 + self.n]) + params[1 + self.n]


@dataclass(frozen=True)
class GaussianProfile(Profile):
    """(41): ``σ̄(y) = -Σ_k A_σ^k/2 exp(-‖y - c_σ^k‖²/l_σ^k) + b_σ``; params, per component
    ``[A^k; c^k (n); l^k]``, then ``b_σ``.  (The thesis sums over ``i = 1..M``; the number of
    components K is the profile's own, not the number of agents.)"""

    n: int
    components: int

    def value(self, y, params):
        n, w = self.n, self.n + 2
        total = 0
        for k in range(self.components):
            blk = params[k * w : (k + 1) * w]
            total = total - blk[0] / 2 * ca.exp(-ca.sumsqr(y - blk[1 : 1 + n]) / blk[1 + n])
        return total + params[self.components * w]


@dataclass(frozen=True)
class ExpressionProfile(Profile):
    """σ̄(y) given as an expression ``sigma`` of the symbol ``y`` (n × 1), e.g. parsed from a
    scenario with :func:`workbench.config.expressions.parse_expression`; no parameters."""

    y: ca.SX
    sigma: ca.SX

    def value(self, y, params):
        return ca.substitute(self.sigma, self.y, y)


def profile_gradients(x, profile: Profile, params):
    """``[∇σ̄(x_1) … ∇σ̄(x_M)]``, shape (n, M)."""
    return ca.horzcat(*[profile.gradient(x[:, i], params) for i in range(x.shape[1])])


def foraging_velocity(x, profile: Profile, profile_params, family: InteractionFamily, params):
    """Right-hand side of (35): ``ẋ_i = -∇σ̄(x_i) + Σ_{j≠i} g(x_i - x_j)``, shape (n, M).

    Since the pair terms cancel in the sum, ``d x̄/dt = -(1/M) Σ_i ∇σ̄(x_i)`` (36).
    """
    return -profile_gradients(x, profile, profile_params) + internal_inputs(x, family, params)


# --------------------------------------------------------------------------- formation (23)-(34)
@dataclass(frozen=True)
class FormationPotential:
    """Pair potentials ``J^{ij}(r) = a r²/2 + (b c_ij/2) exp(-r²/c_ij)`` (r = ‖x_i - x_j‖), (34).

    The gradient along ``y = x_i - x_j`` is ``y (a - b exp(-r²/c_ij))``: the Gaussian (2) with a
    pair-dependent width.  Choosing ``c_ij = d_ij² / ln(b/a)`` puts the balance distance (3), the
    unique minimum of ``J^{ij}`` over r > 0, at ``d_ij``; ``J = Σ_{i<j} J^{ij}`` then has its
    minimum (value attained by every pair at once) at the desired formation.  Parameters:
    ``[a; b; c_12; c_13; …; c_{M-1,M}]`` (pairs i < j in row order).
    """

    M: int

    @property
    def pairs(self) -> list[tuple[int, int]]:
        return [(i, j) for i in range(self.M) for j in range(i + 1, self.M)]

    def value(self, x, params):
        """J(x) = Σ_{i<j} J^{ij}."""
        a, b = params[0], params[1]
        total = 0
        for k, (i, j) in enumerate(self.pairs):
            c = params[2 + k]
            r2 = ca.sumsqr(x[:, i] - x[:, j])
            total = total + a * r2 / 2 + b * c / 2 * ca.exp(-r2 / c)
        return total


def formation_gradients(x, potential: FormationPotential, params):
    """``[∇_{x_1} J … ∇_{x_M} J]`` (n × M) in closed form (each pair once, opposite signs)."""
    n, M = x.shape
    a, b = params[0], params[1]
    cols = [ca.SX.zeros(n, 1) for _ in range(M)]
    for k, (i, j) in enumerate(potential.pairs):
        y = x[:, i] - x[:, j]
        grad = y * (a - b * ca.exp(-ca.sumsqr(y) / params[2 + k]))
        cols[i] = cols[i] + grad
        cols[j] = cols[j] - grad
    return ca.horzcat(*cols)
