"""The posterior over flip states (orientation_posterior.py, ours) and the ambiguous orientation."""

import numpy as np
import pytest
from shelfscan.testing.boxes import make_pass
from shelfscan_threedloc.orientation_posterior import flip_posterior, likelihood_scale
from shelfscan_threedloc.plugin import ThreeDLocLocalizer, ThreeDLocParams
from shelfscan_threedloc.rigid_refine import (
    RigidReads,
    effective_read_count,
    rigid_likelihood,
    rigid_likelihood_and_gradient,
    rigid_reads,
)


def test_flip_posterior_is_a_softmax_whose_lobes_add_within_a_state():
    p = flip_posterior([np.array([0.80]), np.array([0.79, 0.79]), np.array([])], scale=100.0)
    # exp(80) : 2 exp(79) : 0
    expected = np.array([np.e, 2.0, 0.0]) / (np.e + 2.0)
    np.testing.assert_allclose(p, expected, rtol=1e-12)
    np.testing.assert_allclose(flip_posterior([np.array([0.5]), np.array([0.5])], 1e6), [0.5, 0.5])
    assert flip_posterior([np.array([])], 10.0).tolist() == [0.0]


def test_likelihood_scale_is_independent_reads_over_the_phase_variance():
    # L_max = 0.9: sigma^2 = 0.2 rad^2; 50 independent reads' worth: 250 nats per unit of L
    assert likelihood_scale(50.0, 0.9) == pytest.approx(250.0)
    assert likelihood_scale(50.0, 1.0) == pytest.approx(50.0 / 1e-4)  # the floor, not infinity


def _series_reads(n_series: int, n: int) -> RigidReads:
    k = n_series * n
    series = np.repeat(np.arange(n_series), n)
    return RigidReads(
        np.zeros((k, 3)),
        np.ones(k),
        np.ones(k, dtype=complex),
        series,
        series,
        None,
        np.tile(np.arange(n, dtype=float), n_series),
        series,
    )


def test_effective_read_count_of_white_noise_is_the_read_count_and_shrinks_with_correlation():
    rng = np.random.default_rng(3)
    reads = _series_reads(8, 2000)
    white = rng.normal(size=reads.n)
    assert effective_read_count(white, reads) == pytest.approx(reads.n, rel=0.25)
    rho = 0.8  # AR(1): tau = (1 + rho) / (1 - rho) = 9
    e = rng.normal(size=(8, 2000))
    x = np.zeros_like(e)
    for i in range(1, 2000):
        x[:, i] = rho * x[:, i - 1] + e[:, i]
    assert effective_read_count(x.reshape(-1), reads) == pytest.approx(reads.n / 9.0, rel=0.3)


def test_calibrated_reads_share_one_phase_across_channels():
    rng = np.random.default_rng(0)
    n = 400
    antenna = np.column_stack([np.linspace(-1, 1, n), np.zeros(n), np.full(n, 0.8)])
    tag = np.array([0.1, 1.2, 0.8])
    f = rng.choice(920.625e6 + 250e3 * np.arange(16), n)
    offsets = rng.uniform(0, 2 * np.pi, 16)[np.rint((f - 920.625e6) / 250e3).astype(int)]
    k = 4 * np.pi * f / 299_792_458.0
    phase = np.mod(k * np.linalg.norm(antenna - tag, axis=1) + offsets + 0.7, 2 * np.pi)
    args = (np.zeros(n, int), np.zeros(n, int), antenna, f, phase)
    per_channel = rigid_reads(*args)
    merged = rigid_reads(*args, offset_rad=offsets)
    assert per_channel.n_groups == 16 and merged.n_groups == 1
    at_truth = np.zeros((1, 3))
    assert rigid_likelihood(at_truth, tag, np.zeros((1, 3)), merged)[0] == pytest.approx(1.0, abs=1e-9)
    # uncalibrated offsets put in one group do not cohere
    wrong = rigid_reads(*args, offset_rad=np.zeros(n))
    assert rigid_likelihood(at_truth, tag, np.zeros((1, 3)), wrong)[0] < 0.5
    value, grad = rigid_likelihood_and_gradient(np.zeros(3), tag, np.zeros((1, 3)), merged)
    assert value == pytest.approx(1.0, abs=1e-9) and np.all(np.abs(grad) < 1e-6)


def test_a_clear_pass_gives_the_orientation_with_its_posterior():
    data, truth = make_pass("-x", 2.2, noise_rad=0.1, seed=1)
    (item,) = ThreeDLocLocalizer().localize(data, ThreeDLocParams()).items
    assert item.orientation is not None and item.orientation.up_axis == "-x"
    first = item.orientation_candidates[0]
    assert first.orientation.up_axis == "-x" and first.probability >= 0.95
    np.testing.assert_allclose(first.orientation.quaternion_xyzw, item.orientation.quaternion_xyzw)
    probs = [c.probability for c in item.orientation_candidates]
    assert sum(probs) <= 1 + 1e-9 and probs == sorted(probs, reverse=True)


def test_below_the_threshold_the_box_keeps_its_position_and_lists_candidates():
    # heavy phase noise: the likelihood no longer tells the flip states apart with confidence
    data, truth = make_pass("-x", 2.2, noise_rad=1.0, seed=1)
    result = ThreeDLocLocalizer().localize(data, ThreeDLocParams())
    (item,) = result.items
    assert item.orientation is None
    probs = [c.probability for c in item.orientation_candidates]
    assert len(probs) >= 2 and probs[0] < 0.95 and probs == sorted(probs, reverse=True)
    assert sum(probs) == pytest.approx(1.0, abs=0.01)
    assert np.all(np.isfinite(item.position_m)) and len(result.tags) > 0
    # the same pass with a lower bar: the most probable candidate becomes the orientation
    (lenient,) = ThreeDLocLocalizer().localize(data, ThreeDLocParams(orientation_min_probability=0.5)).items
    assert lenient.orientation is not None
    assert lenient.orientation.up_axis == lenient.orientation_candidates[0].orientation.up_axis
    np.testing.assert_allclose(lenient.position_m, item.position_m)
