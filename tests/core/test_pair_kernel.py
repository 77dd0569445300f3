"""The compiled pair kernel of large swarms (workbench.codegen.pairs) against its MX forms: u^in
(91) to rounding, the closest pair exactly (the same squared distances compared in the same
order), over neighbour lists and all pairs, for both interaction families, with lists of every
fill, unused slots, ties, coincident agents and NaN; and the step's graph holds one call of it
at the step's starting state."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from workbench.codegen import compile as codegen
from workbench.codegen import pairs
from workbench.models.interaction import FAMILIES, internal_inputs_all_pairs, internal_inputs_neighbours, pair_law
from workbench.simulation.separation import closest_pair_all_mx, closest_pair_neighbours

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="needs a C compiler")

PARAMS = {"inverse-power": [0.2, 0.3], "gaussian": [0.4, 1.5, 2.0]}


def _reference(family, n, M, K, cutoff):
    """The MX forms as one Function with the kernel's signature."""
    npar = len(family.parameter_names)
    x, p, nb = ca.MX.sym("x", n, M), ca.MX.sym("p", npar), ca.MX.sym("nb", M * K)
    ps = [p[k] for k in range(npar)]
    if K:
        outs = [internal_inputs_neighbours(x, family, ps, nb, cutoff), ca.vertcat(*closest_pair_neighbours(x, nb))]
    else:
        outs = [internal_inputs_all_pairs(x, family, ps), ca.vertcat(*closest_pair_all_mx(x))]
    return ca.Function("ref", [x, p, nb], outs)


def _lists(x, K, radius, rng):
    """Neighbour lists of the kernel's layout: each agent's others within ``radius`` (at most K, in
    a random order), then itself in the unused slots."""
    M = x.shape[1]
    out = np.empty((M, K))
    for i in range(M):
        d = np.linalg.norm(x - x[:, [i]], axis=0)
        others = [j for j in rng.permutation(M) if j != i and d[j] <= radius][:K]
        out[i] = others + [i] * (K - len(others))
    return out.ravel()


def _compare(family_name, n, M, K, x, lists, cutoff):
    family = FAMILIES[family_name]()
    built = pairs.kernel(pair_law(family, len(family.parameter_names), cutoff), n, M, K)
    assert built is not None
    kernel = built[0]
    ref = _reference(family, n, M, K, cutoff)
    p = PARAMS[family_name]
    got, want = kernel(x, p, lists), ref(x, p, lists)
    u, u_ref = np.asarray(got[0]), np.asarray(want[0])
    scale = max(1.0, np.abs(u_ref[np.isfinite(u_ref)]).max(initial=0.0))
    np.testing.assert_array_equal(np.isnan(u), np.isnan(u_ref))
    ok = ~np.isnan(u_ref)
    # each agent's sum in W partial sums instead of one: rounding of at most K terms of size <= scale
    assert np.abs(u[ok] - u_ref[ok]).max(initial=0.0) <= 1e-14 * max(K, M) * scale
    np.testing.assert_array_equal(np.asarray(got[1]), np.asarray(want[1]))  # closest pair: the same bits
    return np.asarray(got[1]).ravel()


@pytest.mark.parametrize("family", sorted(PARAMS))
@pytest.mark.parametrize("n,M,K", [(2, 37, 13), (2, 64, 16), (3, 29, 11), (1, 9, 8)])
def test_lists_equal_the_mx_forms(family, n, M, K):
    """Lists of every fill (full, partly used, empty), K and M not multiples of the lane width."""
    rng = np.random.default_rng(M * 10 + K)
    x = rng.uniform(-3, 3, (n, M))
    lists = _lists(x, K, 2.5, rng)
    _compare(family, n, M, K, x, lists, 2.0)


@pytest.mark.parametrize("family", sorted(PARAMS))
@pytest.mark.parametrize("n,M", [(2, 37), (2, 8), (3, 21), (2, 2)])
def test_all_pairs_equal_the_mx_forms(family, n, M):
    rng = np.random.default_rng(M)
    x = rng.uniform(-3, 3, (n, M))
    _compare(family, n, M, 0, x, np.zeros(0), math.inf)


def test_ties_coincident_agents_and_nan():
    """Two pairs at the same least distance (the first in the scan wins), two agents at one point
    (distance zero: no force, the closest pair at 0), a NaN position (u^in NaN where it is listed),
    and no pair at all."""
    rng = np.random.default_rng(5)
    M, K = 20, 9
    x = np.vstack([np.arange(M) % 5, np.arange(M) // 5]).astype(float)  # a unit grid: exact distances
    x[:, 3] = x[:, 2] + [0.25, 0.0]
    x[:, 11] = x[:, 10] + [0.0, 0.25]  # the same squared distance as (2, 3), exactly
    lists = _lists(x, K, 3.0, rng)
    assert list(_compare("inverse-power", 2, M, K, x, lists, 2.0)[1:]) == [2.0, 3.0]
    _compare("inverse-power", 2, M, 0, x, np.zeros(0), math.inf)
    x[:, 7] = x[:, 6]
    assert _compare("inverse-power", 2, M, K, x, _lists(x, K, 1.1, rng), 2.0)[0] == 0.0  # every neighbour listed
    x[0, 4] = np.nan
    _compare("gaussian", 2, M, K, x, _lists(x, K, 3.0, rng), 2.0)
    far = np.vstack([np.arange(5) * 10.0, np.zeros(5)])  # nobody in anybody's list
    closest = _compare("inverse-power", 2, 5, 4, far, np.repeat(np.arange(5.0), 4), 2.0)
    assert closest[0] == math.inf


def test_the_step_calls_the_kernel_once_at_its_starting_state():
    """The controller, RK4's first stage and the closest approach share one call: four a step
    with RK4 (one a stage), one with Euler.  A swarm small enough to be compiled whole links the
    kernel's C into its step's library, and runs as the interpreted MX forms do (to 1e-12)."""
    from collections import Counter

    from workbench.config.scenario import load_scenario
    from workbench.config.settings import Compile
    from workbench.systems.closed_loop import ClosedLoop

    for integrator, calls in (("rk4", 4), ("euler", 1)):
        sc = load_scenario("swarm-1000", {"agents.count": 60, "agents.x0": {"disc": {"centre": [0, 0], "radius": 3.5}},
                                          "targets.J_des": 60 * 3.5**2 / 4, "simulation.integrator": integrator,
                                          "simulation.t_final": 0.2})
        jit = ClosedLoop(sc, compile=Compile.JIT)
        step = jit.engine.step  # symbolic
        names = Counter(step.instruction_MX(k).which_function().name()
                        for k in range(step.n_instructions()) if step.instruction_id(k) == ca.OP_CALL)
        assert names[pairs.NAME] == calls, names
        a, b = jit.run(), ClosedLoop(sc, compile=Compile.NONE).run()
        assert a.completed and b.completed
        assert np.abs(a.x - b.x).max() < 1e-12 * np.abs(b.x).max()
        np.testing.assert_array_equal(a.step_min_pair, b.step_min_pair)


def test_the_cache_serves_what_was_built():
    """``cached_only`` (the ``auto`` policy of a short run) finds the library a build made, and
    nothing for a kernel not built yet."""
    family = FAMILIES["inverse-power"]()
    law = pair_law(family, 2, 2.0)
    assert pairs.kernel(law, 2, 23, 7, cached_only=True) is None
    built = pairs.kernel(law, 2, 23, 7)
    cached = pairs.kernel(law, 2, 23, 7, cached_only=True)
    assert built is not None and cached is not None and cached[1] == built[1]
