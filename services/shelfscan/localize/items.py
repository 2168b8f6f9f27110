"""Item positions from located tags, for a method that estimates no orientation.

Plugins that locate tags one by one (``mrl``, ``hologram``) and the runner, for items a plugin
said nothing about, all place items this way, so an item's sigma means the same whichever of
them placed it.

A tag sits at ``c + R @ o_t`` (formats.md section 4), so the mean of an item's located tags is
``c + R @ mean(o_t)``: it is the centroid exactly when the offsets average to zero, and in any
case it is off by ``|mean(o_t)|`` at most, whatever the unknown rotation ``R``. That bound is
added to the sigma. A single-tag item is placed at its tag (the same bound: ``|o_t|``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from shelfscan.localize.api import ItemEstimate, ItemLayout, NotLocated, Quality, TagEstimate

_RANK: dict[Quality, int] = {"good": 0, "fair": 1, "poor": 2}
#: an item whose centroid may be further than this from its tags' mean is at best "poor"
CENTROID_BIAS_POOR_M = 0.05


def item_from_tags(item: ItemLayout, located: Mapping[str, TagEstimate]) -> ItemEstimate | NotLocated:
    """The item's centroid from whichever of its tags were located."""
    tags = [t for t in item.tags if t.epc in located]
    if not tags:
        return NotLocated(item.item_id, "none of the item's tags was located", kind="item")
    est = [located[t.epc] for t in tags]
    position = np.mean([e.position_m for e in est], axis=0)
    # variance of a mean of independent estimates
    var = np.sum([np.asarray(e.sigma_m) ** 2 for e in est], axis=0) / len(est) ** 2
    bias_m = float(np.linalg.norm(np.mean([t.offset_m for t in tags], axis=0)))
    sigma = np.sqrt(var + bias_m**2)
    worst = max((e.quality for e in est), key=_RANK.__getitem__)
    quality: Quality = "poor" if bias_m > CENTROID_BIAS_POOR_M else worst
    return ItemEstimate(item_id=item.item_id, position_m=position, sigma_m=sigma, quality=quality)


def items_from_tags(
    items: Iterable[ItemLayout], located: Mapping[str, TagEstimate]
) -> tuple[list[ItemEstimate], list[NotLocated]]:
    """:func:`item_from_tags` for each item, split into estimates and "not located", in the given order."""
    placed: list[ItemEstimate] = []
    missing: list[NotLocated] = []
    for item in items:
        outcome = item_from_tags(item, located)
        if isinstance(outcome, NotLocated):
            missing.append(outcome)
        else:
            placed.append(outcome)
    return placed, missing
