"""Pairwise attraction and repulsion, eqs. (91)-(94) and (2), with ERRATA 1 and 2.

The internal input of agent ``i`` is (ERRATA 2: the physical sign)

.. math::  u^{in}_i = \\sum_{j \\ne i} g(x_i - x_j)
           = -\\sum_{j \\ne i} (x_i - x_j)\\,[g_a(\\|x_i - x_j\\|) - g_r(\\|x_i - x_j\\|)]

so agents attract when far apart and repel when close.  An interaction *family* supplies the two
magnitudes ``g_a(r)`` and ``g_r(r)`` as CasADi expressions of the distance ``r`` and of its own
symbolic parameters; new families subclass :class:`InteractionFamily`.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import casadi as ca


class InteractionFamily:
    """A choice of ``g_a`` and ``g_r`` in (92).

    Subclasses define :attr:`parameter_names` and :meth:`magnitudes`.
    """

    parameter_names: tuple[str, ...] = ()

    def magnitudes(self, r, params):
        """Return ``(g_a(r), g_r(r))`` for distance ``r`` and parameter symbols ``params``."""
        raise NotImplementedError

    def balance_distance(self, values: dict[str, float]) -> float:
        """Distance at which two isolated agents are in equilibrium, ``g_a = g_r``."""
        raise NotImplementedError

    def difference(self, r2, params):
        """``g_a(r) - g_r(r)`` as an expression of r² (families may give a cheaper form)."""
        g_a, g_r = self.magnitudes(ca.sqrt(r2), params)
        return g_a - g_r


@dataclass(frozen=True)
class InversePower(InteractionFamily):
    """Constant attraction and unbounded repulsion, (93)-(94): ``g_a = A/r``, ``g_r = B/r²``.

    The force between two agents has magnitude ``r (g_a - g_r) = A - B/r``, zero at ``r = B/A``.
    """

    parameter_names: tuple[str, ...] = ("A", "B")

    def magnitudes(self, r, params):
        A, B = params
        return A / r, B / r**2

    def balance_distance(self, values):
        return values["B"] / values["A"]

    def difference(self, r2, params):
        """``A/r - B/r² = (A r - B)/r²``: one division instead of two."""
        A, B = params
        return (A * ca.sqrt(r2) - B) / r2


@dataclass(frozen=True)
class Gaussian(InteractionFamily):
    """Gazi-Passino function (2) with ERRATA 1: ``g_a = a``, ``g_r = b exp(-r²/c)``.

    The balance distance is δ = sqrt(c ln(b/a)) (3), for b > a.
    """

    parameter_names: tuple[str, ...] = ("a", "b", "c")

    def magnitudes(self, r, params):
        a, b, c = params
        return a + 0 * r, b * ca.exp(-(r**2) / c)

    def balance_distance(self, values):
        import math

        return math.sqrt(values["c"] * math.log(values["b"] / values["a"]))


FAMILIES: dict[str, type[InteractionFamily]] = {"inverse-power": InversePower, "gaussian": Gaussian}


def internal_inputs(x, family: InteractionFamily, params):
    """Internal inputs ``u^in`` (91) with ERRATA 2, for positions ``x`` (n × M, one column an agent).

    Parameters
    ----------
    x : casadi.SX
        Positions, shape (n, M).
    family : InteractionFamily
        The g_a, g_r family.
    params : sequence of casadi.SX
        The family's parameters, in the order of ``family.parameter_names``.

    Returns
    -------
    casadi.SX
        ``u^in``, shape (n, M).  Each pair's force is computed once and applied with opposite
        signs, so ``Σ_i u^in_i = 0`` holds to rounding.
    """
    n, M = x.shape
    columns = [ca.SX.zeros(n, 1) for _ in range(M)]
    for i in range(M):
        for j in range(i + 1, M):
            y = x[:, i] - x[:, j]
            force = -y * family.difference(ca.sumsqr(y), params)  # g(x_i - x_j) of (92), acting on i
            columns[i] = columns[i] + force
            columns[j] = columns[j] - force
    return ca.horzcat(*columns)


def internal_inputs_neighbours(x, family: InteractionFamily, params, neighbours, cutoff):
    """u^in (91) over neighbour lists, for large swarms (MX; O(M·K) work and graph size O(K)).

    Parameters
    ----------
    x : casadi.MX
        Positions, shape (n, M).
    params : sequence
        The family's parameters (MX or numbers).
    neighbours : casadi.MX
        Indices (M·K,), agent-major: entries ``i·K .. i·K+K-1`` are candidate neighbours of agent
        i (0-based); unused slots hold ``i`` itself and contribute nothing.
    cutoff : float
        Pairs farther apart than this contribute nothing (the lists may hold more: a Verlet skin).

    Each ordered pair (i, j) in the lists contributes ``g(x_i - x_j)`` to agent i; with symmetric
    lists and the symmetric cut-off, Σ u^in = 0 still holds.  The neighbours' positions are
    gathered by index (K × M per coordinate) and one agent's sum is a scalar (SX) Function over its
    K slots, mapped over the agents (:func:`neighbour_sum`): compiled, the loop over an agent's
    slots runs in registers instead of as K × M temporaries per operation.
    """
    n, M = x.shape
    K = neighbours.numel() // M
    mine = [x[a, :] for a in range(n)]  # (1, M)
    theirs = [ca.reshape(x[a, :].T[neighbours], K, M) for a in range(n)]  # column i: x of i's neighbours
    args = [ca.vertcat(*mine), *theirs, ca.vertcat(*params)]
    return neighbour_sum(family, n, K, len(params), cutoff).map(M, "serial")(*args)


def internal_inputs_all_pairs(x, family: InteractionFamily, params):
    """u^in (91) over all pairs, for large swarms without a cut-off (MX; O(M²) work, graph size
    O(M)): each agent's sum (:func:`neighbour_sum`) runs over every agent, the positions passed
    whole (no gather; the agent itself is at distance zero and contributes nothing)."""
    n, M = x.shape
    return neighbour_sum(family, n, M, len(params), math.inf).map(M, "serial")(
        x, *[x[a, :].T for a in range(n)], ca.vertcat(*params))


def neighbour_sum(family: InteractionFamily, n: int, K: int, n_params: int, cutoff: float) -> ca.Function:
    """``(x_i (n), x_nb per coordinate (K each), params) -> u^in_i (n)``: one agent's sum of
    ``g(x_i - x_j)`` (92) over its K list slots, those closer than ``cutoff`` and not at distance
    zero (an unused slot holds the agent itself)."""
    xi = ca.SX.sym("x_i", n)
    nb = [ca.SX.sym(f"x_nb{a}", K) for a in range(n)]
    pr = ca.SX.sym("params", n_params)
    da = [xi[a] - nb[a] for a in range(n)]  # (K,) per coordinate
    r2 = sum(d**2 for d in da)
    factor = pair_law(family, n_params, cutoff).map(K)(r2.T, pr).T  # each slot's law, expanded in SX
    out = ca.vertcat(*[-ca.sum1(d * factor) for d in da])
    return ca.Function("neighbour_sum", [xi, *nb, pr], [ca.cse(out)])


def pair_law(family: InteractionFamily, n_params: int, cutoff: float) -> ca.Function:
    """``(r², params) -> factor`` (SX, elementwise in r²): ``g_a - g_r`` of (92) for a pair at
    squared distance r² > 0 closer than ``cutoff``, else 0 (distance zero: an unused list slot or
    the agent itself), so that ``g(x_i - x_j) = -(x_i - x_j)·factor``.  The one pair law of the
    large-swarm kernels: :func:`neighbour_sum` (MX) and the compiled C of
    :mod:`workbench.codegen.pairs`."""
    r2, pr = ca.SX.sym("r2"), ca.SX.sym("params", n_params)
    real = (r2 > 0) * (r2 < cutoff**2)
    factor = family.difference(r2 + (1 - real), [pr[k] for k in range(n_params)]) * real  # r2 + 1 where unused
    return ca.Function("pair_law", [r2, pr], [factor], ["r2", "params"], ["factor"])
