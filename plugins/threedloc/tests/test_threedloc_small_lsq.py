"""Eq. 8's own solver (small_lsq.py, array_fit's exact derivatives): the numbers scipy would give."""

import numpy as np
import pytest
from scipy.optimize import least_squares
from shelfscan_threedloc.array_fit import eq8_cost_derivatives, eq8_residuals, eq8_residuals_and_jacobian
from shelfscan_threedloc.small_lsq import bounded_newton


def _problem(seed: int = 0, n_tags: int = 5, n_points: int = 300):
    rng = np.random.default_rng(seed)
    rel = rng.normal(0.0, 0.1, (n_tags, 3))
    tag = np.sort(rng.integers(0, n_tags, n_points))
    x = rng.uniform(0.0, 2.0, n_points)
    y = rng.uniform(-1.0, 1.0, n_points)
    direction = np.array([1.0, 0.05, 0.0]) / np.hypot(1.0, 0.05)
    weight = rng.uniform(0.5, 2.0, n_points)
    return rel, tag, x, y, np.array([0.0, -1.0, 0.5]), direction, weight


@pytest.mark.parametrize("cos_residuals", [True, False])
def test_eq8_derivatives_match_central_differences(cos_residuals):
    rel, tag, x, y, start, direction, weight = _problem()
    args = (0.6, rel, x, y, tag, start, direction)
    theta = np.array([[1.0, 0.3, 0.7], [0.5, 0.2, -2.0]])
    cost, grad, hess, jtj = eq8_cost_derivatives(theta, *args, weight, cos_residuals)

    def f(t):
        return 0.5 * np.sum(eq8_residuals(t, *args, np.sqrt(weight), cos_residuals) ** 2)

    def g(t):
        return eq8_cost_derivatives(t[None], *args, weight, cos_residuals)[1][0]

    for k in range(theta.shape[0]):
        r, jac = eq8_residuals_and_jacobian(theta[k], *args, np.sqrt(weight), cos_residuals)
        steps = 1e-6 * np.eye(3)
        assert cost[k] == pytest.approx(f(theta[k]), rel=1e-12)
        np.testing.assert_allclose(
            grad[k], [(f(theta[k] + h) - f(theta[k] - h)) / 2e-6 for h in steps], rtol=1e-5, atol=1e-6
        )
        numeric_hess = np.stack([(g(theta[k] + h) - g(theta[k] - h)) / 2e-6 for h in steps], axis=1)
        np.testing.assert_allclose(hess[k], numeric_hess, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(jtj[k], jac[0].T @ jac[0], rtol=1e-12)


@pytest.mark.parametrize("cos_residuals", [True, False])
def test_bounded_newton_finds_scipys_optimum_with_and_without_active_bounds(cos_residuals):
    rel, tag, x, y, start, direction, weight = _problem(seed=3)
    # noiseless profiles of a known pose, then noise: the optimum sits near, not at, the truth
    truth = np.array([0.9, 0.4, 0.6])
    clean = eq8_residuals(truth, 0.6, rel, x, np.zeros_like(y), tag, start, direction, 1.0, cos_residuals)
    y = clean + np.random.default_rng(4).normal(0.0, 0.02, clean.shape)
    args = (0.6, rel, x, y, tag, start, direction)
    # the third start repeats the first: one of two starts at the same point stops, the other goes on
    x0 = np.array([[0.8, 0.5, 0.3], [1.0, 0.3, 0.9], [0.8, 0.5, 0.3]])
    for lower, upper in [
        (np.array([0.5, 0.0, -1.0]), np.array([1.3, 0.8, 2.0])),  # optimum inside
        (np.array([0.5, 0.0, -1.0]), np.array([1.3, 0.8, 0.5])),  # the angle held at its upper bound
    ]:
        sol = bounded_newton(
            lambda t: eq8_cost_derivatives(t, *args, weight, cos_residuals),
            x0,
            lower,
            upper,
            np.array([0.1, 0.1, 0.3]),
        )
        for k in range(2):
            ref = least_squares(
                eq8_residuals,
                np.clip(x0[k], lower, upper),
                bounds=(lower, upper),
                args=(*args, np.sqrt(weight), cos_residuals),
                x_scale=[0.1, 0.1, 0.3],
                xtol=1e-12,
                ftol=1e-12,
            )
            assert sol.cost[k] <= ref.cost * (1 + 1e-8)
            np.testing.assert_allclose(sol.x[k], ref.x, atol=1e-5)
            assert np.all(sol.x[k] >= lower) and np.all(sol.x[k] <= upper)
        assert sol.cost[2] >= sol.cost[0]  # the repeat stopped where it met the first
    assert sol.x[0, 2] == pytest.approx(0.5)
