"""The scene's poses from stored reads: antenna orientation from the boresight, interpolation inside
an antenna's span only, and the derived robot frame."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from shelfscan.reports.scene_poses import (
    MAX_GAP_S,
    antenna_track,
    boresight_quaternions,
    clock_ticks,
    ellipsoid_size_m,
    robot_track,
)

unit = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(max_examples=200, deadline=None)
@given(unit)
def test_the_frame_looks_along_the_boresight_with_z_as_near_up_as_it_can(b):
    b = np.asarray(b) / np.linalg.norm(b)
    (q,) = boresight_quaternions(b[None])
    r = Rotation.from_quat(q)
    np.testing.assert_allclose(r.apply([1.0, 0.0, 0.0]), b, atol=1e-9)
    z = r.apply([0.0, 0.0, 1.0])
    if abs(b[2]) < 0.999:  # z is map up, projected off the boresight: no other unit z is higher
        assert z[2] >= np.sqrt(1 - b[2] ** 2) - 1e-9
    assert np.isclose(np.linalg.det(r.as_matrix()), 1.0)


def test_unknown_or_vertical_boresights():
    q = boresight_quaternions(np.array([[np.nan, np.nan, np.nan], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(q[0], [0, 0, 0, 1])
    np.testing.assert_allclose(q[2], [0, 0, 0, 1])
    np.testing.assert_allclose(Rotation.from_quat(q[1]).apply([1.0, 0.0, 0.0]), [0, 0, 1], atol=1e-12)


def test_clock_ticks_cover_the_span():
    ticks = clock_ticks(10.0, 11.05, 10.0)
    assert ticks[0] == 10.0 and ticks[-1] == 11.05 and np.all(np.diff(ticks) > 0)
    assert len(ticks) == 12


def test_an_antenna_is_interpolated_inside_its_span_and_not_across_a_gap():
    t = np.array([0.0, 1.0, 2.0, 5.0, 6.0])  # no read between 2 s and 5 s
    xyz = np.stack([0.1 * t, np.zeros(5), np.full(5, 0.75)], axis=1)
    bore = np.tile([0.0, 1.0, 0.0], (5, 1))
    ticks = clock_ticks(-1.0, 7.0, 2.0)
    track = antenna_track("rfid_ant_1", t[::-1], xyz[::-1], bore, ticks)  # read order does not matter
    assert track.t_s.min() >= 0.0 and track.t_s.max() <= 6.0
    assert not np.any((track.t_s > 2.0 + MAX_GAP_S) & (track.t_s < 5.0 - MAX_GAP_S))
    np.testing.assert_allclose(track.xyz_m[:, 0], 0.1 * track.t_s)
    np.testing.assert_allclose(
        Rotation.from_quat(track.quat_xyzw).apply([1.0, 0, 0]),
        np.tile([0, 1.0, 0], (len(track.t_s), 1)),
        atol=1e-12,
    )


def test_the_robot_is_the_antennas_centroid_on_the_floor_heading_along_its_travel():
    ticks = clock_ticks(0.0, 10.0, 10.0)
    t = np.linspace(0, 10, 200)
    bore = np.tile([0.0, 1.0, 0.0], (t.size, 1))
    up = antenna_track(
        "a", t, np.stack([0.2 * t, np.full_like(t, 0.1), np.full_like(t, 1.2)], 1), bore, ticks
    )
    low = antenna_track(
        "b", t, np.stack([0.2 * t, np.full_like(t, -0.1), np.full_like(t, 0.4)], 1), bore, ticks
    )
    robot = robot_track([up, low], ticks)
    np.testing.assert_allclose(robot.xyz_m[:, 0], 0.2 * robot.t_s, atol=1e-9)
    np.testing.assert_allclose(robot.xyz_m[:, 1:], 0.0, atol=1e-9)
    yaw = Rotation.from_quat(robot.quat_xyzw).as_euler("xyz")[:, 2]
    np.testing.assert_allclose(yaw, 0.0, atol=1e-9)  # driving +x
    back = robot_track([antenna_track("a", t, np.stack([-0.2 * t, 0 * t, 0 * t + 1], 1), bore, ticks)], ticks)
    np.testing.assert_allclose(
        np.abs(Rotation.from_quat(back.quat_xyzw).as_euler("xyz")[:, 2]), np.pi, atol=1e-9
    )


def test_a_standing_robot_keeps_its_last_heading():
    ticks = clock_ticks(0.0, 4.0, 10.0)
    t = np.linspace(0, 4, 81)
    y = np.minimum(t, 2.0) * 0.3  # drives +y for 2 s, then stands
    track = antenna_track(
        "a", t, np.stack([0 * t, y, 0 * t + 1], 1), np.tile([1.0, 0, 0], (t.size, 1)), ticks
    )
    yaw = Rotation.from_quat(robot_track([track], ticks).quat_xyzw).as_euler("xyz")[:, 2]
    np.testing.assert_allclose(yaw, np.pi / 2, atol=1e-6)


def test_the_ellipsoid_spans_two_sigma_per_k():
    np.testing.assert_allclose(ellipsoid_size_m([0.01, 0.02, 0.03], k=2), [0.04, 0.08, 0.12])
