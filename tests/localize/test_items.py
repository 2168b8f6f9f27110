"""Items placed from their located tags without an orientation: the mean, and an honest sigma."""

from __future__ import annotations

import numpy as np
import pytest
from shelfscan.localize.api import ItemLayout, NotLocated, TagEstimate, TagLayout
from shelfscan.localize.items import item_from_tags, items_from_tags


def _item(offsets: list[tuple[float, float, float]]) -> ItemLayout:
    tags = tuple(
        TagLayout(f"E{k}", "BOX", np.array(o, dtype=float), None, None, None) for k, o in enumerate(offsets)
    )
    return ItemLayout("BOX", None, None, None, tags)


def _tag(k: int, position, sigma: float = 0.02, quality="good") -> TagEstimate:
    return TagEstimate(f"E{k}", np.array(position, dtype=float), np.full(3, sigma), quality)


def test_symmetric_tags_give_the_centroid_and_the_sigma_of_a_mean():
    item = _item([(0.2, 0, 0), (-0.2, 0, 0)])
    located = {"E0": _tag(0, (1.2, 2.0, 0.5)), "E1": _tag(1, (0.8, 2.0, 0.5), sigma=0.04)}
    est = item_from_tags(item, located)
    np.testing.assert_allclose(est.position_m, (1.0, 2.0, 0.5))
    np.testing.assert_allclose(est.sigma_m, np.sqrt(0.02**2 + 0.04**2) / 2)  # offsets cancel: no bias
    assert est.quality == "good"


def test_one_tag_off_centre_adds_its_offset_and_is_poor_when_far():
    item = _item([(0.0, 0.15, 0.0), (0.0, -0.15, 0.0)])
    est = item_from_tags(item, {"E0": _tag(0, (1.0, 1.0, 1.0))})
    np.testing.assert_allclose(est.position_m, (1.0, 1.0, 1.0))
    np.testing.assert_allclose(est.sigma_m, np.hypot(0.02, 0.15))
    assert est.quality == "poor"
    near = item_from_tags(_item([(0.0, 0.03, 0.0)]), {"E0": _tag(0, (1.0, 1.0, 1.0), quality="fair")})
    assert near.quality == "fair"  # within 5 cm: the tag's own quality


def test_no_located_tag_is_not_located():
    out = item_from_tags(_item([(0, 0, 0)]), {"E9": _tag(9, (0, 0, 0))})
    assert isinstance(out, NotLocated) and out.kind == "item"


@pytest.mark.parametrize("rotation_deg", [0.0, 90.0, 217.0])
def test_the_sigma_bounds_the_error_whatever_the_rotation(rotation_deg):
    a = np.deg2rad(rotation_deg)
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    offsets = [(0.225, -0.135, 0.0), (0.225, -0.045, 0.0), (0.225, 0.045, 0.0)]
    centre = np.array([3.0, 1.0, 0.8])
    located = {f"E{k}": _tag(k, centre + r @ np.array(o), sigma=0.0) for k, o in enumerate(offsets)}
    est = item_from_tags(_item(offsets), located)
    assert np.linalg.norm(est.position_m - centre) <= np.linalg.norm(est.sigma_m[:1]) + 1e-12


def test_items_from_tags_splits_placed_and_not_located_in_order():
    first, second, third = (
        ItemLayout(i, None, None, None, (TagLayout(f"E-{i}", i, np.zeros(3), None, None, None),))
        for i in ("A", "B", "C")
    )
    located = {"E-A": _tag(0, (1.0, 0.0, 0.0)), "E-C": _tag(2, (3.0, 0.0, 0.0))}
    placed, missing = items_from_tags([third, second, first], located)
    assert [p.item_id for p in placed] == ["C", "A"]
    assert [(m.key, m.kind) for m in missing] == [("B", "item")]


def _shelved(offsets: list[tuple[float, float, float]]) -> ItemLayout:
    return ItemLayout("BOX", None, "A01-B01-L1", None, _item(offsets).tags)


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, 217.0])
def test_an_item_on_a_shelf_stands_on_its_base_so_its_height_is_known_whatever_its_yaw(yaw_deg):
    a = np.deg2rad(yaw_deg)
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    offset = (0.1, -0.12, 0.14)
    centre = np.array([3.0, 1.0, 0.8])
    est = item_from_tags(_shelved([offset]), {"E0": _tag(0, centre + r @ np.array(offset), sigma=0.0)})
    np.testing.assert_allclose(est.position_m[2], centre[2], atol=1e-12)
    lean = np.radians(10.0)
    flat = np.hypot(0.1, 0.12)
    across = flat + 0.14 * np.sin(lean)
    assert np.linalg.norm(est.position_m[:2] - centre[:2]) <= across + 1e-12
    np.testing.assert_allclose(est.sigma_m[:2], across)
    # the height's sigma is the lean's allowance only: far below the unknown-rotation bound
    np.testing.assert_allclose(est.sigma_m[2], flat * np.sin(lean) + 0.14 * (1 - np.cos(lean)))
    assert est.sigma_m[2] < 0.2 * np.linalg.norm(offset)
    loose = item_from_tags(_item([offset]), {"E0": _tag(0, centre + r @ np.array(offset), sigma=0.0)})
    np.testing.assert_allclose(loose.sigma_m, np.linalg.norm(offset))
    np.testing.assert_allclose(loose.position_m[2], centre[2] + 0.14)


def test_a_leaning_shelved_item_stays_within_its_sigma():
    tilt = np.radians(10.0)
    lean = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    offset = np.array([0.0, -0.2, 0.1])
    centre = np.array([1.0, 1.0, 1.0])
    est = item_from_tags(_shelved([tuple(offset)]), {"E0": _tag(0, centre + lean @ offset, sigma=0.0)})
    assert np.abs(est.position_m[2] - centre[2]) <= est.sigma_m[2] + 1e-12
    assert np.linalg.norm(est.position_m[:2] - centre[:2]) <= est.sigma_m[0] + 1e-12
