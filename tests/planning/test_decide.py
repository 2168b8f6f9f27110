"""Misplacement detection on predicted sigmas, and the slot geometry it rests on."""

from __future__ import annotations

import numpy as np
from shelfscan.planning.decide import DETECT_AT, detection_probability, site_volume_m3, standard_draws
from shelfscan.planning.slots import neighbours, slot_points

# two bays side by side, and a level above the first
LO = np.array([[0.0, 0.9, 0.15], [1.0, 0.9, 0.15], [0.0, 0.9, 0.6]])
HI = np.array([[1.0, 1.4, 0.6], [2.0, 1.4, 0.6], [1.0, 1.4, 1.05]])


def test_neighbours_share_a_face_within_their_aisle() -> None:
    near = neighbours(LO, HI, np.array(["A01", "A01", "A01"]))
    assert [sorted(n.tolist()) for n in near] == [[1, 2], [0], [0]]  # bay 2 and level 2 touch only at an edge
    apart = neighbours(LO, HI, np.array(["A01", "A02", "A01"]))
    assert [sorted(n.tolist()) for n in apart] == [[2], [], [0]]


def test_tag_points_stand_in_the_slots_front_quarter() -> None:
    start = np.zeros((3, 3))
    direction = np.tile([1.0, 0.0, 0.0], (3, 1))
    left = np.tile([0.0, 1.0, 0.0], (3, 1))
    pts, along = slot_points(LO, HI, start, direction, left)
    assert pts.shape == (3, 6, 3)
    assert np.all((pts >= LO[:, None, :]) & (pts <= HI[:, None, :]))
    np.testing.assert_allclose(pts[..., 1], 0.9 + 0.25 * 0.5)  # a quarter of the depth behind the front
    np.testing.assert_allclose(along, direction)
    # the same slots seen from a track on their other side: the front is then y = 1.4
    pts_back, _ = slot_points(LO, HI, np.tile([0.0, 2.5, 0.0], (3, 1)), direction, left)
    np.testing.assert_allclose(pts_back[..., 1], 1.4 - 0.25 * 0.5)


def test_small_sigma_separates_the_slots_and_large_sigma_does_not() -> None:
    """An item assigned to bay 1 that stands in bay 2 is flagged when sigma is small; an item in its
    own slot is then (almost) never flagged. Far above the bay's width the slot rule can only say
    "elsewhere": it flags every item, in place or not, so flags stop meaning anything."""
    pts, _ = slot_points(LO, HI, np.zeros((3, 3)), np.tile([1.0, 0, 0], (3, 1)), np.tile([0, 1.0, 0], (3, 1)))
    volume = site_volume_m3(LO, HI)
    z = standard_draws()
    small = detection_probability(pts[1], np.full((6, 3), 0.02), LO, HI, volume, z)
    assert small[0] >= DETECT_AT and small[1] <= 1 - DETECT_AT
    false_flags = [
        detection_probability(pts[1], np.full((6, 3), s), LO, HI, volume, z)[1] for s in (0.02, 0.2, 2.0)
    ]
    assert false_flags[0] < false_flags[1] < false_flags[2] and false_flags[2] > 1 - DETECT_AT
    # a slot whose tags are not read flags nothing
    assert detection_probability(pts[1], np.full((6, 3), np.inf), LO, HI, volume, z).max() == 0.0
