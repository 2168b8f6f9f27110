"""The two-ray floor model (floor.py): its Jacobian and a joint fit that removes the floor's bias."""

import numpy as np
from shelfscan_mrl.floor import fit_two_ray, two_ray_phase_rad

WAVELENGTH_M = 299_792_458.0 / 920.625e6


def _tracks(n=1500):
    s = np.linspace(-1.0, 3.0, n)
    lower = np.column_stack([s, np.zeros(n), np.full(n, 0.5)])
    upper = np.column_stack([s, np.zeros(n), np.full(n, 1.2)])
    return np.vstack([lower, upper]), np.repeat([0, 1], n)


def test_two_ray_phase_reduces_to_free_space_and_its_jacobian_matches_finite_differences():
    xyz, line = _tracks(50)
    tag = np.array([1.0, 0.9, 0.8])
    lam = np.full(line.size, WAVELENGTH_M)
    free = two_ray_phase_rad(xyz, tag, lam, np.zeros(line.size), 0.0)
    np.testing.assert_allclose(free, 4 * np.pi * np.linalg.norm(xyz - tag, axis=1) / WAVELENGTH_M)
    gamma = np.where(line == 0, -0.4, -0.3)
    _, d_position, d_gamma = two_ray_phase_rad(xyz, tag, lam, gamma, 0.0, jacobian=True)
    step = 1e-6
    for c in range(3):
        e = np.eye(3)[c] * step
        numeric = (two_ray_phase_rad(xyz, tag + e, lam, gamma, 0.0) - two_ray_phase_rad(xyz, tag - e, lam, gamma, 0.0))
        np.testing.assert_allclose(d_position[:, c], numeric / (2 * step), rtol=1e-5, atol=1e-5)
    numeric = (two_ray_phase_rad(xyz, tag, lam, gamma + step, 0.0) - two_ray_phase_rad(xyz, tag, lam, gamma - step, 0.0))
    np.testing.assert_allclose(d_gamma, numeric / (2 * step), rtol=1e-5, atol=1e-6)


def test_joint_fit_recovers_a_tag_seen_through_a_floor_reflection():
    xyz, line = _tracks()
    tag = np.array([1.2, 1.1, 0.9])
    lam = np.full(line.size, WAVELENGTH_M)
    gamma = np.where(line == 0, -0.4, -0.35)
    rng = np.random.default_rng(0)
    theta = two_ray_phase_rad(xyz, tag, lam, gamma, 0.0) + np.where(line == 0, 1.0, -2.0) + rng.normal(0, 0.05, line.size)
    start = tag + np.array([0.02, -0.06, 0.08])  # what a free-space estimate might give
    fit = fit_two_ray(xyz, theta, np.full(line.size, 0.05), lam, line, line, start, 0.0)
    assert fit.converged
    assert np.linalg.norm(fit.position_m - tag) < 0.01
    np.testing.assert_allclose(fit.gamma, [-0.4, -0.35], atol=0.05)
