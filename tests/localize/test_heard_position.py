"""The heard position (W2): antenna positions weighted by read power, and the track's heading there."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from shelfscan.localize.api import ReadGroup, empty_group
from shelfscan.localize.heard_position import heard_position, item_heard_positions

from tests.localize.read_groups import power_group


def _group(epc: str, xy_m: np.ndarray, rssi_dbm: np.ndarray) -> ReadGroup:
    return power_group(epc, 1, np.column_stack([xy_m, np.full(len(rssi_dbm), 1.0)]), rssi_dbm)


def _along(start_m: np.ndarray, heading_rad: float, s_m: np.ndarray) -> np.ndarray:
    return start_m + s_m[:, None] * np.array([np.cos(heading_rad), np.sin(heading_rad)])


def test_a_beam_loudest_abeam_the_tag_puts_it_there_and_gives_the_track_heading() -> None:
    s = np.linspace(-1.5, 1.5, 61)
    rssi = -50.0 - 12.0 * s**2  # loudest abeam, symmetric about the tag at s = 0
    for heading in (0.0, 0.3, np.pi / 2, 2.8):
        p = heard_position([_group("A", _along(np.array([3.0, 0.25]), heading, s), rssi)])
        assert p is not None and p.track_heading_rad is not None
        np.testing.assert_allclose([p.x_m, p.y_m], [3.0, 0.25], atol=1e-9)
        assert abs(np.angle(np.exp(2j * (p.track_heading_rad - heading)))) < 1e-9  # an axis: mod pi
        assert 0.0 <= p.track_heading_rad < np.pi


def test_ten_decibels_more_weigh_ten_times_as_much() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    p = heard_position([_group("A", xy, np.array([-50.0, -60.0, -60.0]))])
    # weights 10, 1, 1: (0 + 1 + 1) / 12
    assert p is not None and abs(p.x_m - 2.0 / 12.0) < 1e-12


def test_a_robot_that_stood_still_gives_no_heading_and_no_reads_no_position() -> None:
    still = _group("A", np.tile([2.0, 0.3], (10, 1)) + 0.001 * np.arange(10)[:, None], np.full(10, -60.0))
    p = heard_position([still])
    assert p is not None and p.track_heading_rad is None
    assert heard_position([empty_group("A")]) is None
    s = np.linspace(0.0, 2.0, 9)
    items = item_heard_positions(
        [_group("A", _along(np.zeros(2), 0.0, s), np.full(9, -60.0)), replace(still, epc="B")], {"A": "I1"}
    )
    assert set(items) == {"I1"}  # the reads of a tag in no item are not an item's
    assert abs(items["I1"].x_m - 1.0) < 1e-12
