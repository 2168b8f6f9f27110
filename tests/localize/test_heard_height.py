"""The heard height (W1): the antennas' heights weighted by the power of each one's strongest reads."""

from __future__ import annotations

import numpy as np
from shelfscan.localize.api import ReadGroup, empty_group
from shelfscan.localize.heard_height import heard_height_m, item_heard_heights_m

from tests.localize.read_groups import power_group


def _group(epc: str, port: int, height_m: float, rssi_dbm: list[float]) -> ReadGroup:
    n = len(rssi_dbm)
    xyz = np.column_stack([np.linspace(0.0, 1.0, n), np.zeros(n), np.full(n, height_m)])
    return power_group(epc, port, xyz, np.asarray(rssi_dbm))


def test_equal_power_gives_the_middle_and_10_db_more_pulls_to_that_antenna() -> None:
    low, high = 0.75, 1.55
    even = heard_height_m([_group("A", 1, low, [-60.0] * 5), _group("A", 2, high, [-60.0] * 5)])
    assert even is not None and abs(even - (low + high) / 2) < 1e-9
    louder_high = heard_height_m([_group("A", 1, low, [-60.0] * 5), _group("A", 2, high, [-50.0] * 5)])
    # weights 1 and 10: (0.75 + 10 * 1.55) / 11
    assert louder_high is not None and abs(louder_high - (low + 10 * high) / 11) < 1e-9


def test_only_the_strongest_reads_count() -> None:
    # a faint read far down the beam must not pull the answer: the three strongest are equal
    h = heard_height_m(
        [_group("A", 1, 0.75, [-80.0, -60.0, -60.0, -60.0]), _group("A", 2, 1.55, [-60.0, -60.0, -60.0])]
    )
    assert h is not None and abs(h - 1.15) < 1e-9


def test_no_reads_no_height_and_items_gather_their_tags() -> None:
    assert heard_height_m([empty_group("A")]) is None
    groups = [
        _group("A", 1, 0.75, [-60.0] * 3),
        _group("B", 2, 1.55, [-60.0] * 3),
        _group("C", 1, 0.75, [-70.0]),
    ]
    heights = item_heard_heights_m(groups, {"A": "I1", "B": "I1", "C": "I2"})
    assert abs(heights["I1"] - 1.15) < 1e-9  # its two tags, one per antenna, equally loud
    assert abs(heights["I2"] - 0.75) < 1e-9
    assert set(heights) == {"I1", "I2"}  # reads of a tag in no item are not an item's
