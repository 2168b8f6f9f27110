"""The core's pass calibration: known offsets are recovered from noiseless reads."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shelfscan.localize.calibration import (
    CalibrationParams,
    calibrate,
    combine_with_prior,
    known_offsets,
    reference_calibration,
    self_calibration,
    solve_cell_offsets,
    summary,
)
from shelfscan.localize.prepare import build_pass_data

from tests.localize.calibration_scene import CHANNELS_HZ, PORT_HEIGHT_M, gauge_free_error_rad, make_cal_scene


def _data(scene, pass_id="P-1"):
    return build_pass_data(pass_id, scene.reads, scene.layout)


def _all_cells_present(cal):
    return {(int(p), float(f)) for p, f in zip(cal.antenna_port, cal.frequency_hz, strict=True)} == {
        (p, float(f)) for p in PORT_HEIGHT_M for f in CHANNELS_HZ
    }


def test_reference_tags_recover_known_offsets_up_to_one_constant_per_antenna():
    scene = make_cal_scene(seed=3)
    cal = reference_calibration(_data(scene))
    assert cal.source == "reference_tags"
    assert cal.modulus_rad == pytest.approx(2 * np.pi)
    assert _all_cells_present(cal)
    for port, error in gauge_free_error_rad(cal, scene).items():
        assert np.max(np.abs(error)) < 1e-6, port
    assert np.all(cal.residual_rad < 1e-6)
    assert np.all(cal.sigma_rad < 1e-6)
    assert set(cal.row_source) == {"reference_tags"}
    assert cal.outlier_reference_epcs == ()


def test_reference_tags_with_pi_flips_give_offsets_mod_pi():
    scene = make_cal_scene(seed=4, pi_flips=True)
    cal = reference_calibration(_data(scene))
    assert cal.modulus_rad == pytest.approx(np.pi)
    assert _all_cells_present(cal)
    for port, error in gauge_free_error_rad(cal, scene, modulus=np.pi).items():
        assert np.max(np.abs(error)) < 1e-6, port
    # mod 2 pi they are not determined: forcing single phases gives a poor fit
    forced = reference_calibration(_data(scene), CalibrationParams(pi_ambiguity="off"))
    assert np.median(forced.residual_rad) > 0.5


@pytest.mark.parametrize("moved_m", [[0.3, 0.0, 0.0], [0.0, 0.3, 0.0]])
def test_a_moved_reference_tag_is_flagged_and_left_out(moved_m):
    scene = make_cal_scene(seed=5, moved_m=np.array(moved_m))
    cal = reference_calibration(_data(scene))
    assert cal.outlier_reference_epcs == ("E2000000000000000000F000",)
    for port, error in gauge_free_error_rad(cal, scene).items():
        assert np.max(np.abs(error)) < 1e-6, port


def test_no_reference_tags_self_calibration_recovers_offsets_up_to_the_gauge():
    scene = make_cal_scene(seed=6, n_refs=0, n_tags=5, duration_s=12.0)
    data = _data(scene)
    cal = calibrate(data)
    assert cal.source == "self"
    assert _all_cells_present(cal)
    for port, error in gauge_free_error_rad(cal, scene).items():
        # the 1 cm grid of the position search leaves a few mrad
        assert np.max(np.abs(error)) < 0.03, port
    assert set(cal.row_source) == {"self"}


def test_self_calibration_needs_two_well_read_tags():
    scene = make_cal_scene(seed=6, n_refs=0, n_tags=1, duration_s=4.0)
    assert self_calibration(_data(scene)).source == "none"


def test_reads_in_any_order_give_the_same_offsets():
    scene = make_cal_scene(seed=7)
    order = np.random.default_rng(0).permutation(scene.reads["t_s"].size)
    shuffled = replace(scene, reads={k: v[order] for k, v in scene.reads.items()})
    a, b = reference_calibration(_data(scene)), reference_calibration(_data(shuffled))
    np.testing.assert_allclose(a.offset_rad, b.offset_rad, atol=1e-9)


def test_solver_holds_fixed_cells_and_reports_unseen_ones_as_nan():
    z = np.array([0.1, 0.2, 0.3])
    fit = solve_cell_offsets(
        z,
        np.ones(3),
        np.array([0, 1, 1]),
        np.array([0, 0, 0]),
        3,
        1,
        fixed_psi_rad=np.array([0.5, np.nan, np.nan]),
    )
    assert fit.psi_rad[0] == 0.5
    assert np.isnan(fit.psi_rad[2])
    assert fit.n_sources.tolist() == [1, 1, 0]


def _prior_of(scene, pass_id):
    return replace(reference_calibration(_data(scene, pass_id)), pass_id=pass_id)


def test_the_prior_fills_carriers_the_pass_missed_and_keeps_the_pass_sigma():
    prior = _prior_of(make_cal_scene(seed=8), "P-0")
    prior = replace(prior, sigma_rad=np.full(prior.sigma_rad.size, 0.05))
    scene = make_cal_scene(seed=9, offsets_rad=make_cal_scene(seed=8).offsets_rad)
    current = reference_calibration(_data(scene))
    keep = current.frequency_hz != CHANNELS_HZ[0]  # this pass did not calibrate one carrier
    current = replace(
        current,
        **{
            name: getattr(current, name)[keep]
            for name in (
                "reader_id",
                "antenna_port",
                "frequency_hz",
                "offset_rad",
                "residual_rad",
                "row_source",
            )
        },
        sigma_rad=np.full(int(keep.sum()), 0.05),
    )
    combined = combine_with_prior(current, prior)
    assert combined.warnings == ()
    assert _all_cells_present(combined)
    filled = combined.frequency_hz == CHANNELS_HZ[0]
    assert set(combined.row_source[filled]) == {"prior"}
    # the pass's own sigma: a prior over the same reference tags is not independent evidence
    np.testing.assert_allclose(combined.sigma_rad[~filled], 0.05)
    assert np.all(combined.sigma_rad[filled] > 0.05)  # the prior's, grown by the drift
    for port, error in gauge_free_error_rad(combined, scene).items():
        assert np.max(np.abs(error)) < 1e-6, port


def test_offsets_that_jumped_since_the_prior_warn_and_the_pass_is_trusted():
    before = make_cal_scene(seed=10)
    prior = _prior_of(before, "P-0")
    swapped = dict(before.offsets_rad)
    swapped[2] = np.random.default_rng(99).uniform(0, 2 * np.pi, CHANNELS_HZ.size)  # a cable swap on port 2
    scene = make_cal_scene(seed=11, offsets_rad=swapped)
    current = reference_calibration(_data(scene))
    current = replace(current, sigma_rad=np.full(current.sigma_rad.size, 0.05))
    prior = replace(prior, sigma_rad=np.full(prior.sigma_rad.size, 0.05))
    combined = combine_with_prior(current, prior)
    assert len(combined.warnings) == 1
    assert combined.warnings[0].startswith("antenna 2 offsets jumped by ")
    assert "since pass P-0: cable or antenna swapped?" in combined.warnings[0]
    for port, error in gauge_free_error_rad(combined, scene).items():
        assert np.max(np.abs(error)) < 1e-6, port
    assert summary(combined)["warnings"] == list(combined.warnings)


def test_without_any_calibrating_reads_the_prior_is_used():
    prior = _prior_of(make_cal_scene(seed=12), "P-0")
    scene = make_cal_scene(seed=12, n_refs=0, n_tags=1, duration_s=4.0)
    cal = calibrate(_data(scene), prior=prior)
    assert cal.source == "prior"
    np.testing.assert_allclose(cal.offset_rad, prior.offset_rad)
    assert np.all(cal.sigma_rad > prior.sigma_rad)


def test_a_fixed_frequency_pass_is_all_gauge():
    scene = make_cal_scene(seed=13, n_refs=0, n_tags=3, duration_s=4.0)
    one = scene.reads["frequency_hz"] == CHANNELS_HZ[0]
    reads = {k: v[one] for k, v in scene.reads.items()}
    cal = self_calibration(build_pass_data("P-F", reads, scene.layout))
    assert cal.source == "self"
    assert sorted(cal.antenna_port.tolist()) == [1, 2]
    np.testing.assert_array_equal(cal.sigma_rad, [0.0, 0.0])


def test_smoothing_over_frequency_recovers_a_cable_line():
    f = CHANNELS_HZ
    truth = {p: np.mod(0.4 * p + 4 * np.pi * f * 30e-9 * p, 2 * np.pi) for p in PORT_HEIGHT_M}
    scene = make_cal_scene(seed=14, offsets_rad=truth)
    cal = reference_calibration(_data(scene), CalibrationParams(smooth_over_frequency=True))
    for port, error in gauge_free_error_rad(cal, scene).items():
        assert np.max(np.abs(error)) < 1e-3, port


def test_many_reference_tags_are_left_out_in_groups_and_a_moved_one_is_still_flagged():
    scene = make_cal_scene(seed=15, n_refs=8, moved_m=np.array([0.3, 0.0, 0.0]))
    cal = reference_calibration(_data(scene), CalibrationParams(loo_max_groups=3))
    assert cal.outlier_reference_epcs == ("E2000000000000000000F000",)
    for port, error in gauge_free_error_rad(cal, scene).items():
        assert np.max(np.abs(error)) < 1e-6, port


def test_known_offsets_are_looked_up_per_read_exactly():
    scene = make_cal_scene(seed=4)
    ports = sorted(PORT_HEIGHT_M)
    given = {p: np.linspace(0.1, 2.0, CHANNELS_HZ.size) + p for p in ports}
    cal = known_offsets(CHANNELS_HZ, given)
    assert cal.source == "prior" and cal.modulus_rad == pytest.approx(2 * np.pi)
    assert _all_cells_present(cal) and np.all(cal.sigma_rad == 0)
    group = _data(scene).groups[0]
    offset, sigma = cal.offsets_for(group)
    expected = given[group.antenna_port][np.searchsorted(CHANNELS_HZ, group.frequency_hz)]
    np.testing.assert_array_equal(offset, expected)
    np.testing.assert_array_equal(sigma, np.zeros(group.n))
