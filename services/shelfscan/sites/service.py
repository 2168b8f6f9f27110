"""Importing a site's master data (``layout.json``) into slots, items, tags and reference tags.

An import makes the stored site equal to the file: slots, items and tags in the file are added or
updated, those of the same site missing from the file are dropped, and an EPC may move between
items or between an item and the reference tags. Importing the same file twice changes nothing
(not even ``sites.updated_at``). Everything happens in one transaction; a bad file changes nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import Engine, delete, select
from sqlalchemy.orm import Session

from shelfscan.db.base import utcnow
from shelfscan.db.engine import session_scope
from shelfscan.epcs.service import intern_epcs
from shelfscan.errors import InputError
from shelfscan.sites.layout import LayoutSpec, parse_layout
from shelfscan.sites.models import Item, ReferenceTag, Site, Slot, Surface, Tag


def import_layout(
    engine: Engine, source: Path | dict[str, Any], *, source_name: str = "layout.json"
) -> dict[str, int]:
    """Import ``source`` (a ``layout.json`` path or its decoded object); return the counts in it.

    Returns ``{"slots": N, "items": N, "tags": N, "reference_tags": N, "surfaces": N}``. Raises InputError naming
    the JSON path of the first problem, including ids and EPCs that belong to another site.
    """
    if isinstance(source, Path) and source_name == "layout.json":
        source_name = source.name
    layout = parse_layout(source, source_name=source_name)
    with session_scope(engine) as session:
        _apply(session, layout, source_name)
    return {
        "slots": len(layout.slots),
        "items": len(layout.items),
        "tags": sum(len(item.tags) for item in layout.items),
        "reference_tags": len(layout.reference_tags),
        "surfaces": len(layout.surfaces),
    }


def _assign(obj: object, **values: Any) -> bool:
    """Set only the attributes that differ, so an unchanged re-import issues no UPDATE."""
    changed = False
    for name, value in values.items():
        if getattr(obj, name) != value:
            setattr(obj, name, value)
            changed = True
    return changed


def _check_other_sites(session: Session, site: Site, layout: LayoutSpec, source_name: str) -> None:
    """Ids and EPCs are unique across sites: one owned by another site is an error, not a move."""

    def fail(path: str, what: str, owner_pk: int) -> None:
        owner = session.get(Site, owner_pk)
        raise InputError(
            f"{source_name}: {path}: {what} belongs to site {owner.site_id if owner else owner_pk}"
        )

    def owned_elsewhere(key: Any, owner: Any, keys: list[str]) -> dict[str, int]:
        # batched: one IN list per key would pass PostgreSQL's 65,535 bound parameters on a large
        # site (and SQLite's limit is lower still)
        found: dict[str, int] = {}
        for start in range(0, len(keys), 500):
            found.update(
                session.execute(
                    select(key, owner).where(key.in_(keys[start : start + 500]), owner != site.id)
                ).all()
            )
        return found

    slot_ids = [s.slot_id for s in layout.slots]
    taken = owned_elsewhere(Slot.slot_id, Slot.site_pk, slot_ids)
    for i, slot_id in enumerate(slot_ids):
        if slot_id in taken:
            fail(f"slots[{i}].slot_id", f"slot_id {slot_id}", taken[slot_id])
    item_ids = [it.item_id for it in layout.items]
    taken = owned_elsewhere(Item.item_id, Item.site_pk, item_ids)
    for i, item_id in enumerate(item_ids):
        if item_id in taken:
            fail(f"items[{i}].item_id", f"item_id {item_id}", taken[item_id])
    epc_paths = {
        tag.epc: f"items[{i}].tags[{j}].epc"
        for i, it in enumerate(layout.items)
        for j, tag in enumerate(it.tags)
    }
    epc_paths.update({ref.epc: f"reference_tags[{k}].epc" for k, ref in enumerate(layout.reference_tags)})
    if not epc_paths:
        return
    epcs = list(epc_paths)
    for start in range(0, len(epcs), 500):  # SQLite's bound-parameter limit
        batch = epcs[start : start + 500]
        rows = session.execute(
            select(Tag.epc, Item.site_pk)
            .join(Item, Tag.item_pk == Item.id)
            .where(Tag.epc.in_(batch), Item.site_pk != site.id)
        ).all()
        rows += session.execute(
            select(ReferenceTag.epc, ReferenceTag.site_pk).where(
                ReferenceTag.epc.in_(batch), ReferenceTag.site_pk != site.id
            )
        ).all()
        if rows:
            epc, owner = min(rows, key=lambda row: epc_paths[row[0]])
            fail(epc_paths[epc], f"EPC {epc}", owner)


def _apply(session: Session, layout: LayoutSpec, source_name: str) -> None:
    site = session.scalar(select(Site).where(Site.site_id == layout.site_id))
    changed = site is None
    if site is None:
        site = Site(site_id=layout.site_id)
        session.add(site)
        session.flush()
    _check_other_sites(session, site, layout, source_name)
    changed |= _assign(site, gln=layout.gln)

    slots = {s.slot_id: s for s in session.scalars(select(Slot).where(Slot.site_pk == site.id))}
    for spec in layout.slots:
        values = dict(
            aisle_id=spec.aisle_id,
            min_x_m=spec.min_m[0],
            min_y_m=spec.min_m[1],
            min_z_m=spec.min_m[2],
            max_x_m=spec.max_m[0],
            max_y_m=spec.max_m[1],
            max_z_m=spec.max_m[2],
            gln=spec.gln,
        )
        slot = slots.get(spec.slot_id)
        if slot is None:
            slot = slots[spec.slot_id] = Slot(site_pk=site.id, slot_id=spec.slot_id, **values)
            session.add(slot)
            changed = True
        else:
            changed |= _assign(slot, **values)
    session.flush()

    items = {it.item_id: it for it in session.scalars(select(Item).where(Item.site_pk == site.id))}
    for spec in layout.items:
        dims = spec.dims_m or (None, None, None)
        values = dict(
            sku=spec.sku,
            slot_pk=slots[spec.slot_id].id if spec.slot_id else None,
            dim_x_m=dims[0],
            dim_y_m=dims[1],
            dim_z_m=dims[2],
        )
        item = items.get(spec.item_id)
        if item is None:
            item = items[spec.item_id] = Item(site_pk=site.id, item_id=spec.item_id, **values)
            session.add(item)
            changed = True
        else:
            changed |= _assign(item, **values)
    session.flush()

    wanted_tags = {tag.epc: (items[spec.item_id], tag) for spec in layout.items for tag in spec.tags}
    wanted_refs = {ref.epc: ref for ref in layout.reference_tags}
    site_item_pks = select(Item.id).where(Item.site_pk == site.id)
    tags = {t.epc: t for t in session.scalars(select(Tag).where(Tag.item_pk.in_(site_item_pks)))}
    refs = {r.epc: r for r in session.scalars(select(ReferenceTag).where(ReferenceTag.site_pk == site.id))}
    # Drop first, so an EPC moving between an item and the reference tags never meets itself.
    for epc in [e for e in tags if e not in wanted_tags]:
        session.delete(tags.pop(epc))
        changed = True
    for epc in [e for e in refs if e not in wanted_refs]:
        session.delete(refs.pop(epc))
        changed = True
    session.flush()
    for epc, (item, spec) in wanted_tags.items():
        axis = spec.axis or (None, None, None)
        values = dict(
            item_pk=item.id,
            offset_x_m=spec.offset_m[0],
            offset_y_m=spec.offset_m[1],
            offset_z_m=spec.offset_m[2],
            axis_x=axis[0],
            axis_y=axis[1],
            axis_z=axis[2],
            array_name=spec.array,
            array_index=spec.index,
        )
        tag = tags.get(epc)
        if tag is None:
            session.add(Tag(epc=epc, **values))
            changed = True
        else:
            changed |= _assign(tag, **values)
    for epc, spec in wanted_refs.items():
        values = dict(x_m=spec.position_m[0], y_m=spec.position_m[1], z_m=spec.position_m[2])
        ref = refs.get(epc)
        if ref is None:
            session.add(ReferenceTag(site_pk=site.id, epc=epc, **values))
            changed = True
        else:
            changed |= _assign(ref, **values)
    session.flush()

    wanted_item_ids = {s.item_id for s in layout.items}
    gone_items = [it.id for item_id, it in items.items() if item_id not in wanted_item_ids]
    if gone_items:
        session.execute(
            delete(Item).where(Item.id.in_(gone_items)), execution_options={"synchronize_session": False}
        )
        changed = True
    wanted_slot_ids = {s.slot_id for s in layout.slots}
    gone_slots = [s.id for slot_id, s in slots.items() if slot_id not in wanted_slot_ids]
    if gone_slots:
        session.execute(
            delete(Slot).where(Slot.id.in_(gone_slots)), execution_options={"synchronize_session": False}
        )
        changed = True

    changed |= _apply_surfaces(session, site, layout)
    intern_epcs(session.connection(), [*wanted_tags, *wanted_refs])
    if changed:
        site.updated_at = utcnow()


def _apply_surfaces(session: Session, site: Site, layout: LayoutSpec) -> bool:
    """Make the site's surfaces those of the file (surface ids are per site); True if anything changed."""
    changed = False
    stored = {s.surface_id: s for s in session.scalars(select(Surface).where(Surface.site_pk == site.id))}
    wanted = {spec.surface_id for spec in layout.surfaces}
    for surface_id in [i for i in stored if i not in wanted]:
        session.delete(stored.pop(surface_id))
        changed = True
    for spec in layout.surfaces:
        lo = spec.min_m or (None, None, None)
        hi = spec.max_m or (None, None, None)
        values = dict(
            kind=spec.kind,
            point_x_m=spec.point_m[0],
            point_y_m=spec.point_m[1],
            point_z_m=spec.point_m[2],
            normal_x=spec.normal[0],
            normal_y=spec.normal[1],
            normal_z=spec.normal[2],
            min_x_m=lo[0],
            min_y_m=lo[1],
            min_z_m=lo[2],
            max_x_m=hi[0],
            max_y_m=hi[1],
            max_z_m=hi[2],
            reflection=spec.reflection,
        )
        surface = stored.get(spec.surface_id)
        if surface is None:
            session.add(Surface(site_pk=site.id, surface_id=spec.surface_id, **values))
            changed = True
        else:
            changed |= _assign(surface, **values)
    session.flush()
    return changed
