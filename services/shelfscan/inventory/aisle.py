"""What one aisle holds: its slots, the current positions of the items planned for it or found in
it, its items that were never located, and what the passes' coverage says of its unread items;
and a count per aisle and status for the whole site.

The console's aisle page is built from one call of :func:`aisle_contents`: a scan of the slots
for the aisle's, then index lookups by slot, so one aisle's page costs little more on a site of a
hundred aisles than on a site of one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import case, func, select, union
from sqlalchemy.orm import Session

from shelfscan.config import get_settings
from shelfscan.coverage.service import MISSING as COVERAGE_MISSING
from shelfscan.coverage.service import NOT_COVERED as COVERAGE_NOT_COVERED
from shelfscan.coverage.service import READ, UNKNOWN, item_states
from shelfscan.coverage.service import UNREAD as COVERAGE_UNREAD
from shelfscan.errors import NotFoundError
from shelfscan.inventory.locate import assigned_slot, location_json, location_query
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.slot_table import SlotTable, load_slots
from shelfscan.sites.models import Item, Slot

#: Coverage states an aisle shows beside the slot decision (``shelfscan.coverage.service``).
MISSING = COVERAGE_MISSING
UNREAD = COVERAGE_UNREAD
NOT_COVERED = COVERAGE_NOT_COVERED
#: An item without a position whose tags a pass did read (too few reads to place it).
NOT_LOCATED = "not_located"


def coverage_status(state: str) -> str:
    """The status an item without a position shows for its coverage state: ``missing``, ``unread``,
    ``not_covered`` (also when no pass's coverage of its slot is known), or ``not_located``."""
    if state == READ:
        return NOT_LOCATED
    return NOT_COVERED if state == UNKNOWN else state


@dataclass(frozen=True)
class AisleContents:
    aisle_id: str
    slots: SlotTable
    #: fetch-location rows (formats.md section 4 plus the slot decision) of every item assigned to
    #: one of the aisle's slots or found in one, by item id
    positions: list[dict[str, Any]]
    #: ``{"item_id", "assigned_slot_id"}`` of the aisle's planned items without a current position
    never_located: list[dict[str, Any]]
    #: slot id -> aisle id, for the slots the rows name outside this aisle
    other_aisles: dict[str, str | None]
    #: item id -> coverage state now (``coverage.service.item_states``) of the items assigned here
    coverage: dict[str, dict[str, Any]]


def aisle_ids(session: Session) -> list[str]:
    """Every aisle id of the layout, in order."""
    return list(
        session.scalars(
            select(Slot.aisle_id).where(Slot.aisle_id.is_not(None)).distinct().order_by(Slot.aisle_id)
        )
    )


def aisle_contents(session: Session, aisle_id: str) -> AisleContents:
    """The slots of ``aisle_id`` and the items planned for or found in them."""
    slots = load_slots(session, Slot.aisle_id == aisle_id, order_by=Slot.slot_id)
    if not slots.slot_id:
        raise NotFoundError(f"aisle {aisle_id!r} has no slots in the layout")
    slot_pks = slots.pk.tolist()
    # each half walks its own index (items.slot_pk, item_positions.slot_pk); an OR across the join
    # would scan every item of the site
    item_pks = union(
        select(Item.id).where(Item.slot_pk.in_(slot_pks)),
        select(ItemPosition.item_pk).where(ItemPosition.slot_pk.in_(slot_pks)),
    )
    positions = [
        location_json(r)
        for r in session.execute(location_query().where(Item.id.in_(item_pks)).order_by(Item.item_id))
    ]
    never_located = [
        {"item_id": item_id, "assigned_slot_id": slot_id}
        for item_id, slot_id in session.execute(
            select(Item.item_id, assigned_slot.slot_id)
            .join(assigned_slot, assigned_slot.id == Item.slot_pk)
            .outerjoin(ItemPosition, ItemPosition.item_pk == Item.id)
            .where(Item.slot_pk.in_(slot_pks), ItemPosition.item_pk.is_(None))
            .order_by(Item.item_id)
        )
    ]
    own = set(slots.slot_id)
    named = {
        s
        for row in positions
        for s in (row["assigned_slot_id"], row["slot_id"], row["most_probable_slot_id"])
        if s is not None and s not in own
    }
    other = (
        dict(
            session.execute(select(Slot.slot_id, Slot.aisle_id).where(Slot.slot_id.in_(sorted(named)))).all()
        )
        if named
        else {}
    )
    states = item_states(session, get_settings(), slot_pks=slot_pks)
    coverage = {state["item_id"]: state for state in states.values()}
    return AisleContents(aisle_id, slots, positions, never_located, other, coverage)


def status_counts_by_aisle(session: Session) -> dict[str, dict[str, int]]:
    """``{aisle_id: {status: n}}`` over the items planned for each aisle: their current status
    (``in_place``, ``misplaced``, ``uncertain``), or for those without a position what coverage
    says (:func:`coverage_status`: ``missing``, ``unread``, ``not_covered``, ``not_located``)."""
    unplaced = "unplaced"
    status = case((ItemPosition.item_pk.is_(None), unplaced), else_=ItemPosition.status)
    rows = session.execute(
        select(Slot.aisle_id, status, func.count())
        .select_from(Item)
        .join(Slot, Slot.id == Item.slot_pk)
        .outerjoin(ItemPosition, ItemPosition.item_pk == Item.id)
        .where(Slot.aisle_id.is_not(None))
        .group_by(Slot.aisle_id, status)
    ).all()
    out: dict[str, dict[str, int]] = {a: {} for a in aisle_ids(session)}
    for aisle, key, n in rows:
        if key != unplaced:
            out[aisle][key] = n
    # only the items without a position need their slots' coverage history
    unplaced_rows = session.execute(
        select(Item.id, Slot.id, Slot.aisle_id)
        .join(Slot, Slot.id == Item.slot_pk)
        .outerjoin(ItemPosition, ItemPosition.item_pk == Item.id)
        .where(Slot.aisle_id.is_not(None), ItemPosition.item_pk.is_(None))
    ).all()
    if unplaced_rows:
        states = item_states(session, get_settings(), slot_pks={r[1] for r in unplaced_rows})
        for item_pk, _, aisle in unplaced_rows:
            key = coverage_status(states[item_pk]["coverage"])
            out[aisle][key] = out[aisle].get(key, 0) + 1
    return out
