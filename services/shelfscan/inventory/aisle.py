"""What one aisle holds: its slots, the current positions of the items planned for it or found in
it, its items that were never located, and what the passes' coverage says of its unread items;
and a count per aisle and status for the whole site.

The console's aisle page is built from one call of :func:`aisle_contents` and one of
:func:`neighbour_aisles`: index lookups by aisle (``slots.aisle_id``) and then by slot, so one
aisle's page costs little more on a site of a hundred aisles than on a site of one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import case, func, select, union
from sqlalchemy.orm import Session, aliased

from shelfscan.config import get_settings
from shelfscan.coverage.service import MISSING as COVERAGE_MISSING
from shelfscan.coverage.service import NOT_COVERED as COVERAGE_NOT_COVERED
from shelfscan.coverage.service import READ, UNKNOWN, item_states
from shelfscan.coverage.service import UNREAD as COVERAGE_UNREAD
from shelfscan.errors import NotFoundError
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
    #: what the page draws of every item assigned to one of the aisle's slots or found in one, by
    #: item id: the fetch-location fields (formats.md section 4) ``item_id``, ``position_m``,
    #: ``sigma_m``, ``slot_id``, ``assigned_slot_id`` and the slot decision's ``status``,
    #: ``p_assigned``, ``most_probable_slot_id``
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


def neighbour_aisles(session: Session, aisle_id: str) -> tuple[str | None, str | None]:
    """The aisle ids just before and just after ``aisle_id`` in :func:`aisle_ids`' order (None at
    an end): two seeks of the index on ``slots.aisle_id`` in one round trip, not the whole list."""
    before = select(func.max(Slot.aisle_id)).where(Slot.aisle_id < aisle_id).scalar_subquery()
    after = select(func.min(Slot.aisle_id)).where(Slot.aisle_id > aisle_id).scalar_subquery()
    previous, following = session.execute(select(before, after)).one()
    return previous, following


#: The columns the aisle page draws of a located item; its slots by key, named from the aisle's
#: own slots or, for the few elsewhere, by one primary-key lookup.
_AISLE_COLUMNS = (
    Item.item_id,
    ItemPosition.x_m,
    ItemPosition.y_m,
    ItemPosition.z_m,
    ItemPosition.sigma_x_m,
    ItemPosition.sigma_y_m,
    ItemPosition.sigma_z_m,
    ItemPosition.slot_pk,
    Item.slot_pk,
    ItemPosition.most_probable_slot_pk,
    ItemPosition.status,
    ItemPosition.p_assigned,
)


def _located(slot_pk: Any, aisle_id: str) -> Any:
    """The located items whose ``slot_pk`` (assigned, or found in) is a slot of ``aisle_id``."""
    here = aliased(Slot)
    return (
        select(*_AISLE_COLUMNS)
        .select_from(Item)
        .join(ItemPosition, ItemPosition.item_pk == Item.id)
        .join(here, (here.id == slot_pk) & (here.aisle_id == aisle_id))
    )


def aisle_contents(session: Session, aisle_id: str) -> AisleContents:
    """The slots of ``aisle_id`` and the items planned for or found in them."""
    slots = load_slots(session, Slot.aisle_id == aisle_id, order_by=Slot.slot_id)
    if not slots.slot_id:
        raise NotFoundError(f"aisle {aisle_id!r} has no slots in the layout")
    slot_pks = slots.pk.tolist()
    # Each half goes from the aisle's slots (index on slots.aisle_id) through its own index
    # (items.slot_pk, item_positions.slot_pk) and touches only its own rows. An OR across the join
    # scans every item of the site; an IN list of the aisle's 320 slot keys, or joins to the slots
    # table for the slots' ids, led PostgreSQL's planner to scan whole tables (112,755 items,
    # 39,360 slots) for an aisle's thousand rows.
    query = union(_located(Item.slot_pk, aisle_id), _located(ItemPosition.slot_pk, aisle_id))
    rows = session.execute(query.order_by(query.selected_columns.item_id)).all()
    name: dict[int, tuple[str, str | None]] = {
        pk: (slot_id, aisle_id) for pk, slot_id in zip(slot_pks, slots.slot_id, strict=True)
    }
    elsewhere = sorted({pk for row in rows for pk in row[7:10] if pk is not None and pk not in name})
    for start in range(0, len(elsewhere), 500):  # the bound-parameter limits
        for pk, slot_id, aisle in session.execute(
            select(Slot.id, Slot.slot_id, Slot.aisle_id).where(Slot.id.in_(elsewhere[start : start + 500]))
        ):
            name[pk] = (slot_id, aisle)

    def slot_of(pk: int | None) -> str | None:
        return None if pk is None else name[pk][0]

    positions = [
        {
            "item_id": item_id,
            "position_m": [x, y, z],
            "sigma_m": [sx, sy, sz],
            "slot_id": slot_of(found),
            "assigned_slot_id": slot_of(planned),
            "most_probable_slot_id": slot_of(probable),
            "status": status,
            "p_assigned": p,
        }
        for item_id, x, y, z, sx, sy, sz, found, planned, probable, status, p in rows
    ]
    other = {name[pk][0]: name[pk][1] for pk in elsewhere}
    # the coverage states cover every item assigned here: those without a row above were never located
    states = item_states(session, get_settings(), slot_pks=slot_pks)
    with_position = {row["item_id"] for row in positions}
    never_located = [
        {"item_id": state["item_id"], "assigned_slot_id": state["assigned_slot_id"]}
        for state in states.values()
        if state["item_id"] not in with_position
    ]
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
