"""The closest approach of a step, as a reduction inside the step Function.

Every step's log (:data:`workbench.simulation.engine.LOG_FIELDS`) carries, per *group* of bodies
(:data:`GROUPS`: the swarm's members, and the robots of Chapter 5), the smallest distance between
two of them and the pair, ``[d_min, i, j]`` with ``0 <= i < j`` (0-based; NaN for a group the
system does not have).  It is measured at the state each step starts from (``t_k = k·dt``, before
the step's reset), so with the run's end state the log covers every ``t_k`` of a run -- the same
states the trajectory rows hold with ``output_every = 1``, whatever ``output_every`` is.

The pair is carried in the log (the argmin of the reduction), not recovered afterwards.

Three forms, one per way the step is built:

* :func:`closest_pair_sx` -- a scalar (SX) graph over all M(M−1)/2 pairs (small swarms; the lane
  kernels vectorise it with the rest of the step, bit for bit);
* :func:`closest_pair_all_mx` -- over all pairs for large swarms without a cut-off (work O(M²),
  as their u^in): a scalar scan of one agent's M − 1 others, mapped over the agents;
* :func:`closest_pair_neighbours` -- over the Verlet neighbour lists of a cut-off interaction
  (:class:`~workbench.systems.energetic.NeighbourLists`; work O(M·K), linear in M): the same scan
  over an agent's K list slots.  The lists hold
  every pair within ``r_c + skin`` and stay valid over a chunk (the engine redoes a chunk over
  which they went stale), so every pair closer than r_c at any step is listed: the minimum over
  the listed pairs **is the exact minimum whenever it is below the cut-off r_c**.  When it is not,
  the true minimum is at least r_c too (a closer pair would be listed), and the value reported is
  an upper bound of it (the closest listed pair).

Squared distances are compared and the root taken once (√ is monotone and correctly rounded, so
this is the minimum of the distances themselves); ties go to the first pair in the scan order.
"""

from __future__ import annotations

import math

import casadi as ca

#: the groups of bodies whose closest approach the log carries, in order
GROUPS = ("members", "robots")
#: log rows per group: d_min, i, j
ROWS_PER_GROUP = 3
#: rows of the log the separation takes
SIZE = ROWS_PER_GROUP * len(GROUPS)


def closest_pair_sx(X) -> list:
    """``[d_min, i, j]`` over all pairs of the columns of ``X`` (SX, n × M), i < j 0-based."""
    n, M = X.shape
    if M < 2:
        return [ca.SX(math.nan), ca.SX(math.nan), ca.SX(math.nan)]
    best, bi, bj = None, None, None
    for i in range(M):
        for j in range(i + 1, M):
            d2 = ca.sumsqr(X[:, i] - X[:, j]) if n > 1 else (X[0, i] - X[0, j]) ** 2
            if best is None:
                best, bi, bj = d2, ca.SX(float(i)), ca.SX(float(j))
                continue
            closer = d2 < best
            best = ca.if_else(closer, d2, best)
            bi = ca.if_else(closer, float(i), bi)
            bj = ca.if_else(closer, float(j), bj)
    return [ca.sqrt(best), bi, bj]


def closest_pair_all_mx(X) -> list:
    """``[d_min, i, j]`` over all pairs of the columns of ``X`` (MX, n × M): each agent's scan
    (:func:`_closest_slot`) runs over every agent, the positions passed whole (no gather)."""
    n, M = X.shape
    me = ca.DM(list(range(M))).T
    d2, slot = _closest_slot(n, M).map(M, "serial")(X, *[X[a, :].T for a in range(n)], me, me.T)
    best = ca.mmin(d2)
    i = ca.find(d2.T == best)
    j = slot[i]
    return [ca.sqrt(best), ca.fmin(i, j), ca.fmax(i, j)]


def closest_pair_neighbours(X, neighbours) -> list:
    """``[d_min, i, j]`` over the pairs of neighbour lists ``neighbours`` (M·K,, agent-major,
    unused slots holding the agent itself, as :func:`workbench.models.interaction.internal_inputs_neighbours`).
    Exact below the cut-off (see the module docstring).

    Each agent's closest listed neighbour is a scalar (SX) scan over its K slots
    (:func:`_closest_slot`, mapped over the agents), then the least of the M; ties go to the first
    agent, and within it to the first slot, as in a scan of the K × M slots in column-major order."""
    n, M = X.shape
    K = neighbours.numel() // M
    theirs = [ca.reshape(X[a, :].T[neighbours], K, M) for a in range(n)]
    me = ca.DM(list(range(M))).T
    d2, slot = _closest_slot(n, K).map(M, "serial")(X, *theirs, me, ca.reshape(neighbours, K, M))
    best = ca.mmin(d2)
    i = ca.find(d2.T == best)
    j = neighbours[i * K + slot[i]]
    return [ca.sqrt(best), ca.fmin(i, j), ca.fmax(i, j)]


def _closest_slot(n: int, K: int) -> ca.Function:
    """``(x_i (n), x_nb per coordinate (K each), i, nb (K)) -> (d², slot)``: agent i's closest
    listed neighbour (slots holding i itself are skipped; strict ``<``: the first slot on ties)."""
    xi, me, nb = ca.SX.sym("x_i", n), ca.SX.sym("i"), ca.SX.sym("nb", K)
    theirs = [ca.SX.sym(f"x_nb{a}", K) for a in range(n)]
    r2 = sum((xi[a] - theirs[a]) ** 2 for a in range(n))
    best, slot = ca.SX(math.inf), ca.SX(0.0)
    for s in range(K):
        d2 = ca.if_else(nb[s] == me, math.inf, r2[s])
        closer = d2 < best
        best = ca.if_else(closer, d2, best)
        slot = ca.if_else(closer, float(s), slot)
    return ca.Function("closest_slot", [xi, *theirs, me, nb], ca.cse([best, slot]))


def separation_function(sym, nz: int, n_p: int, groups, inline: bool = False) -> ca.Function:
    """``(z, p) -> [d_min, i, j] per group of GROUPS`` (``SIZE`` × 1) for the engine's step.

    ``groups`` lists, per group of :data:`GROUPS` (or None where the system has none), a function
    ``(z, p) -> [d_min, i, j]`` of the symbols (built with one of the forms above).  ``inline``:
    an MX Function inlined where called (a large swarm's: its pair kernel call is shared with the
    step's u^in, :mod:`workbench.codegen.pairs`)."""
    z, p = sym.sym("z", nz), sym.sym("p", n_p)
    out = []
    groups = list(groups) + [None] * (len(GROUPS) - len(groups))
    for g in groups:
        out.extend(g(z, p) if g is not None else [math.nan] * ROWS_PER_GROUP)
    expr = ca.vertcat(*out)
    if sym is ca.SX:
        expr = ca.cse(expr)
    return ca.Function("separation", [z, p], [expr], ["z", "p"], ["separation"], {"always_inline": inline})


__all__ = ["GROUPS", "ROWS_PER_GROUP", "SIZE", "closest_pair_sx", "closest_pair_all_mx", "closest_pair_neighbours",
           "separation_function"]
