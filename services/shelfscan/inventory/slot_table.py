"""The site's slots as arrays: the one way every inventory question loads them."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from sqlalchemy import Connection, select
from sqlalchemy.orm import Session

from shelfscan.inventory import geometry
from shelfscan.inventory.slot_evidence import SiteSlots
from shelfscan.sites.models import SLOT_BOX_COLUMNS, Slot


@dataclass(frozen=True)
class SlotTable:
    """Slots by row: primary key, site, id, and their boxes (``(n, 3)`` corners in ``map``)."""

    pk: np.ndarray
    site_pk: np.ndarray
    slot_id: tuple[str, ...]
    aisle_id: tuple[str | None, ...]
    min_m: np.ndarray
    max_m: np.ndarray

    @cached_property
    def boxes(self) -> geometry.BoxIndex:
        return geometry.BoxIndex(self.min_m, self.max_m)

    def containing(self, position_m: np.ndarray) -> str | None:
        """The id of the smallest slot that contains the point, or None."""
        i = self.boxes.containing(position_m)
        return None if i is None else self.slot_id[i]

    def by_site(self) -> dict[int, SiteSlots]:
        """Each site's slots, for the slot decision."""
        out = {}
        for site_pk in np.unique(self.site_pk).tolist():
            rows = np.flatnonzero(self.site_pk == site_pk)
            out[int(site_pk)] = SiteSlots.build(
                self.pk[rows].tolist(), [self.slot_id[i] for i in rows], self.min_m[rows], self.max_m[rows]
            )
        return out


def load_slots(session: Session | Connection, *where: Any, order_by: Any = Slot.id) -> SlotTable:
    """The slots matching ``where`` (all by default), in the database's ``order_by`` order."""
    rows = session.execute(
        select(
            Slot.id,
            Slot.site_pk,
            Slot.slot_id,
            Slot.aisle_id,
            *SLOT_BOX_COLUMNS,
        )
        .where(*where)
        .order_by(order_by)
    ).all()
    boxes = np.array([r[4:10] for r in rows], dtype=float).reshape(-1, 6)
    return SlotTable(
        pk=np.array([r[0] for r in rows], dtype=np.int64),
        site_pk=np.array([r[1] for r in rows], dtype=np.int64),
        slot_id=tuple(r[2] for r in rows),
        aisle_id=tuple(r[3] for r in rows),
        min_m=boxes[:, :3],
        max_m=boxes[:, 3:],
    )
