"""The track correction: (T2)'s dead reckoning, the sweeps it moves, and a drifting pass undone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shelfscan.localize.api import Sweep
from shelfscan.localize.calibration import CalibrationParams, calibrate, flatten_groups, measure_track
from shelfscan.localize.prepare import build_pass_data
from shelfscan.localize.shared_context import decode_context, encode_context
from shelfscan.localize.track_correction import (
    TrackCorrection,
    corrected_pass,
    corrected_sweeps,
    heading_model,
    robot_legs,
)
from shelfscan.sim import simulate


def _dead_reckoned(true_xy: np.ndarray, heading_rad: np.ndarray, scale: float) -> np.ndarray:
    """What odometry reports of ``true_xy``: each step turned by the heading error and stretched."""
    step = np.diff(true_xy, axis=0) * (1.0 + scale)
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    turned = np.column_stack([c * step[:, 0] - s * step[:, 1], s * step[:, 0] + c * step[:, 1]])
    return true_xy[0] + np.vstack([[0.0, 0.0], np.cumsum(turned, axis=0)])


def test_dead_reckoning_undone_exactly_by_the_true_heading_and_scale() -> None:
    # out along an aisle, across, back along the next: 12 m legs at 0.4 m/s
    t = np.arange(0.0, 90.0, 0.5)
    leg = np.clip(t / 30.0, 0, 1) * 12.0
    across = np.clip((t - 30.0) / 30.0, 0, 1) * 3.0
    back = np.clip((t - 60.0) / 30.0, 0, 1) * 12.0
    true_xy = np.column_stack([leg - back, across])
    rate, h0, scale = 4e-3, 0.01, 0.004
    mid = 0.5 * (t[1:] + t[:-1])
    reported = _dead_reckoned(true_xy, h0 + rate * (mid - t[0]), scale)
    model = heading_model(t, reported, grid_s=0.5, knot_s=30.0)
    theta = np.concatenate([[0.0, 0.0, scale], h0 + rate * (model.knots_t_s - t[0])])
    shift = model.shift(theta)
    assert np.abs(reported - true_xy).max() > 0.5  # the drift is real
    np.testing.assert_allclose(reported + shift, true_xy, atol=1e-9)
    assert np.abs(model.shift(np.zeros(model.n_params))).max() == 0.0


def _sweep(
    t0: float, t1: float, start: tuple[float, float], direction: tuple[float, float], length: float
) -> Sweep:
    return Sweep(
        sweep_id=0,
        antenna_port=1,
        reader_id=None,
        t_start_s=t0,
        t_end_s=t1,
        start_m=np.array([*start, 1.0]),
        direction=np.array([*direction, 0.0]),
        length_m=length,
        up=np.array([0.0, 0.0, 1.0]),
        boresight=np.array([0.0, 1.0, 0.0]),
        kind="horizontal",
        rms_offset_m=0.01,
    )


def test_sweeps_follow_the_correction_and_legs_merge_only_alike() -> None:
    s = _sweep(0.0, 10.0, (0.0, 0.0), (1.0, 0.0), 4.0)
    # U grows across the leg by 0.4 m over its 4 m: the corrected sweep turns by atan(0.1)
    track = TrackCorrection(np.array([0.0, 10.0]), np.array([[0.5, 0.0], [0.5, 0.4]]))
    (moved,) = corrected_sweeps([s], track)
    np.testing.assert_allclose(moved.start_m, [0.5, 0.0, 1.0])
    np.testing.assert_allclose(moved.start_m + moved.length_m * moved.direction, [4.5, 0.4, 1.0])
    assert moved.length_m == pytest.approx(np.hypot(4.0, 0.4))
    back = _sweep(5.0, 20.0, (4.0, 0.0), (-1.0, 0.0), 6.0)
    alike = _sweep(2.0, 12.0, (0.0, 0.0), (1.0, 0.0), 4.8)
    legs = robot_legs([s, alike, back], min_length_m=1.0)
    assert [(leg.t0_s, leg.t1_s) for leg in legs] == [(0.0, 12.0), (5.0, 20.0)]


@pytest.fixture(scope="module")
def drifting_pass():
    # three aisles with a gyro ten times the preset's: metres of drift by the last one
    return simulate("warehouse", seed=1, n_aisles=3, n_bays=3, gyro_drift_rad_s=6e-3)


def _antenna_errors_m(sim, data) -> np.ndarray:
    t_all = np.asarray(sim.reads["t_s"])
    epc, port = np.asarray(sim.reads["epc"]), np.asarray(sim.reads["antenna_port"])
    out = []
    for g in data.groups:
        mine = np.flatnonzero((epc == g.epc) & (port == g.antenna_port))
        truth = sim.true_antenna_xyz_m[mine[np.argsort(t_all[mine], kind="stable")], :2]
        out.append(np.linalg.norm(g.antenna_xyz_m[:, :2] - truth, axis=1))
    return np.concatenate(out)


def test_a_drifting_pass_is_put_back_on_its_true_track(drifting_pass) -> None:
    data = build_pass_data(drifting_pass.pass_id, drifting_pass.reads, drifting_pass.layout)
    cal = calibrate(data)
    assert cal.track_t_s is not None and cal.track_shift_m is not None
    corrected = corrected_pass(replace(data, calibration=cal))
    before, after = _antenna_errors_m(drifting_pass, data), _antenna_errors_m(drifting_pass, corrected)
    assert np.percentile(before, 90) > 1.0
    # 0.82 / 2.38 m median / P90 before, 0.10 / 0.19 m after (the gyro drifts six times the rate the
    # correction's prior expects, so the fit is worse than on the preset's own drift)
    assert np.median(after) < 0.15 and np.percentile(after, 90) < 0.25 * np.percentile(before, 90)
    # the shards get it through the shared context, bit for bit
    restored, _ = decode_context(encode_context(cal, data.sweeps))
    assert restored is not None
    np.testing.assert_array_equal(restored.track_shift_m, cal.track_shift_m)
    np.testing.assert_array_equal(restored.track_t_s, cal.track_t_s)


def test_the_reported_track_is_kept_where_the_reference_tags_fit_it_better(drifting_pass) -> None:
    data = build_pass_data(drifting_pass.pass_id, drifting_pass.reads, drifting_pass.layout)
    assert calibrate(data, params=CalibrationParams(correct_track=False)).track_t_s is None
    # no odometry error: the sightings still find a displacement (the shelf backs bend them), and
    # the reference tags' residual rejects it
    quiet = simulate("warehouse", 1, n_aisles=2, n_bays=3, odometry_error=False)
    quiet_data = build_pass_data(quiet.pass_id, quiet.reads, quiet.layout)
    params = CalibrationParams()
    where = {r.epc: r.position_m for r in quiet_data.reference_tags}
    groups = [g for g in quiet_data.groups if g.epc in where]
    measured = measure_track(
        groups, where, quiet_data.sweeps, flatten_groups(groups, params.knee_dbm), params
    )
    assert measured is not None and measured.largest_m > 0.02
    cal = calibrate(quiet_data)
    assert cal.track_t_s is None
    with_cal = replace(quiet_data, calibration=cal)
    assert corrected_pass(with_cal) is with_cal
