"""Planes (150) over the grid: tight LP plane, least squares, thesis plane."""

import numpy as np
import pytest

from workbench.feasibility.fit import THESIS, fit_planes, tight_plane


def grid(seed=0):
    rng = np.random.default_rng(seed)
    T, J = np.meshgrid(np.linspace(5, 20, 7), np.linspace(5, 20, 7))
    T, J = T.ravel(), J.ravel()
    u = 10 + 1.2 * T - 0.3 * J + rng.normal(scale=0.8, size=T.size) + 0.02 * (T - 12) ** 2
    return T, J, u


def test_tight_plane_bounds_every_point_and_is_lowest():
    T, J, u = grid()
    fit = fit_planes(T, J, u)
    c = fit["tight"]
    plane = c["c0"] + c["c1"] * T + c["c2"] * J
    assert np.all(plane >= u)
    assert fit["tight"]["max_violation"] == 0.0
    assert c["c1"] > 0 > c["c2"]
    # an LP vertex: three points touch the plane
    assert np.sum(np.isclose(plane, u, atol=1e-7)) >= 3
    # lower (in total height) than the least-squares plane lifted onto the points
    ls = fit["least_squares"]
    lifted = ls["c0"] + ls["max_violation"] + ls["c1"] * T + ls["c2"] * J
    assert plane.sum() <= lifted.sum() + 1e-9
    assert ls["max_violation"] > 0  # least squares lies below some points


def test_exact_plane_is_recovered():
    T, J, _ = grid()
    u = 12.0 + 1.45 * T - 0.20 * J
    c = tight_plane(T, J, u)
    assert (c["c0"], c["c1"], c["c2"]) == pytest.approx((12.0, 1.45, -0.20), abs=1e-8)
    assert fit_planes(T, J, u)["thesis"]["max_violation"] == pytest.approx(0.0, abs=1e-9)


def test_thesis_plane_is_evaluated_on_the_same_points():
    T, J = np.array([5.0, 20.0, 5.0, 20.0]), np.array([5.0, 5.0, 20.0, 20.0])
    u = np.array([20.0, 30.0, 10.0, 50.0])
    th = fit_planes(T, J, u)["thesis"]
    assert (th["c0"], th["c1"], th["c2"]) == (THESIS["c0"], THESIS["c1"], THESIS["c2"])
    assert th["max_violation"] == pytest.approx(50.0 - (12 + 1.45 * 20 - 0.2 * 20))


def test_degenerate_grid_has_no_plane():
    fit = fit_planes([5.0, 5.0], [5.0, 20.0], [10.0, 8.0], excluded=1)
    assert fit["tight"] is None and fit["least_squares"] is None and "note" in fit
    assert fit["n_excluded"] == 1
