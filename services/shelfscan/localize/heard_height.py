"""The height an item is heard best from: the antennas' heights weighted by the power they received.

A rig that carries antennas at several heights hears a tag loudest through the antenna level
with it (the beam points across the aisle, and the path is shortest there), whatever the phase
says. The phase-based localizers can put a tag on the wrong lobe about the track, a level above
or below where it stands; the received power does not share that failure. So the core keeps,
per item and pass, one number that only the read power decides (ours)::

    h = sum_g w_g a_g / sum_g w_g,   w_g = mean of 10^(RSSI / 10) over the strongest reads of g   (W1)

over the read groups ``g`` (one tag through one reader antenna) of the item's tags, with ``a_g``
the mean antenna height of those strongest reads. ``h`` is not a position: it lies between the
antennas' heights, and how it maps to the item's height depends on the rig and the racks. The
inventory learns that map per pass from the items in their assigned slots
(``shelfscan.inventory.height_evidence``), as it learns how far the positions' sigmas hold.
A rig with one antenna height gives the same ``h`` for every item, and the map then says nothing.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from shelfscan.localize.api import ReadGroup

#: reads per group that (W1) averages: the strongest few, where the tag faced the antenna
STRONGEST_READS = 3


def heard_height_m(groups: Iterable[ReadGroup], strongest: int = STRONGEST_READS) -> float | None:
    """``h`` of (W1) over ``groups`` (any number of tags and antennas); None without reads."""
    weights, heights = [], []
    for g in groups:
        if g.n == 0:
            continue
        top = np.argsort(g.rssi_dbm, kind="stable")[-strongest:]
        weights.append(float(np.mean(10.0 ** (g.rssi_dbm[top] / 10.0))))
        heights.append(float(np.mean(g.antenna_xyz_m[top, 2])))
    if not weights:
        return None
    w = np.asarray(weights)
    return float(np.sum(w * np.asarray(heights)) / np.sum(w))


def item_read_groups(groups: Sequence[ReadGroup], tag_items: Mapping[str, str]) -> dict[str, list[ReadGroup]]:
    """The read groups of each item's tags, by item id (``PassData.tag_items``); tags in no item left out."""
    by_item: dict[str, list[ReadGroup]] = {}
    for g in groups:
        item_id = tag_items.get(g.epc)
        if item_id is not None:
            by_item.setdefault(item_id, []).append(g)
    return by_item


def item_heard_heights_m(groups: Sequence[ReadGroup], tag_items: Mapping[str, str]) -> dict[str, float]:
    """``h`` of (W1) per item id, over the read groups of its tags (``PassData.tag_items``)."""
    out = {}
    for item_id, item_groups in item_read_groups(groups, tag_items).items():
        h = heard_height_m(item_groups)
        if h is not None:
            out[item_id] = h
    return out
