"""A night's inventory as an EPCIS 2.0 document (JSON-LD), for a WMS or an EPCIS repository.

One ``ObjectEvent`` per item located in the night's passes (action ``OBSERVE``, bizStep
``cycle_counting``), and one more per item whose slot decision from that night is *misplaced*.
docs/epcis.md gives the mapping field by field and why these event types (GS1 EPCIS 2.0 and
CBV 2.0).

Identifiers: an item's tags as EPC pure identity URIs where their bits decode to one
(:mod:`shelfscan.epcs.gs1`), else as TDS raw URIs ``urn:epc:raw:<bits>.x<hex>``, which EPCIS accepts for any EPC. Locations: the site's and slot's ``gln`` from
layout.json, else ``urn:shelfscan:site:<site_id>`` and ``urn:shelfscan:site:<site_id>:slot:<slot_id>``.
What EPCIS has no field for (the position in ``map`` and its sigma, the slot decision) is in the
``shelfscan:`` extension namespace declared in ``@context``.
"""

from __future__ import annotations

import uuid
from datetime import UTC, date, datetime
from typing import Any
from urllib.parse import quote

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from shelfscan.config import Settings
from shelfscan.db.base import utcnow
from shelfscan.epcs.models import Epc
from shelfscan.estimates.models import ItemEstimate
from shelfscan.inventory.fusion import best_per_key
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.queries import newest_then_least_uncertain
from shelfscan.inventory.slot_fusion import MISPLACED
from shelfscan.inventory.slot_table import load_slots
from shelfscan.passes.models import Pass
from shelfscan.reports.nights import night_passes, parse_date
from shelfscan.sites.models import Item, Site, Slot, Tag

#: The standard's JSON-LD context (EPCIS 2.0's JSON-LD binding), and ours for the extension fields.
EPCIS_CONTEXT = "https://ref.gs1.org/standards/epcis/2.0.0/epcis-context.jsonld"
NAMESPACE = "urn:shelfscan:epcis:"
CONTEXT = [EPCIS_CONTEXT, {"shelfscan": NAMESPACE}]
#: CBV's cycle_counting: counting the objects within a location to obtain an accurate inventory
#: for business needs other than accounting, which a robot's nightly pass is (CBV has no
#: "inventorying"; docs/epcis.md).
BIZ_STEP = "cycle_counting"
MEDIA_TYPE = "application/ld+json"
#: Event ids are name-based UUIDs (RFC 4122 version 5) of the night, the item and the kind, so
#: exporting a night twice gives the same ids and a repository can tell a resend from new events.
_EVENT_IDS = uuid.UUID("6f1d3c1e-5b8e-4f6a-9c59-2d0f3e9a7b41")


def raw_epc_uri(epc_hex: str) -> str:
    """TDS's raw URI of an EPC no scheme decodes: its bit length and hex."""
    return f"urn:epc:raw:{4 * len(epc_hex)}.x{epc_hex.upper()}"


def site_uri(site_id: str) -> str:
    return f"urn:shelfscan:site:{quote(site_id, safe='')}"


def slot_uri(site_id: str, slot_id: str) -> str:
    return f"{site_uri(site_id)}:slot:{quote(slot_id, safe='')}"


