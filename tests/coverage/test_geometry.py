"""The geometric coverage decision: pure functions on numpy arrays, vectorized over poses x slots."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shelfscan.coverage import geometry as g

BEAM = np.radians(35.0)
UP_Y = np.array([[0.0, 1.0, 0.0]])


def test_range_and_beam_each_decide():
    antenna = np.zeros((1, 3))
    targets = np.array(
        [
            [0.0, 1.0, 0.0],  # on the boresight, 1 m
            [0.0, 3.0, 0.0],  # on the boresight, beyond 2.2 m
            [1.0, 1.0, 0.0],  # 45 degrees off
            [0.5, 1.0, 0.0],  # 26.6 degrees off
            [0.0, -1.0, 0.0],  # behind
        ]
    )
    seen = g.in_beam(antenna, UP_Y, targets, 2.2, BEAM)
    assert seen.tolist() == [[True, False, False, True, False]]
    # without a boresight only the range decides
    blind = g.in_beam(antenna, np.full((1, 3), np.nan), targets, 2.2, BEAM)
    assert blind.tolist() == [[True, False, True, True, True]]


def test_the_k_d_tree_path_agrees_with_the_dense_test_on_random_poses():
    rng = np.random.default_rng(3)
    poses = rng.uniform(-2, 2, (60, 3))
    bore = rng.normal(size=(60, 3))
    bore /= np.linalg.norm(bore, axis=1, keepdims=True)
    bore[::7] = np.nan  # some poses without a boresight
    targets = rng.uniform(-2, 2, (60, 3))
    dense = g.in_beam(poses, bore, targets, 1.0, np.radians(30))
    fast = g.slot_geometry(poses, bore, targets, 1.0, np.radians(30))
    assert fast.covered.tolist() == dense.any(axis=0).tolist()
    assert fast.poses.tolist() == dense.sum(axis=0).tolist()
    assert 0 < fast.covered.sum() < len(targets)  # the case is not trivial
    d = np.linalg.norm(targets[None] - poses[:, None], axis=2)
    nearest = np.where(dense, d, np.inf).min(axis=0)
    seen = fast.covered
    assert fast.range_m[seen] == pytest.approx(nearest[seen])
    assert np.isnan(fast.range_m[~seen]).all()


def _back_panel(y_m: float, x_max_m: float = 10.0) -> g.Occluders:
    return g.Occluders(
        np.array([[0.0, y_m, 0.0]]),
        np.array([[0.0, -1.0, 0.0]]),
        np.array([[0.0, y_m, 0.0]]),
        np.array([[x_max_m, y_m, 2.4]]),
    )


def test_a_shelf_back_between_antenna_and_slot_blocks_it_and_ends_on_it_do_not():
    poses = np.array([[1.0, 0.25, 1.0]])
    own = np.array([[1.0, 1.15, 1.0]])  # in front of the panel at y = 1.4
    behind = np.array([[1.0, 2.05, 1.0]])  # the next aisle's slot, behind the panel
    panel = _back_panel(1.4)
    assert g.slot_geometry(poses, UP_Y, own, 2.2, BEAM, panel).covered.tolist() == [True]
    assert g.slot_geometry(poses, UP_Y, behind, 2.2, BEAM, panel).covered.tolist() == [False]
    assert g.slot_geometry(poses, UP_Y, behind, 2.2, BEAM).covered.tolist() == [True]
    # the panel's extent matters: one that ends before x = 1 m does not stand in the way
    short = _back_panel(1.4, x_max_m=0.5)
    assert g.slot_geometry(poses, UP_Y, behind, 2.2, BEAM, short).covered.tolist() == [True]
    on_panel = np.array([[1.0, 1.4, 1.0]])
    assert g.segments_blocked(poses, on_panel, panel).tolist() == [False]


def test_thin_poses_merges_reads_at_one_place_and_keeps_unknown_boresights_apart():
    xyz = np.array([[0.0, 0.25, 0.75], [0.001, 0.25, 0.75], [0.5, 0.25, 0.75], [0.0, 0.25, 0.75]])
    bore = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 2.0, 0.0], [np.nan, np.nan, np.nan]])
    out_xyz, out_bore = g.thin_poses(xyz, bore)
    assert len(out_xyz) == 3
    known = np.isfinite(out_bore[:, 0])
    assert known.sum() == 2 and np.allclose(np.linalg.norm(out_bore[known], axis=1), 1.0)


@settings(max_examples=25, deadline=None)
@given(
    shift=st.tuples(*[st.floats(-50, 50, allow_nan=False) for _ in range(3)]),
    seed=st.integers(0, 2**16),
)
def test_shifting_poses_and_slots_together_or_reordering_poses_changes_nothing(shift, seed):
    rng = np.random.default_rng(seed)
    poses = rng.uniform(-1.5, 1.5, (80, 3))
    bore = rng.normal(size=(80, 3))
    bore /= np.linalg.norm(bore, axis=1, keepdims=True)
    targets = rng.uniform(-1.5, 1.5, (20, 3))
    base = g.slot_geometry(poses, bore, targets, 1.2, BEAM)
    moved = g.slot_geometry(poses + np.array(shift), bore, targets + np.array(shift), 1.2, BEAM)
    order = rng.permutation(80)
    shuffled = g.slot_geometry(poses[order], bore[order], targets, 1.2, BEAM)
    for other in (moved, shuffled):
        assert other.covered.tolist() == base.covered.tolist()
        assert other.poses.tolist() == base.poses.tolist()
        np.testing.assert_allclose(other.range_m, base.range_m, atol=1e-9)


def test_neighbours_and_reference_tags_near_a_box_by_brute_force():
    rng = np.random.default_rng(5)
    lo = rng.uniform(0, 5, (40, 3))
    hi = lo + rng.uniform(0.2, 1.0, (40, 3))
    i, j = g.neighbour_pairs(lo, hi, 0.3)
    gap = g.box_gaps_m(lo[:, None], hi[:, None], lo[None], hi[None])
    expected = {(a, b) for a, b in zip(*np.nonzero(gap <= 0.3), strict=True) if a != b}
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == expected and expected
    points = rng.uniform(0, 6, (30, 3))
    box, point = g.points_near_boxes(points, lo, hi, 0.3)
    gap = g.box_gaps_m(lo[:, None], hi[:, None], points[None], points[None])
    assert set(zip(box.tolist(), point.tolist(), strict=True)) == set(
        zip(*[a.tolist() for a in np.nonzero(gap <= 0.3)], strict=True)
    )


def test_suspicious_only_when_covered_and_everything_around_was_silent():
    covered = np.array([True, True, True, False, True])
    own_read = np.array([0, 1, 0, 0, 0])
    around_tags = np.array([5, 5, 5, 5, 0])
    around_read = np.array([0, 0, 2, 0, 0])
    assert g.suspicious(covered, own_read, around_tags, around_read).tolist() == [
        True,
        False,
        False,
        False,
        False,
    ]


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**16), parts=st.integers(1, 9))
def test_the_pose_keys_of_parts_merged_are_the_thinned_poses_of_the_whole(seed, parts):
    rng = np.random.default_rng(seed)
    xyz = rng.integers(0, 3, (400, 3)) * g.POSE_GRID_M + 1e-3  # many reads on shared grid points
    bore = rng.normal(size=(4, 3))[rng.integers(0, 4, 400)]
    bore[rng.random(400) < 0.2] = np.nan
    whole = g.thin_poses(xyz, bore)
    keys = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    for rows in np.array_split(rng.permutation(400), parts):
        part = g.pose_keys(xyz[rows], bore[rows])
        keys = g.merge_keys(np.concatenate([keys[0], part[0]]), np.concatenate([keys[1], part[1]]))
    merged = g.poses_of_keys(*keys)
    assert len(whole[0]) < 400
    np.testing.assert_array_equal(merged[0], whole[0])
    np.testing.assert_array_equal(merged[1], whole[1])
