"""Where along the track an item is heard from: the antenna positions weighted by the power they received.

A tag is read only while an antenna passes near it, loudest where the beam looks straight at it.
The phase-based localizers can put a tag on a wrong lobe metres along the track; the received
power does not share that failure. So the core keeps, per item and pass, where it was heard
from (ours)::

    c = sum_i w_i a_i / sum_i w_i,   w_i = 10^(RSSI_i / 10)                                    (W2)

over every read ``i`` of the item's tags, with ``a_i`` the antenna's horizontal position, and the
heading ``theta`` of the track there: the principal axis of the reads' antenna positions
(the eigenvector of their 2 x 2 covariance with the larger eigenvalue, taken mod pi), so that
``u = (cos theta, sin theta)`` is the direction along which the antennas that heard the item
moved. Where those positions spread less than :data:`MIN_SPREAD_M` (a robot that stood still)
there is no heading. How ``u . c`` follows the item's place along the track is learnt per pass
(``shelfscan.inventory.along_track_evidence``), as the heard height's map is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from shelfscan.localize.api import ReadGroup
from shelfscan.localize.heard_height import item_read_groups

#: antenna positions spread less than this (standard deviation along their principal axis) give no heading
MIN_SPREAD_M = 0.05


@dataclass(frozen=True)
class HeardPosition:
    """``c`` of (W2) and the track's heading ``theta`` there (radians in ``[0, pi)``; None: no heading)."""

    x_m: float
    y_m: float
    track_heading_rad: float | None


def heard_position(groups: Sequence[ReadGroup]) -> HeardPosition | None:
    """(W2) over ``groups`` (any number of tags and antennas); None without reads."""
    kept = [g for g in groups if g.n > 0]
    if not kept:
        return None
    xy = np.concatenate([g.antenna_xyz_m[:, :2] for g in kept])
    rssi = np.concatenate([g.rssi_dbm for g in kept])
    w = 10.0 ** ((rssi - rssi.max()) / 10.0)  # scaled by the loudest read: the ratio is the same
    c = (w[:, None] * xy).sum(axis=0) / w.sum()
    heading = None
    if xy.shape[0] > 2:
        values, vectors = np.linalg.eigh(np.cov(xy.T))
        if values[-1] >= MIN_SPREAD_M**2:
            u = vectors[:, -1]
            heading = float(np.mod(np.arctan2(u[1], u[0]), np.pi))
    return HeardPosition(float(c[0]), float(c[1]), heading)


def item_heard_positions(
    groups: Sequence[ReadGroup], tag_items: Mapping[str, str]
) -> dict[str, HeardPosition]:
    """(W2) per item id, over the read groups of its tags (``PassData.tag_items``)."""
    by_item = item_read_groups(groups, tag_items)
    return {item_id: p for item_id, g in by_item.items() if (p := heard_position(g)) is not None}
