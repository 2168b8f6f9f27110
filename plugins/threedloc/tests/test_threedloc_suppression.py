"""Algorithm 1: bursts of outliers go, clean profiles stay."""

import numpy as np
from shelfscan_threedloc.cotline import fit_cot_line
from shelfscan_threedloc.suppression import continuity_rule, split_windows, suppress_multipath

X0_M, D0_M = 0.55, 1.2


def _profile(seed=0, n=1500, noise=0.03):
    rng = np.random.default_rng(seed)
    x = np.sort(rng.uniform(0.0, 1.2, n))
    cot = (X0_M - x) / D0_M + rng.normal(0, noise, n)
    return x, cot, rng


def test_continuity_rule_fills_the_gap_between_removed_windows():
    removed = np.array([0, 1, 0, 1, 0, 0, 1, 0, 0, 1], dtype=bool)
    out = continuity_rule(removed)
    assert out.tolist() == [0, 1, 1, 1, 0, 0, 1, 0, 0, 1]
    assert not continuity_rule(np.zeros(5, bool)).any()


def test_windows_are_consecutive_and_of_the_given_width():
    x = np.array([0.0, 0.1, 0.149, 0.15, 0.31, 0.9])
    window, k = split_windows(x, 0.15)
    assert window.tolist() == [0, 0, 0, 1, 2, 6]
    assert k == 7


def test_clean_profile_is_left_alone():
    for seed in range(5):
        x, cot, _ = _profile(seed)
        sup = suppress_multipath(x, cot)
        assert sup.keep.all(), f"seed {seed}: removed windows {np.nonzero(sup.removed)[0]}"


def test_injected_burst_is_removed_and_the_line_recovers():
    x, cot, rng = _profile(1)
    burst = (x > 0.30) & (x < 0.62)
    # Multipath: a continuous run of points whose cot wanders off the line (Observation 1).
    cot_bad = cot.copy()
    cot_bad[burst] += 0.6 * np.sin(2 * np.pi * (x[burst] - 0.30) / 0.2) + rng.normal(0, 0.2, burst.sum())
    sup = suppress_multipath(x, cot_bad)
    assert sup.keep[~burst].mean() > 0.8
    assert sup.keep[burst].mean() < 0.2
    dirty = fit_cot_line(x, cot_bad)
    clean = fit_cot_line(x[sup.keep], cot_bad[sup.keep])
    err_dirty = abs(dirty.foot_m - X0_M) + abs(dirty.distance_m - D0_M)
    err_clean = abs(clean.foot_m - X0_M) + abs(clean.distance_m - D0_M)
    assert err_clean < 0.5 * err_dirty
    assert err_clean < 0.03


def test_bare_svm_rejects_clean_windows_which_the_guards_prevent():
    # Without the guards a one-class SVM rejects about nu of its training points, even clean ones.
    x, cot, _ = _profile(2)
    bare = suppress_multipath(x, cot, window_m=0.05, nu=0.2, min_relative_deviation=0.0, min_sigmas=0.0)
    assert bare.n_removed_windows > 0
    guarded = suppress_multipath(x, cot, window_m=0.05, nu=0.2)
    assert guarded.n_removed_windows == 0
