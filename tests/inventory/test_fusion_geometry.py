"""The pure parts of the inventory: fusing estimates across passes, and items against slots."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shelfscan.inventory import geometry
from shelfscan.inventory.fusion import fuse
from shelfscan.inventory.geometry import (
    agreed_approach_normal,
    approach_normal,
    containing_box,
    distance_to_box,
    quaternion_matrix,
)

HOUR = 3600.0


def test_single_estimate_is_returned_as_is():
    f = fuse([[1, 2, 3]], [[0.1, 0.2, 0.3]], [0.0], window_s=HOUR, k=3)
    assert (
        f.position_m == pytest.approx([1, 2, 3])
        and f.sigma_m == pytest.approx([0.1, 0.2, 0.3])
        and f.used == (0,)
    )


def test_agreeing_estimates_are_inverse_variance_weighted():
    f = fuse(
        [[0.0, 0, 0], [0.1, 0, 0]], [[0.1, 0.1, 0.1], [0.05, 0.05, 0.05]], [0.0, 60.0], window_s=HOUR, k=3
    )
    w_old, w_new = 1 / 0.1**2, 1 / 0.05**2
    assert f.position_m[0] == pytest.approx(0.1 * w_new / (w_old + w_new))
    assert f.sigma_m[0] == pytest.approx(1 / math.sqrt(w_old + w_new))
    assert f.newest == 1 and set(f.used) == {0, 1}


def test_estimates_that_share_their_errors_do_not_shrink_the_sigma_as_independent_ones_would():
    pos = [[0.0, 0, 0], [0.02, 0, 0], [0.01, 0, 0]]
    same = [[0.05] * 3] * 3
    t = [0.0, 60.0, 120.0]
    shared = fuse(pos, same, t, window_s=HOUR, k=3, correlation=1.0)
    assert shared.sigma_m.tolist() == pytest.approx([0.05] * 3)  # three looks at one error: one look
    independent = fuse(pos, same, t, window_s=HOUR, k=3, correlation=0.0)
    assert independent.sigma_m[0] == pytest.approx(0.05 / math.sqrt(3))
    # unequal sigmas, half shared: (P1) by hand
    s1, s2, rho = 0.1, 0.05, 0.5
    half = fuse(
        [[0.0, 0, 0], [0.1, 0, 0]], [[s1] * 3, [s2] * 3], [0.0, 60.0], window_s=HOUR, k=3, correlation=rho
    )
    w = 1 / s1**2 + 1 / s2**2
    var = (1 - rho) / w + rho * ((1 / s1 + 1 / s2) / w) ** 2
    assert half.sigma_m[0] == pytest.approx(math.sqrt(var))
    assert half.position_m[0] == pytest.approx(0.1 * (1 / s2**2) / w)  # the mean is the independent one's


def test_an_item_that_moved_keeps_only_its_newest_estimate():
    f = fuse([[0.0, 0, 0], [1.0, 0, 0]], [[0.02] * 3, [0.02] * 3], [0.0, 60.0], window_s=HOUR, k=3)
    assert f.position_m == pytest.approx([1.0, 0, 0]) and f.used == (1,)


def test_estimates_older_than_the_window_are_dropped():
    f = fuse([[0.0, 0, 0], [0.01, 0, 0]], [[0.02] * 3, [0.02] * 3], [0.0, 2 * HOUR], window_s=HOUR, k=3)
    assert f.used == (1,)


def test_order_of_inputs_does_not_matter():
    rng = np.random.default_rng(3)
    pos = rng.normal(0, 0.01, (5, 3))
    sig = rng.uniform(0.01, 0.05, (5, 3))
    t = np.arange(5) * 60.0
    a = fuse(pos, sig, t, window_s=HOUR, k=3)
    order = rng.permutation(5)
    b = fuse(pos[order], sig[order], t[order], window_s=HOUR, k=3)
    assert a.position_m == pytest.approx(b.position_m) and a.sigma_m == pytest.approx(b.sigma_m)


def test_containing_box_prefers_the_smallest_and_none_outside():
    mins = np.array([[0, 0, 0], [0.4, 0.4, 0.4]], dtype=float)
    maxs = np.array([[1, 1, 1], [0.6, 0.6, 0.6]], dtype=float)
    assert containing_box(np.array([0.5, 0.5, 0.5]), mins, maxs) == 1
    assert containing_box(np.array([0.9, 0.9, 0.9]), mins, maxs) == 0
    assert containing_box(np.array([2.0, 0.5, 0.5]), mins, maxs) is None
    assert containing_box(np.array([0.5, 0.5, 0.5]), np.zeros((0, 3)), np.zeros((0, 3))) is None


def test_distance_to_box():
    lo, hi = np.zeros(3), np.ones(3)
    assert distance_to_box(np.array([0.5, 0.5, 0.5]), lo, hi)[0] == 0.0
    d, offset = distance_to_box(np.array([1.3, 1.4, 0.5]), lo, hi)
    assert d == pytest.approx(0.5) and offset == pytest.approx([0.3, 0.4, 0.0])


def test_approach_normal_picks_the_face_toward_the_aisle():
    assert approach_normal(np.array([0.0, -1.0, 0.0])).tolist() == [0.0, -1.0, 0.0]
    yaw_90 = quaternion_matrix(np.array([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]))
    # Rotated 90 degrees about z, the box's +x face now looks along map +y.
    n = approach_normal(np.array([0.2, 1.0, 0.0]) / np.linalg.norm([0.2, 1.0, 0.0]), yaw_90)
    assert n == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)
    assert np.linalg.norm(n) == pytest.approx(1.0)


def _yaw(deg: float) -> np.ndarray:
    a = math.radians(deg) / 2
    return quaternion_matrix(np.array([0, 0, math.sin(a), math.cos(a)]))


def test_candidate_orientations_give_an_approach_normal_only_where_they_agree():
    toward = np.array([0.0, -1.0, 0.0])
    # a quarter turn keeps the faces on the map axes: the same normal toward the aisle
    assert agreed_approach_normal(toward, [_yaw(0), _yaw(90)]) == pytest.approx([0.0, -1.0, 0.0], abs=1e-9)
    assert agreed_approach_normal(toward, [_yaw(0), _yaw(5)]) is not None  # within 10 degrees
    assert agreed_approach_normal(toward, [_yaw(0), _yaw(35)]) is None
    assert agreed_approach_normal(toward, []) is None


def test_the_box_index_finds_the_box_a_scan_of_every_box_finds():
    rng = np.random.default_rng(7)
    # a rack of shelf slots, some nested (a tote inside a bay), some points on faces and corners
    lo = rng.uniform(0, 10, size=(400, 3))
    hi = lo + rng.uniform(0.05, 1.5, size=(400, 3))
    nested_lo = lo[:50] + 0.1 * (hi[:50] - lo[:50])
    lo = np.vstack([lo, nested_lo])
    hi = np.vstack([hi, nested_lo + 0.5 * (hi[:50] - nested_lo)])
    points = np.vstack([rng.uniform(-1, 12, size=(2000, 3)), lo[:100], hi[100:200], 0.5 * (lo + hi)[:100]])
    index = geometry.BoxIndex(lo, hi)
    found = [index.containing(p) for p in points]
    assert found == [geometry.containing_box(p, lo, hi) for p in points]
    assert sum(f is not None for f in found) > 300  # the check is not vacuous
    assert any(f is not None and f >= 400 for f in found)  # the nested boxes win where they hold the point
    assert geometry.BoxIndex(np.zeros((0, 3)), np.zeros((0, 3))).containing(np.zeros(3)) is None
