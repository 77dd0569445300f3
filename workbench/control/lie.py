"""Differential-geometric tools for control-affine systems, Section 2.3, eqs. (52)-(87).

Everything works on CasADi expressions (SX preferred; MX works where ``ca.jacobian`` does) of a
state symbol ``x`` (a column).  A control-affine system (65) is

    ẋ = f(x) + G(x) u,   y = h(x),   G = [g_1 … g_m]

and is held in :class:`ControlAffine`.  A driftless system (53) is the case ``f = 0``.

- :func:`lie_derivative` -- ``L_f h = ∇h f`` and its repetitions ``L_f^k h`` (54); the mixed
  ``L_g L_f h`` (55) is ``lie_derivative(lie_derivative(h, f, x), g, x)``.
- :func:`lie_bracket`, :func:`ad` -- ``[f, g] = (∂g/∂x) f - (∂f/∂x) g`` and ``ad_f^k g`` (56)-(57).
  The thesis's notation ``∇_g f - ∇_f g`` in (56) is ambiguous about the sign; this convention is
  the one that reproduces (60), ``[g_1, g_2] = [sin θ, -cos θ, 0]`` for the unicycle.
- :func:`accessibility_rank`, :func:`is_involutive` -- the Lie-algebra rank condition and the
  Frobenius involutivity test (Section 2.3 C), evaluated numerically at given points (rank is a
  pointwise property; the symbolic matrix is returned too).
- :func:`relative_degree`, :func:`decoupling_matrix`, :func:`io_linearising_feedback`,
  :func:`tracking_input` -- input-output linearisation (66)-(73), with the point-ahead output of
  (74)-(76) as :func:`point_ahead_output`.
- :func:`dynamic_extension`, :func:`dynamic_feedback_linearisation` -- the dynamic compensator
  (77)-(84) and the linearising state transformation (85)-(87) (ERRATA 5: (83) is ``η̈ = u``).
- :func:`unicycle`, :func:`unicycle_chained_form`, :func:`transform_vector_field` -- the unicycle
  (58)-(59) and its chained form (62)-(64).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import casadi as ca
import numpy as np

__all__ = [
    "ControlAffine", "lie_derivative", "lie_bracket", "ad", "RankResult", "accessibility_rank",
    "is_involutive", "relative_degree", "Decoupling", "decoupling_matrix", "io_linearising_feedback",
    "tracking_input", "point_ahead_output", "dynamic_extension", "DynamicFeedback",
    "dynamic_feedback_linearisation", "unicycle", "ChainedForm", "unicycle_chained_form",
    "transform_vector_field",
]


def _col(e):
    return ca.vec(e) if e.shape[1] != 1 else e


@dataclass(frozen=True)
class ControlAffine:
    """``ẋ = f(x) + G(x) u`` (65); ``f`` (n, 1), ``G`` (n, m) expressions of the symbol ``x`` (n, 1)."""

    x: ca.SX
    f: ca.SX
    G: ca.SX

    def __post_init__(self):
        n = self.x.shape[0]
        if self.x.shape[1] != 1 or self.f.shape != (n, 1) or self.G.shape[0] != n:
            raise ValueError(f"ControlAffine: x must be (n,1), f (n,1), G (n,m); got "
                             f"{self.x.shape}, {self.f.shape}, {self.G.shape}")

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def m(self) -> int:
        return self.G.shape[1]

    def columns(self) -> list:
        """The input vector fields ``g_1 … g_m``."""
        return [self.G[:, j] for j in range(self.m)]

    def vector_field(self, u):
        """``f + G u`` for an input expression ``u`` (m, 1)."""
        return self.f + ca.mtimes(self.G, u)

    def relative_degree(self, h, points=None, max_order: int | None = None, tol: float = 1e-9) -> tuple:
        """:func:`relative_degree` of the outputs ``h`` of this system."""
        return relative_degree(h, self.f, self.G, self.x, points, max_order, tol)

    def decoupling(self, h, degrees) -> "Decoupling":
        """:func:`decoupling_matrix` of the outputs ``h`` of this system."""
        return decoupling_matrix(h, self.f, self.G, self.x, degrees)


def lie_derivative(h, f, x, order: int = 1):
    """``L_f^k h`` (54): ``L_f^0 h = h``, ``L_f^k h = ∇(L_f^{k-1} h) f``.

    ``h`` may be a column of outputs; each row is differentiated.  ``L_g L_f h`` (55) is
    ``lie_derivative(lie_derivative(h, f, x), g, x)``.
    """
    if order < 0:
        raise ValueError("order must be >= 0")
    out = _col(h)
    for _ in range(order):
        out = ca.mtimes(ca.jacobian(out, x), f)
    return out


def lie_bracket(f, g, x):
    """``[f, g] = (∂g/∂x) f - (∂f/∂x) g`` (56); reproduces (60) for the unicycle."""
    return ca.mtimes(ca.jacobian(g, x), f) - ca.mtimes(ca.jacobian(f, x), g)


def ad(f, g, x, order: int = 1):
    """``ad_f^k g`` (57): ``ad_f^0 g = g``, ``ad_f^k g = [f, ad_f^{k-1} g]``."""
    out = g
    for _ in range(order):
        out = lie_bracket(f, out, x)
    return out


def _numeric(matrix, x, points) -> list[np.ndarray]:
    fn = ca.Function("m", [x], [matrix])
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    if pts.shape[1] != x.shape[0]:
        raise ValueError(f"points must have {x.shape[0]} columns, got {pts.shape[1]}")
    return [np.asarray(fn(p)) for p in pts]


@dataclass(frozen=True)
class RankResult:
    """Rank of a distribution at sample points.

    Attributes
    ----------
    matrix : casadi expression
        The fields side by side, e.g. ``[g_1  g_2  [g_1, g_2]]`` (60).
    ranks : tuple[int, ...]
        The numerical rank at each point.
    labels : tuple[str, ...]
        What each column is (``"g1"``, ``"[g1,g2]"``, ...).
    """

    matrix: object
    ranks: tuple
    labels: tuple

    @property
    def rank(self) -> int:
        """The smallest rank over the points (the generic rank if the points avoid singularities)."""
        return min(self.ranks)


def _bracket_closure(fields, x, depth: int):
    """Fields, then ``[g_i, g_j]`` (i < j), then ``[g_i, b]`` for each b of the previous level, ..."""
    labelled = [(f"g{i + 1}", g) for i, g in enumerate(fields)]
    if depth >= 2:
        frontier = [(f"[{la},{lb}]", lie_bracket(a, b, x))
                    for (la, a), (lb, b) in combinations(labelled[: len(fields)], 2)]
        labelled.extend(frontier)
        for _ in range(depth - 2):
            frontier = [(f"[{la},{lb}]", lie_bracket(a, b, x))
                        for (la, a) in labelled[: len(fields)] for (lb, b) in frontier]
            labelled.extend(frontier)
    return labelled


def accessibility_rank(fields, x, points, depth: int = 2, tol: float = 1e-9) -> RankResult:
    """Rank of the accessibility distribution spanned by ``fields`` and their brackets.

    ``depth = 1`` is the fields alone; ``depth = 2`` adds ``[g_i, g_j]`` (as in (60)); deeper levels
    add ``[g_i, [g_j, g_k]]`` and so on.  Rank ``n`` at a point is the Lie-algebra rank condition
    (the driftless system is accessible / controllable there); rank above ``len(fields)`` means the
    distribution is not involutive, hence not integrable (Frobenius), and the constraints are
    nonholonomic -- (60): rank 3 for the unicycle.
    """
    labelled = _bracket_closure(list(fields), x, depth)
    matrix = ca.horzcat(*[g for _, g in labelled])
    ranks = tuple(int(np.linalg.matrix_rank(m, tol=tol)) for m in _numeric(matrix, x, points))
    return RankResult(matrix, ranks, tuple(label for label, _ in labelled))


def is_involutive(fields, x, points, tol: float = 1e-9) -> bool:
    """Frobenius test (Section 2.3 C): every bracket ``[g_i, g_j]`` lies in span{g_1 … g_m}.

    Checked numerically at ``points``: the rank of ``[g_1 … g_m, [g_i, g_j] …]`` equals the rank of
    ``[g_1 … g_m]`` at every point.
    """
    fields = list(fields)
    base = ca.horzcat(*fields)
    brackets = [lie_bracket(a, b, x) for a, b in combinations(fields, 2)]
    if not brackets:
        return True
    full = ca.horzcat(base, *brackets)
    for mb, mf in zip(_numeric(base, x, points), _numeric(full, x, points)):
        if np.linalg.matrix_rank(mf, tol=tol) != np.linalg.matrix_rank(mb, tol=tol):
            return False
    return True


def _input_matrix(g_list, n: int):
    """``G = [g_1 … g_m]`` from a list of columns or an (n, m) matrix."""
    if isinstance(g_list, (list, tuple)):
        return ca.horzcat(*[_col(g) for g in g_list]) if g_list else ca.SX.zeros(n, 0)
    return g_list


def _generic_points(n: int) -> np.ndarray:
    """16 seeded standard-normal points: 'generic' points for pointwise tests when none are given."""
    return np.random.default_rng(0).standard_normal((16, n))


def relative_degree(h, f, g_list, x, points=None, max_order: int | None = None, tol: float = 1e-9) -> tuple:
    """Relative degree ``r_i`` of each output row of ``h`` for ``ẋ = f + Σ g_j u_j`` (66)-(67).

    ``r_i`` is the least ``r`` with ``L_{g_j} L_f^{r-1} h_i ≠ 0`` for some j, evaluated at
    ``points`` (P × n; the relative degree is a property at a point: give the operating points,
    default 16 seeded random ones, i.e. generic points).  An output whose input never appears up
    to ``max_order`` (default n) has no relative degree there: ``None``.
    ``ControlAffine.relative_degree(h, points)`` is the same for a system object.
    """
    h = _col(h)
    n = x.shape[0]
    G = _input_matrix(g_list, n)
    points = _generic_points(n) if points is None else points
    max_order = n if max_order is None else max_order
    degrees = []
    for i in range(h.shape[0]):
        r_i = None
        Lfh = h[i]
        for r in range(1, max_order + 1):
            row = ca.mtimes(ca.jacobian(Lfh, x), G)
            if any(np.max(np.abs(v)) > tol for v in _numeric(row, x, points)):
                r_i = r
                break
            Lfh = lie_derivative(Lfh, f, x)
        degrees.append(r_i)
    return tuple(degrees)


@dataclass(frozen=True)
class Decoupling:
    """``y^{(r)} = P(x) + E(x) u`` (68).

    Attributes
    ----------
    P : expression (p, 1)
        ``L_f^{r_i} h_i``.
    E : expression (p, m)
        The decoupling matrix, rows ``[L_{g_1} L_f^{r_i-1} h_i … L_{g_m} L_f^{r_i-1} h_i]``.
    degrees : tuple[int, ...]
        The relative degrees used.
    """

    P: object
    E: object
    degrees: tuple


def decoupling_matrix(h, f, g_list, x, degrees) -> Decoupling:
    """``P(x)`` and ``E(x)`` of (68) for given relative degrees (see :func:`relative_degree`)."""
    h = _col(h)
    G = _input_matrix(g_list, x.shape[0])
    if len(degrees) != h.shape[0] or any(r is None or r < 1 for r in degrees):
        raise ValueError(f"need a relative degree >= 1 for each of the {h.shape[0]} outputs, got {degrees}")
    P, E = [], []
    for i, r in enumerate(degrees):
        Lf = lie_derivative(h[i], f, x, r - 1)
        E.append(ca.mtimes(ca.jacobian(Lf, x), G))
        P.append(lie_derivative(Lf, f, x))
    return Decoupling(ca.vertcat(*P), ca.vertcat(*E), tuple(degrees))


def io_linearising_feedback(decoupling: Decoupling, v):
    """``u = (EᵀE)⁻¹Eᵀ (ṽ - P)`` (69), so that ``y^{(r)} = ṽ`` (70) when E has full column rank.

    For square E this is ``E⁻¹(ṽ - P)``; for ``p > m`` (the point-ahead output (74)) it is the
    least-squares input, exact when ``ṽ - P`` lies in the range of E.
    """
    E, P = decoupling.E, decoupling.P
    rhs = _col(v) - P
    if E.shape[0] == E.shape[1]:
        return ca.solve(E, rhs)
    return ca.solve(ca.mtimes(E.T, E), ca.mtimes(E.T, rhs))


def tracking_input(reference_derivatives, error_derivatives, gains):
    """``ṽ = y_r^{(r)} + K_1 e^{(r-1)} + … + K_r e`` (72), giving the error dynamics (73).

    ``reference_derivatives`` is ``y_r^{(r)}``; ``error_derivatives`` is ``[e, ė, …, e^{(r-1)}]``;
    ``gains`` is ``[K_1, …, K_r]`` (matrices or scalars), ``K_1`` multiplying ``e^{(r-1)}``.
    """
    errs = list(error_derivatives)
    gains = list(gains)
    if len(errs) != len(gains):
        raise ValueError("need one gain per error derivative")
    out = _col(reference_derivatives)
    r = len(errs)
    for k, K in enumerate(gains):  # K_{k+1} multiplies e^{(r-1-k)}
        e = _col(errs[r - 1 - k])
        if isinstance(K, (ca.SX, ca.MX, ca.DM)) or np.ndim(K) == 2:
            out = out + ca.mtimes(K if isinstance(K, (ca.SX, ca.MX)) else ca.DM(K), e)
        else:  # scalar or per-component (diagonal) gain
            out = out + ca.DM(np.broadcast_to(np.asarray(K, float), (e.shape[0],))) * e
    return out


def unicycle():
    """The unicycle (58)-(59): ``q = [x, y, θ]``, ``q̇ = g_1 v + g_2 ω``, as a driftless ControlAffine."""
    q = ca.SX.sym("q", 3)
    th = q[2]
    G = ca.horzcat(ca.vertcat(ca.cos(th), ca.sin(th), 0), ca.vertcat(0, 0, 1))
    return ControlAffine(q, ca.SX.zeros(3, 1), G)


def point_ahead_output(q, D):
    """``y = [x + D cos θ, y + D sin θ, θ]`` (74) for the unicycle state ``q = [x, y, θ]``."""
    return ca.vertcat(q[0] + D * ca.cos(q[2]), q[1] + D * ca.sin(q[2]), q[2])


@dataclass(frozen=True)
class ChainedForm:
    """A coordinate change ``z = T(q)`` with its inverse and a static feedback ``w = β(q, u)``.

    Attributes
    ----------
    z : expression of q
        ``T(q)`` (62).
    q_of_z : casadi.Function
        The inverse ``q = T⁻¹(z)``.
    feedback : expression of (q, u)
        The original inputs ``w`` in terms of the new ``u`` (63).
    u : casadi.SX
        The new input symbol.
    """

    z: object
    q_of_z: ca.Function
    feedback: object
    u: ca.SX


def unicycle_chained_form(system: ControlAffine) -> ChainedForm:
    """(62)-(63): ``z = [θ, x cos θ + y sin θ, x sin θ - y cos θ]``, ``v = u_2 + z_3 u_1``, ``ω = u_1``.

    With :func:`transform_vector_field` the unicycle becomes (64):
    ``ż_1 = u_1, ż_2 = u_2, ż_3 = z_2 u_1``.
    """
    q = system.x
    x, y, th = q[0], q[1], q[2]
    z = ca.vertcat(th, x * ca.cos(th) + y * ca.sin(th), x * ca.sin(th) - y * ca.cos(th))
    zs = ca.SX.sym("z", 3)
    q_of_z = ca.Function("q_of_z", [zs], [ca.vertcat(zs[1] * ca.cos(zs[0]) + zs[2] * ca.sin(zs[0]),
                                                     zs[1] * ca.sin(zs[0]) - zs[2] * ca.cos(zs[0]),
                                                     zs[0])])
    u = ca.SX.sym("u", 2)
    feedback = ca.vertcat(u[1] + z[2] * u[0], u[0])
    return ChainedForm(z, q_of_z, feedback, u)


def transform_vector_field(T, x, xdot, x_of_z, z):
    """``ż = (∂T/∂x) ẋ`` expressed in the new coordinates ``z`` (substituting ``x = T⁻¹(z)``).

    ``x_of_z`` is a Function ``z -> x``; the result is an expression of ``z`` (and of any other
    symbols in ``xdot``, e.g. the new inputs).
    """
    zdot_x = ca.mtimes(ca.jacobian(T, x), xdot)
    return ca.substitute(zdot_x, x, x_of_z(z))


def dynamic_extension(system: ControlAffine, extend) -> tuple[ControlAffine, ca.SX]:
    """Put an integrator on the inputs ``extend`` (indices): ``w_j = ξ_j``, ``ξ̇_j`` the new input (80).

    Returns the extended system with state ``[x; ξ]`` and inputs ``[ξ̇_extended; w_others]`` (in
    that order), and the compensator state ``ξ``.  For the unicycle with ``extend = [0]`` this is
    ``v = ξ``, inputs ``[ã, ω]`` of (80)-(81).
    """
    extend = list(extend)
    others = [j for j in range(system.m) if j not in extend]
    xi = ca.SX.sym("xi", len(extend))
    xe = ca.vertcat(system.x, xi)
    Gx = system.G
    f = system.f + sum((Gx[:, j] * xi[k] for k, j in enumerate(extend)), ca.SX.zeros(system.n, 1))
    f = ca.vertcat(f, ca.SX.zeros(len(extend), 1))
    cols = [ca.vertcat(ca.SX.zeros(system.n, 1), ca.SX.eye(len(extend))[:, k]) for k in range(len(extend))]
    cols += [ca.vertcat(Gx[:, j], ca.SX.zeros(len(extend), 1)) for j in others]
    return ControlAffine(xe, f, ca.horzcat(*cols)), xi


@dataclass(frozen=True)
class DynamicFeedback:
    """The compensator (77)/(84) and the linearising coordinates (85) for an output η.

    Attributes
    ----------
    extended : ControlAffine
        The system with the compensator state appended (``[q; ξ]``).
    xi : casadi.SX
        The compensator state ξ.
    u : casadi.SX
        The new input (``η^{(r)} = u``, (83)/(87)).
    xi_dot : expression of (q, ξ, u)
        ``ξ̇ = a + b u`` (77); for the unicycle ``u_1 cos θ + u_2 sin θ`` (84).
    w : expression of (q, ξ, u)
        The original inputs ``w = c + d u``; for the unicycle ``[ξ, (u_2 cos θ - u_1 sin θ)/ξ]``.
    coordinates : expression of (q, ξ)
        ``z̃ = T(q, ξ) = [η; η̇; …]`` (85), in which the closed loop is the chain of integrators (86).
    decoupling : Decoupling
        ``η^{(r)} = P + E [ξ̇; w_others]`` on the extended system; E must be non-singular.
    """

    extended: ControlAffine
    xi: ca.SX
    u: ca.SX
    xi_dot: object
    w: object
    coordinates: object
    decoupling: Decoupling


def dynamic_feedback_linearisation(system: ControlAffine, eta, extend, degrees) -> DynamicFeedback:
    """Dynamic feedback linearisation (77)-(87) of ``system`` for the output ``η`` (78).

    The inputs ``extend`` get integrators (:func:`dynamic_extension`); on the extended system the
    output ``η`` has relative degrees ``degrees`` and a square decoupling matrix E (81).  The new
    input ``u`` enters through ``[ξ̇; w_others] = E⁻¹(u - P)`` (82), so ``η^{(r)} = u`` (83, with
    ERRATA 5).  For the unicycle, ``extend = [0]``, ``degrees = (2, 2)`` give (84)-(87); E is
    singular at ``ξ = 0`` (zero speed), as the thesis warns.
    """
    ext, xi = dynamic_extension(system, extend)
    dec = ext.decoupling(eta, degrees)
    if dec.E.shape[0] != dec.E.shape[1]:
        raise ValueError(f"decoupling matrix is {dec.E.shape}, not square: choose other outputs or extensions")
    u = ca.SX.sym("u", dec.E.shape[0])
    ue = ca.solve(dec.E, u - dec.P)
    k = len(list(extend))
    xi_dot = ue[:k]
    w = [None] * system.m
    for idx, j in enumerate(extend):
        w[j] = xi[idx]
    others = [j for j in range(system.m) if j not in list(extend)]
    for idx, j in enumerate(others):
        w[j] = ue[k + idx]
    eta = _col(eta)
    coords = ca.vertcat(*[lie_derivative(eta[i], ext.f, ext.x, order)
                          for order in range(max(degrees)) for i in range(eta.shape[0]) if order < degrees[i]])
    return DynamicFeedback(ext, xi, u, xi_dot, ca.vertcat(*w), coords, dec)
