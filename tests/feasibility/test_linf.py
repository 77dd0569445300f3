"""u_lp = min ‖u‖∞ s.t. Bu = ν (Section 3.5) against a brute force, and its degenerate cases."""

import itertools

import numpy as np
import pytest

from workbench.allocation.linf import linf_allocation, max_u_lp, u_lp, u_lp_many


def brute_force_u_lp(B, nu):
    """u_lp as the gauge of ν w.r.t. the zonotope Z = B[-1, 1]^N, by enumerating its facets.

    Every facet normal is orthogonal to k-1 columns of B; the support of Z in direction w is
    Σ_i |b_iᵀw|, so u_lp = max_w |wᵀν| / Σ_i |b_iᵀw| over those normals (B in general position).
    """
    k, N = B.shape
    best = 0.0
    for S in itertools.combinations(range(N), k - 1):
        _, _, Vt = np.linalg.svd(B[:, S].T)
        w = Vt[-1]
        best = max(best, abs(w @ nu) / np.abs(B.T @ w).sum())
    return best


@pytest.mark.parametrize("seed", range(12))
def test_u_lp_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 5))
    N = int(rng.integers(k + 1, 9))
    B = rng.normal(size=(k, N)) * rng.uniform(0.1, 3.0)
    nu = rng.normal(size=k) * rng.uniform(0.1, 20.0)
    res = linf_allocation(B, nu)
    ref = brute_force_u_lp(B, nu)
    assert res.value == pytest.approx(ref, rel=1e-7)
    assert np.allclose(B @ res.u, nu, atol=1e-8 * max(1, np.abs(nu).max()))
    assert np.abs(res.u).max() == pytest.approx(res.value, rel=1e-12)


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_batched_dual_equals_primal():
    rng = np.random.default_rng(7)
    Bs = rng.normal(size=(300, 4, 12))
    nus = rng.normal(size=(300, 4)) * 10
    many = u_lp_many(Bs, nus, chunk=64)
    one = np.array([u_lp(B, n) for B, n in zip(Bs, nus)])
    assert np.allclose(many, one, rtol=1e-7)


def test_zero_row_infeasible_or_dropped():
    rng = np.random.default_rng(3)
    B = rng.normal(size=(4, 8))
    B[2] = 0.0  # e.g. B_T = 0 when all velocities are equal
    nu = rng.normal(size=4)
    assert u_lp(B, nu) == np.inf  # the demand of a zero row cannot be met
    assert linf_allocation(B, nu).u is None
    nu[2] = 0.0
    reduced = np.delete(B, 2, axis=0), np.delete(nu, 2)
    assert u_lp(B, nu) == pytest.approx(brute_force_u_lp(*reduced), rel=1e-7)
    # the batched version takes the same path
    assert u_lp_many(np.stack([B, B]), np.stack([nu, nu + np.eye(4)[2]])).tolist()[1] == np.inf


def test_rank_deficient_inconsistent_is_inf():
    B = np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0]])
    assert u_lp(B, np.array([1.0, 3.0])) == np.inf
    assert u_lp(B, np.array([1.0, 2.0])) == pytest.approx(1 / 3)


@pytest.mark.slow  # many LPs (~4 s)
def test_max_u_lp_is_exact_with_pruning():
    rng = np.random.default_rng(11)
    Bs = rng.normal(size=(400, 4, 12))
    nus = rng.normal(size=(400, 4)) * rng.uniform(1, 10, size=(400, 1))
    exact = np.array([u_lp(B, n) for B, n in zip(Bs, nus)])
    upper = exact * rng.uniform(1.0, 1.6, size=400)  # any valid upper bounds
    value, arg = max_u_lp(Bs, nus, upper, sample_every=50)
    assert value == pytest.approx(exact.max(), rel=1e-9)
    assert arg == int(np.argmax(exact))
    assert max_u_lp(Bs, nus, np.full(400, np.inf))[0] == pytest.approx(exact.max(), rel=1e-9)


@pytest.mark.parametrize("k,N", [(2, 5), (3, 7), (4, 12), (5, 8)])
def test_facet_minors_equal_primal_lp(k, N):
    """u_lp by maximal minors of [ν, B] (u_lp_facets; Laplace expansion for k = 4, LU otherwise)
    equals HiGHS's primal LP, also where some facet column sets are degenerate (a repeated and a
    parallel column)."""
    from workbench.allocation.linf import u_lp_facets

    rng = np.random.default_rng(k * 100 + N)
    Bs = rng.normal(size=(40, k, N)) * rng.uniform(0.05, 5.0, size=(40, 1, 1))
    Bs[::3, :, 1] = Bs[::3, :, 0]  # repeated column: every facet set holding both is degenerate
    Bs[1::3, :, 2] = -2.5 * Bs[1::3, :, 0]
    nus = rng.normal(size=(40, k)) * rng.uniform(0.1, 20.0, size=(40, 1))
    lp = np.array([u_lp(B, n) for B, n in zip(Bs, nus)])
    assert np.allclose(u_lp_facets(Bs, nus), lp, rtol=1e-9, atol=0)


@pytest.mark.slow  # LPs along a closed-loop window
def test_face_upper_bounds_are_valid_and_tight_along_a_smooth_window():
    """The bounds from the samples' optimal faces never fall below u_lp (they are ‖u‖∞ of inputs
    meeting ν), and along a smooth B(t), ν(t) they equal it wherever the face does not change."""
    from workbench.allocation.linf import face_upper_bounds

    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 2.0, 600)
    B0, B1 = rng.normal(size=(2, 4, 12))
    n0, n1 = rng.normal(size=(2, 4))
    Bs = B0[None] + 0.5 * np.sin(t)[:, None, None] * B1[None]
    nus = 5 * (n0[None] + np.cos(2 * t)[:, None] * n1[None])
    exact = np.array([u_lp(B, n) for B, n in zip(Bs, nus)])
    bound = face_upper_bounds(Bs, nus, np.arange(0, 600, 25))
    assert np.all(bound >= exact * (1 - 1e-9))
    assert np.mean(bound <= exact * (1 + 1e-7)) > 0.9
    # random, unrelated instants: still valid (loose or inf), and max_u_lp still exact
    Bs2, nus2 = rng.normal(size=(200, 4, 12)), rng.normal(size=(200, 4))
    exact2 = np.array([u_lp(B, n) for B, n in zip(Bs2, nus2)])
    assert np.all(face_upper_bounds(Bs2, nus2, np.arange(0, 200, 25)) >= exact2 * (1 - 1e-9))
