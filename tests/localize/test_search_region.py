"""Where a grid search looks for a tag: the box beside the track, and where a shelf's metal back
ends it."""

from __future__ import annotations

import numpy as np
from shelfscan.localize.api import Surface
from shelfscan.localize.search_region import clip_behind_planes, search_region

NAN3 = np.full(3, np.nan)


def _track_region():  # type: ignore[no-untyped-def]
    """A straight 2 m run along x at y = 0, z = 1, looking toward +y."""
    xyz = np.column_stack([np.linspace(0.0, 2.0, 50), np.zeros(50), np.ones(50)])
    return search_region(
        xyz,
        np.array([0.0, 1.0, 0.0]),
        dims=2,
        min_range_m=0.2,
        max_range_m=2.5,
        along_margin_m=0.5,
        cross_margin_m=0.5,
    )


def _back(y_m: float, normal_y: float, min_m: np.ndarray = NAN3, max_m: np.ndarray = NAN3) -> Surface:
    return Surface(
        "back", "shelf_back", np.array([0.0, y_m, 0.0]), np.array([0.0, normal_y, 0.0]), min_m, max_m, -0.9
    )


def test_the_depth_search_stops_at_the_shelf_back_it_looks_through() -> None:
    region = _track_region()
    assert region.upper_m[-1] > 2.4  # the read range alone
    clipped = clip_behind_planes(region, [_back(1.4, -1.0)], margin_m=0.05)
    np.testing.assert_allclose(clipped.upper_m[-1], 1.45)
    np.testing.assert_array_equal(clipped.lower_m, region.lower_m)
    np.testing.assert_array_equal(clipped.upper_m[:-1], region.upper_m[:-1])
    far = clipped.to_map(clipped.upper_m[None, :])[0]
    assert abs(far[1] - 1.45) < 1e-9


def test_the_nearest_facing_back_counts() -> None:
    clipped = clip_behind_planes(_track_region(), [_back(4.6, -1.0), _back(1.4, -1.0)], margin_m=0.0)
    np.testing.assert_allclose(clipped.upper_m[-1], 1.4)


def test_a_back_facing_away_behind_the_antenna_or_elsewhere_along_the_aisle_is_ignored() -> None:
    region = _track_region()
    away = _back(1.4, 1.0)  # the rack across the aisle's back, seen from behind
    behind = _back(-1.4, 1.0)
    elsewhere = _back(1.4, -1.0, np.array([10.0, np.nan, np.nan]), np.array([20.0, np.nan, np.nan]))
    near = _back(0.1, -1.0)  # nearer than the nearest depth searched: not this tag's shelf
    for s in (away, behind, elsewhere, near):
        assert clip_behind_planes(region, [s], margin_m=0.05) is region
