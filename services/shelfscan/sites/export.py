"""The stored layout back in its ``layout.json`` form (formats.md section 3), for localizers."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from shelfscan.sites.models import Item, ReferenceTag, Site, Slot, Surface, Tag

#: SQLite allows 32766 bound parameters per statement; above this, filter in Python instead.
_MAX_BOUND_EPCS = 20_000


def _vec(*values: float | None) -> list[float] | None:
    return None if any(v is None for v in values) else [float(v) for v in values]  # type: ignore[arg-type]


def layout_dict(session: Session, *, epcs: Iterable[str] | None = None) -> dict[str, Any]:
    """Items (with all their tags) that own any of ``epcs`` (all items if None), every reference
    tag and every surface.

    Slots: all of them when ``epcs`` is None; else those of the aisles the returned items are
    assigned to (and the items' own slots), so a pass of one aisle gets that aisle's slots (a few
    hundred) however large the site is.
    """
    query = select(Item).options(selectinload(Item.tags), selectinload(Item.slot))
    wanted = None if epcs is None else {e.upper() for e in epcs}
    if wanted is not None and len(wanted) <= _MAX_BOUND_EPCS:
        query = query.where(Item.id.in_(select(Tag.item_pk).where(Tag.epc.in_(sorted(wanted)))))
    items = session.scalars(query.order_by(Item.item_id)).all()
    if wanted is not None and len(wanted) > _MAX_BOUND_EPCS:  # too many for one IN (...) list
        items = [i for i in items if any(t.epc in wanted for t in i.tags)]
    slots: dict[str, Slot] = {i.slot.slot_id: i.slot for i in items if i.slot is not None}
    if wanted is None:
        slots = {s.slot_id: s for s in session.scalars(select(Slot).order_by(Slot.slot_id))}
    else:
        aisles = sorted({s.aisle_id for s in slots.values() if s.aisle_id is not None})
        if aisles:
            for slot in session.scalars(select(Slot).where(Slot.aisle_id.in_(aisles))):
                slots.setdefault(slot.slot_id, slot)
        slots = dict(sorted(slots.items()))
    site = session.scalars(select(Site).order_by(Site.id)).first()
    return {
        "site_id": site.site_id if site else None,
        "slots": [
            {
                "slot_id": s.slot_id,
                "aisle_id": s.aisle_id,
                "min_m": [s.min_x_m, s.min_y_m, s.min_z_m],
                "max_m": [s.max_x_m, s.max_y_m, s.max_z_m],
            }
            for s in slots.values()
        ],
        "items": [
            {
                "item_id": i.item_id,
                "sku": i.sku,
                "slot_id": i.slot.slot_id if i.slot else None,
                "dims_m": _vec(i.dim_x_m, i.dim_y_m, i.dim_z_m),
                "tags": [
                    {
                        "epc": t.epc,
                        "offset_m": [t.offset_x_m, t.offset_y_m, t.offset_z_m],
                        "axis": _vec(t.axis_x, t.axis_y, t.axis_z),
                        "array": t.array_name,
                        "index": t.array_index,
                    }
                    for t in i.tags
                ],
            }
            for i in items
        ],
        "reference_tags": _reference_tags(session),
        "surfaces": surface_records(session),
    }


def _reference_tags(session: Session) -> list[dict[str, Any]]:
    return [
        {"epc": r.epc, "position_m": [r.x_m, r.y_m, r.z_m]}
        for r in session.scalars(select(ReferenceTag).order_by(ReferenceTag.epc))
    ]


def surface_records(session: Session) -> list[dict[str, Any]]:
    """The site's reflecting surfaces in layout.json form (formats.md section 3, ``surfaces``)."""
    out = []
    for s in session.scalars(select(Surface).order_by(Surface.surface_id)):
        surface: dict[str, Any] = {
            "surface_id": s.surface_id,
            "kind": s.kind,
            "point_m": [s.point_x_m, s.point_y_m, s.point_z_m],
            "normal": [s.normal_x, s.normal_y, s.normal_z],
        }
        lo, hi = _vec(s.min_x_m, s.min_y_m, s.min_z_m), _vec(s.max_x_m, s.max_y_m, s.max_z_m)
        if lo is not None:
            surface["min_m"] = lo
        if hi is not None:
            surface["max_m"] = hi
        if s.reflection is not None:
            surface["reflection"] = s.reflection
        out.append(surface)
    return out
