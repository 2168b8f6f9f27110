"""Inverse-variance combination (Sec. 3.1) and the stacked-antenna geometry (Sec. 3.2)."""

import numpy as np
import pytest
from shelfscan_mrl.stacked import stack_jacobian, stack_two_lines
from shelfscan_mrl.variance import combine_candidates, weighted_median


def test_weighted_mean_is_the_papers_estimator():
    values = np.array([1.0, 2.0, 4.0])
    variances = np.array([1.0, 0.5, 2.0])
    combined = combine_candidates(values, variances, "weighted_mean")
    w = 1 / variances
    assert combined.value == pytest.approx((w * values).sum() / w.sum())
    assert combined.variance >= 1 / w.sum()
    assert combined.used == 3


def test_trimmed_combination_resists_unwrapping_slips_the_mean_does_not():
    rng = np.random.default_rng(0)
    values = rng.normal(1.0, 0.01, 400)
    values[:40] += 0.16  # 10 % of candidates from a profile that slipped by 2*pi (lambda/2)
    variances = np.full(400, 1e-4)
    trimmed = combine_candidates(values, variances, "trimmed")
    plain = combine_candidates(values, variances, "weighted_mean")
    assert abs(trimmed.value - 1.0) < 0.003
    assert abs(plain.value - 1.0) > 0.01
    assert 350 <= trimmed.used <= 360  # every slipped candidate cut, few genuine ones (3-sigma tails)


def test_weighted_median_follows_the_weights():
    assert weighted_median(np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0, 5.0])) == 2.0
    assert weighted_median(np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0, 1.0])) == 1.0


def test_cluster_variance_counts_a_shared_error_once_per_cluster():
    rng = np.random.default_rng(1)
    cluster = np.repeat(np.arange(8), 500)
    bias = rng.normal(0, 0.02, 8)  # each channel shares one error
    values = bias[cluster] + rng.normal(0, 0.001, cluster.size)
    variances = np.full(cluster.size, 1e-6)
    naive = combine_candidates(values, variances, "weighted_mean")
    clustered = combine_candidates(values, variances, "weighted_mean", cluster=cluster)
    assert np.sqrt(naive.variance) < 0.002
    assert 0.003 < np.sqrt(clustered.variance) < 0.02


def test_nothing_finite_gives_nan_not_an_exception():
    combined = combine_candidates(np.array([np.nan]), np.array([1.0]))
    assert np.isnan(combined.value) and combined.used == 0


@pytest.mark.parametrize("z_m", [0.35, 0.9, -0.2])  # Fig. 6 (a) 0 < z <= h, (b) z > h, (c) z <= 0
def test_two_parallel_lines_give_side_and_height(z_m):
    h_m, y_m = 0.7, 0.8
    rho_1, rho_2 = np.hypot(y_m, z_m), np.hypot(y_m, z_m - h_m)
    stacked = stack_two_lines(rho_1, rho_2, h_m)
    assert stacked.side_m == pytest.approx(y_m)
    assert stacked.height_m == pytest.approx(z_m)
    assert not stacked.clipped


def test_stack_jacobian_matches_finite_differences():
    rho, h_m, step = np.array([1.0, 0.9]), 0.7, 1e-7
    numeric = np.empty((2, 2))
    for k in range(2):
        up, down = rho.copy(), rho.copy()
        up[k] += step
        down[k] -= step
        a, b = stack_two_lines(*up, h_m), stack_two_lines(*down, h_m)
        numeric[:, k] = [(a.side_m - b.side_m) / (2 * step), (a.height_m - b.height_m) / (2 * step)]
    np.testing.assert_allclose(stack_jacobian(*rho, h_m), numeric, rtol=1e-5)


def test_inconsistent_distances_are_clipped_and_flagged():
    stacked = stack_two_lines(0.2, 1.5, 0.7)  # further from line 2 than line 1 plus h allows
    assert stacked.clipped and stacked.side_m == 0.0