def _time(value: datetime | None) -> str:
    """EPCIS's dateTime in UTC with milliseconds (EPCIS wants an explicit offset)."""
    value = value or utcnow()
    if value.tzinfo is None:
        value = value.replace(tzinfo=UTC)
    return value.astimezone(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _event_id(day: date, item_id: str, kind: str) -> str:
    return f"urn:uuid:{uuid.uuid5(_EVENT_IDS, f'{day.isoformat()}|{kind}|{item_id}')}"


def night_document(session: Session, settings: Settings, night: str | date | None) -> dict[str, Any]:
    """The EPCIS document of the night of ``night`` (an ISO date; today when None)."""
    day = parse_date(night)
    passes = dict(night_passes(session, day, settings))
    events = _observations(session, day, passes) + _misplacements(session, day, passes)
    return {
        "@context": CONTEXT,
        "type": "EPCISDocument",
        "schemaVersion": "2.0",
        "creationDate": _time(utcnow()),
        "epcisBody": {"eventList": events},
    }


class _Places:
    """Where things are, as EPCIS location ids: sites, slots by id, and the slot of a point."""

    def __init__(self, session: Session) -> None:
        self.sites = {
            pk: (site_id, gln)
            for pk, site_id, gln in session.execute(select(Site.id, Site.site_id, Site.gln))
        }
        self.slots = {
            slot_id: (site_pk, gln)
            for slot_id, site_pk, gln in session.execute(select(Slot.slot_id, Slot.site_pk, Slot.gln))
        }
        self.boxes = load_slots(session)

    def site(self, site_pk: int) -> str:
        site_id, gln = self.sites[site_pk]
        return gln or site_uri(site_id)

    def slot(self, slot_id: str | None, site_pk: int) -> str:
        if slot_id is None:
            return self.site(site_pk)
        slot_site_pk, gln = self.slots[slot_id]
        return gln or slot_uri(self.sites[slot_site_pk][0], slot_id)

    def containing(self, xyz: tuple[float, float, float]) -> str | None:
        return self.boxes.containing(np.array(xyz, dtype=float))


def _epc_lists(session: Session, item_pks: list[int]) -> dict[int, list[str]]:
    """Each item's tags as EPCIS identifiers, in the EPCs' order."""
    out: dict[int, list[str]] = {}
    if not item_pks:
        return out
    rows = session.execute(
        select(Tag.item_pk, Tag.epc, Epc.epc_uri)
        .outerjoin(Epc, Epc.epc == Tag.epc)
        .where(Tag.item_pk.in_(item_pks))
        .order_by(Tag.item_pk, Tag.epc)
    )
    for item_pk, epc, epc_uri in rows:
        out.setdefault(item_pk, []).append(epc_uri or raw_epc_uri(epc))
    return out


def _observations(session: Session, day: date, passes: dict[int, str]) -> list[dict[str, Any]]:
    """One ObjectEvent per item the night's passes located: its newest, then least uncertain,
    estimate of the night (the rule of ``shelfscan positions --pass-id``)."""
    if not passes:
        return []
    observed = func.coalesce(ItemEstimate.observed_at, Pass.started_at, Pass.created_at)
    rows = session.execute(
        select(ItemEstimate, Item.item_id, Item.id, Item.site_pk, Pass.pass_id, observed)
        .join(Item, Item.id == ItemEstimate.item_pk)
        .join(Pass, Pass.id == ItemEstimate.pass_pk)
        .where(ItemEstimate.pass_pk.in_(list(passes)))
    )
    best = best_per_key(rows, key=lambda r: r[1], rank=newest_then_least_uncertain)
    places = _Places(session)
    epcs = _epc_lists(session, [best[i][2] for i in best])
    events = []
    for item_id in sorted(best):
        est, _, item_pk, site_pk, pass_id, seen = best[item_id]
        xyz = (est.x_m, est.y_m, est.z_m)
        slot_id = places.containing(xyz)
        events.append(
            _object_event(
                day,
                item_id,
                "observe",
                seen,
                epcs.get(item_pk, []),
                places,
                site_pk,
                slot_id,
                pass_id,
                est.plugin,
                _position(xyz, (est.sigma_x_m, est.sigma_y_m, est.sigma_z_m)),
            )  # fmt: skip
        )
    return events


def _object_event(
    day: date,
    item_id: str,
    kind: str,
    seen: datetime | None,
    epc_list: list[str],
    places: Any,
    site_pk: int,
    slot_id: str | None,
    pass_id: str,
    plugin: str,
    position: dict[str, Any],
) -> dict[str, Any]:
    """One OBSERVE ObjectEvent of an item at a slot: what an observation and a misplacement share."""
    return {
        "type": "ObjectEvent",
        "eventID": _event_id(day, item_id, kind),
        "eventTime": _time(seen),
        "eventTimeZoneOffset": "+00:00",
        "epcList": epc_list,
        "action": "OBSERVE",
        "bizStep": BIZ_STEP,
        "readPoint": {"id": places.site(site_pk)},
        "bizLocation": {"id": places.slot(slot_id, site_pk)},
        "shelfscan:itemID": item_id,
        "shelfscan:slotID": slot_id,
        "shelfscan:passID": pass_id,
        "shelfscan:plugin": plugin,
        "shelfscan:position": position,
    }


def _position(xyz: tuple[float, float, float], sigma: tuple[float, float, float]) -> dict[str, Any]:
    """The position in the site frame ``map`` and its one-sigma uncertainty per axis, in metres,
    as scalars (a JSON-LD array is an unordered set, so a vector would lose its axes)."""
    x, y, z = (float(v) for v in xyz)
    sx, sy, sz = (float(v) for v in sigma)
    return {
        "shelfscan:frame": "map",
        "shelfscan:xM": x,
        "shelfscan:yM": y,
        "shelfscan:zM": z,
        "shelfscan:sigmaXM": sx,
        "shelfscan:sigmaYM": sy,
        "shelfscan:sigmaZM": sz,
    }


def _misplacements(session: Session, day: date, passes: dict[int, str]) -> list[dict[str, Any]]:
    """One ObjectEvent per item whose current slot decision is *misplaced* and rests on a pass
    of the night: bizLocation is where it stands (its most probable slot), the slot it should
    stand in is ``shelfscan:misplacement``'s ``assignedBizLocation``."""
    if not passes:
        return []
    assigned = Slot.__table__.alias("assigned")
    probable = Slot.__table__.alias("probable")
    rows = session.execute(
        select(
            ItemPosition,
            Item.item_id,
            Item.id,
            Item.site_pk,
            assigned.c.slot_id,
            probable.c.slot_id,
            Pass.pass_id,
        )
        .join(Item, Item.id == ItemPosition.item_pk)
        .join(Pass, Pass.id == ItemPosition.pass_pk)
        .outerjoin(assigned, assigned.c.id == Item.slot_pk)
        .outerjoin(probable, probable.c.id == ItemPosition.most_probable_slot_pk)
        .where(ItemPosition.status == MISPLACED, ItemPosition.pass_pk.in_(list(passes)))
        .order_by(Item.item_id)
    ).all()
    places = _Places(session)
    epcs = _epc_lists(session, [r[2] for r in rows])
    events = []
    for pos, item_id, item_pk, site_pk, assigned_slot, probable_slot, pass_id in rows:
        xyz = (pos.x_m, pos.y_m, pos.z_m)
        found_in = probable_slot or places.containing(xyz)
        event = _object_event(
            day, item_id, "misplaced", pos.observed_at, epcs.get(item_pk, []), places, site_pk, found_in,
            pass_id, pos.plugin, _position(xyz, (pos.sigma_x_m, pos.sigma_y_m, pos.sigma_z_m)),
        )  # fmt: skip
        event["shelfscan:misplacement"] = {
            "shelfscan:assignedBizLocation": places.slot(assigned_slot, site_pk),
            "shelfscan:assignedSlotID": assigned_slot,
            "shelfscan:pAssigned": pos.p_assigned,
            "shelfscan:passesFused": pos.passes_fused,
        }
        events.append(event)
    return events
