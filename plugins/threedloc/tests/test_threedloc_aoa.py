"""Eq. 2-3 and Theorem 1 on exact geometry."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shelfscan_threedloc.aoa import aoa_from_pairs, cot_of_cos, pair_indices, wavelength_m
from shelfscan_threedloc.cotline import fit_cot_line, refine_in_cos

F_HZ = np.array([920.625e6, 921.125e6, 922.375e6])


def _reads(x0_m, d0_m, n=400, length_m=1.2, seed=0):
    rng = np.random.default_rng(seed)
    along = np.sort(rng.uniform(0.0, length_m, n))
    channel = (np.floor(along / 0.05).astype(int)) % F_HZ.size  # hop every 5 cm of travel
    lam = wavelength_m(F_HZ[channel])
    d = np.hypot(along - x0_m, d0_m)
    offset = rng.uniform(0, 2 * np.pi, F_HZ.size)
    phase = (4 * np.pi * d / lam + offset[channel]) % (2 * np.pi)
    return along, channel, lam, phase


def test_pairs_stay_within_channel_and_quarter_wavelength():
    along, channel, lam, _ = _reads(0.5, 1.0)
    i, j = pair_indices(along, channel, lam / 4, 0.0)
    assert i.size > 0
    assert np.all(channel[i] == channel[j])
    assert np.all(np.abs(along[j] - along[i]) <= lam[i] / 4 + 1e-12)
    assert np.all(i != j)


def test_min_spacing_drops_close_pairs():
    along, channel, lam, _ = _reads(0.5, 1.0)
    i, j = pair_indices(along, channel, lam / 4, 0.02)
    assert np.all(np.abs(along[j] - along[i]) >= 0.02)


def test_every_pair_on_its_own_channel_gives_nothing():
    along = np.linspace(0, 1, 50)
    i, _j = pair_indices(along, np.arange(50), 0.08, 0.0)
    assert i.size == 0


@settings(max_examples=25, deadline=None)
@given(x0=st.floats(0.1, 1.1), d0=st.floats(0.4, 2.0))
def test_noiseless_cot_line_recovers_foot_and_distance(x0, d0):
    along, channel, lam, phase = _reads(x0, d0)
    i, j = pair_indices(along, channel, lam / 4, 0.01)
    x, cos, w = aoa_from_pairs(along, phase, lam, i, j)
    ok = np.abs(cos) < 0.999
    x, cot, w = x[ok], cot_of_cos(cos[ok]), w[ok]
    # Theorem 1 holds pointwise, up to the far-field approximation of Eq. 3.
    assert np.max(np.abs(cot - (x0 - x) / d0)) < 0.01
    for weight in (None, w):
        line = fit_cot_line(x, cot, weight)
        assert line.ok
        assert abs(line.foot_m - x0) < 0.002
        assert abs(line.distance_m - d0) < 0.005


def test_reversed_sweep_gives_the_same_tag():
    along, channel, lam, phase = _reads(0.4, 0.9)
    rev = slice(None, None, -1)
    i, j = pair_indices(along[rev], channel[rev], lam[rev] / 4, 0.01)
    x, cos, _ = aoa_from_pairs(along[rev], phase[rev], lam[rev], i, j)
    cot = cot_of_cos(cos)
    line = fit_cot_line(x, cot)
    assert line.foot_m == pytest.approx(0.4, abs=0.002)
    assert line.distance_m == pytest.approx(0.9, abs=0.005)


def test_rising_line_is_not_a_tag():
    x = np.linspace(0, 1, 30)
    line = fit_cot_line(x, 0.5 * x)
    assert not line.ok


def _noisy_distance_errors(seed, x0_m=0.9, d0_m=1.4, noise_rad=0.2):
    rng = np.random.default_rng(seed)
    channels_hz = 920.625e6 + 0.25e6 * np.arange(16)
    along = np.sort(rng.uniform(0.0, 1.8, 900))
    channel = (np.floor(along / 0.06).astype(int) * 7) % 16  # hop every 6 cm of travel
    lam = wavelength_m(channels_hz[channel])
    d = np.hypot(along - x0_m, d0_m)
    offset = rng.uniform(0, 2 * np.pi, 16)
    phase = (4 * np.pi * d / lam + offset[channel] + rng.normal(0, noise_rad, along.size)) % (2 * np.pi)
    i, j = pair_indices(along, channel, lam / 4, 0.01)
    x, cos, w = aoa_from_pairs(along, phase, lam, i, j)
    cot = cot_of_cos(cos)
    ok = np.isfinite(cot)
    plain = fit_cot_line(x[ok], cot[ok])
    refined = refine_in_cos(x, cos, w, fit_cot_line(x[ok], cot[ok], w[ok]))
    return plain.distance_m - d0_m, refined.distance_m - d0_m


def test_cos_refinement_removes_most_of_the_cot_fits_noise_bias():
    # Phase noise inflates |cot| at the sweep's ends, so Eq. 6's plain fit comes out too close.
    errors = np.array([_noisy_distance_errors(seed) for seed in range(6)])
    plain_bias, refined_bias = errors.mean(axis=0)
    assert plain_bias < -0.12
    assert abs(refined_bias) < 0.5 * abs(plain_bias)
