"""The part of the site layout that planning a pass's shards needs, as small per-tag summaries.

The plan asks, of every tag the pass read: which item owns it and which slot (hence aisle) that
item is assigned to; and of the site: the slots near the pass's items and the reference tags.
The whole layout (``sites.export.layout_dict``: every item's tags, offsets, dimensions, as
dictionaries) costs about 2 kB a tag, a night's 2.2·10^5 tags about 450 MB; these summaries cost
a dictionary entry per tag and per item. The slots are those ``prepare.build_pass_data`` gives
the pass (``_slots_near``): those of the aisles of its items' slots, and the items' own slots.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from shelfscan.localize.api import PassData, ReferenceTag, SlotBox, Surface
from shelfscan.localize.prepare import layout_surfaces
from shelfscan.sites.export import surface_records
from shelfscan.sites.models import SLOT_BOX_COLUMNS, Item, Slot, Tag
from shelfscan.sites.models import ReferenceTag as ReferenceRow

#: EPCs per ``IN (...)`` list: below SQLite's bound-parameter limit.
_BATCH = 5_000


@dataclass(frozen=True)
class PassSite:
    """For a pass's EPCs: each one's item (every tag of an item that owns one of them), each such
    item's assigned slot id (None: none), the slots near those items (sorted by slot id), every
    reference tag of the layout (by EPC) and the layout's reflecting surfaces (the calibration
    models the reference tags' image paths through them)."""

    tag_items: Mapping[str, str]
    item_slots: Mapping[str, str | None]
    slots: tuple[SlotBox, ...]
    reference_tags: tuple[ReferenceTag, ...]
    surfaces: tuple[Surface, ...] = ()

    @classmethod
    def of(cls, data: PassData) -> PassSite:
        """The same summary of a pass's :class:`PassData` (built from its reads and the whole layout)."""
        return cls(
            tag_items=dict(data.tag_items),
            item_slots={i: item.slot_id for i, item in data.items.items()},
            slots=data.slots,
            reference_tags=data.reference_tags,
            surfaces=data.surfaces,
        )

    def reference_layout(self) -> dict[str, list[dict[str, object]]]:
        """The layout's ``reference_tags`` in formats.md section 3 form (with :attr:`surfaces`, all a
        calibration reads of the layout)."""
        return {
            "reference_tags": [
                {"epc": r.epc, "position_m": r.position_m.tolist()} for r in self.reference_tags
            ]
        }


def pass_site(session: Session, epcs: Iterable[str]) -> PassSite:
    """:class:`PassSite` of ``epcs`` from the stored layout (a few queries, no ORM objects)."""
    wanted = sorted({e.upper() for e in epcs})
    owners: set[int] = set()
    for start in range(0, len(wanted), _BATCH):
        batch = wanted[start : start + _BATCH]
        owners.update(session.scalars(select(Tag.item_pk).where(Tag.epc.in_(batch)).distinct()))
    tag_items: dict[str, str] = {}
    item_slots: dict[str, str | None] = {}
    own: dict[str, str | None] = {}  # slot id -> aisle id, of the items' own slots
    keys = sorted(owners)
    for start in range(0, len(keys), _BATCH):
        batch = keys[start : start + _BATCH]
        query = (
            select(Item.item_id, Slot.slot_id, Slot.aisle_id)
            .outerjoin(Slot, Slot.id == Item.slot_pk)
            .where(Item.id.in_(batch))
        )
        for item_id, slot_id, aisle_id in session.execute(query):
            item_slots[item_id] = slot_id
            if slot_id is not None:
                own[slot_id] = aisle_id
        tags = select(Tag.epc, Item.item_id).join(Item, Item.id == Tag.item_pk).where(Item.id.in_(batch))
        tag_items.update({str(epc).upper(): item_id for epc, item_id in session.execute(tags)})
    aisles = sorted({a for a in own.values() if a is not None})
    return PassSite(
        tag_items=tag_items,
        item_slots=item_slots,
        slots=_slots(session, aisles, sorted(own)),
        reference_tags=tuple(
            ReferenceTag(epc=str(epc).upper(), position_m=np.asarray([x, y, z], dtype=float))
            for epc, x, y, z in session.execute(
                select(ReferenceRow.epc, ReferenceRow.x_m, ReferenceRow.y_m, ReferenceRow.z_m).order_by(
                    ReferenceRow.epc
                )
            )
        ),
        surfaces=layout_surfaces({"surfaces": surface_records(session)}),
    )


def _slots(session: Session, aisles: list[str], slot_ids: list[str]) -> tuple[SlotBox, ...]:
    """The slots of ``aisles`` and ``slot_ids``, as boxes sorted by slot id."""
    found: dict[str, SlotBox] = {}
    conditions = [Slot.aisle_id.in_(aisles)] if aisles else []
    for start in range(0, len(slot_ids), _BATCH):
        conditions.append(Slot.slot_id.in_(slot_ids[start : start + _BATCH]))
    if not conditions:
        return ()
    columns = (
        Slot.slot_id,
        Slot.aisle_id,
        *SLOT_BOX_COLUMNS,
    )
    for row in session.execute(select(*columns).where(or_(*conditions))):
        found[str(row[0])] = SlotBox(
            slot_id=str(row[0]),
            aisle_id=row[1],
            min_m=np.asarray(row[2:5], dtype=float),
            max_m=np.asarray(row[5:8], dtype=float),
        )
    return tuple(found[k] for k in sorted(found))


def item_aisles(site: PassSite) -> Mapping[str, str | None]:
    """Each item's aisle: that of its assigned slot (None without one, or for a slot of no aisle)."""
    aisle_of_slot = {s.slot_id: s.aisle_id for s in site.slots}
    return {i: aisle_of_slot.get(slot) if slot is not None else None for i, slot in site.item_slots.items()}
