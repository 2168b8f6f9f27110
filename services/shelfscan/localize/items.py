"""Item positions from located tags, for a method that estimates no orientation.

Plugins that locate tags one by one (``mrl``, ``hologram``) and the runner, for items a plugin
said nothing about, all place items this way, so an item's sigma means the same whichever of
them placed it.

A tag sits at ``c + R @ o_t`` (formats.md section 4), so the mean of an item's located tags is
``c + R @ mean(o_t)``: it is the centroid exactly when the offsets average to zero, and in any
case it is off by ``|mean(o_t)|`` at most, whatever the unknown rotation ``R``. That bound is
added to the sigma. A single-tag item is placed at its tag (the same bound: ``|o_t|``).

An item with an assigned slot rests on a shelf board, standing on its base: ``R`` turns it about
the vertical only (ours; the layout's ``dims_m`` and ``offset_m`` give the item's frame with its
``z`` up). Then the height offset is known, ``c_z = mean(p_z) - mean(o_z)``, and the bound
``|mean(o_xy)|`` applies across only; a lean of up to :data:`LEAN_RAD` (``l``) widens it to
``|o_xy| + |o_z| sin l`` across and ``|o_xy| sin l + |o_z| (1 - cos l)`` in height, which are
added to the sigmas (``o = mean(o_t)``). Without the assumption a 15 cm offset put 15 cm of
sigma on every axis, height included, where levels are 45 cm apart (docs/accuracy.md, "Items
stand on their base"). Items without a slot keep the bound on every axis. An item that lies on
another face (a box on its side) is then placed with a wrong height and too small a sigma;
3dloc, where it locates a box, measures its orientation instead, and the layout has no field yet
to say an item may lie on any face.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from shelfscan.localize.api import ItemEstimate, ItemLayout, NotLocated, Quality, TagEstimate

_RANK: dict[Quality, int] = {"good": 0, "fair": 1, "poor": 2}
#: an item whose centroid may be further than this from its tags' mean is at best "poor"
CENTROID_BIAS_POOR_M = 0.05
#: how far an item on a shelf may lean off the vertical (assumed: a box against its neighbour)
LEAN_RAD = float(np.radians(10.0))


def item_from_tags(item: ItemLayout, located: Mapping[str, TagEstimate]) -> ItemEstimate | NotLocated:
    """The item's centroid from whichever of its tags were located."""
    tags = [t for t in item.tags if t.epc in located]
    if not tags:
        return NotLocated(item.item_id, "none of the item's tags was located", kind="item")
    est = [located[t.epc] for t in tags]
    position = np.mean([e.position_m for e in est], axis=0)
    # variance of a mean of independent estimates
    var = np.sum([np.asarray(e.sigma_m) ** 2 for e in est], axis=0) / len(est) ** 2
    offset_m = np.mean([t.offset_m for t in tags], axis=0)
    if item.slot_id is not None:
        position = position - np.array([0.0, 0.0, offset_m[2]])
        flat_m, up_m = float(np.hypot(offset_m[0], offset_m[1])), abs(float(offset_m[2]))
        # a lean of at most LEAN_RAD moves the offset's tip across by up to up_m sin(LEAN_RAD)
        # more and up or down by up to flat_m sin(LEAN_RAD) + up_m (1 - cos(LEAN_RAD))
        across_m = flat_m + up_m * np.sin(LEAN_RAD)
        height_m = flat_m * np.sin(LEAN_RAD) + up_m * (1.0 - np.cos(LEAN_RAD))
        bias_var = np.array([across_m**2, across_m**2, height_m**2])
        bias_m = float(across_m)
    else:
        bias_m = float(np.linalg.norm(offset_m))
        bias_var = np.full(3, bias_m**2)
    sigma = np.sqrt(var + bias_var)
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
