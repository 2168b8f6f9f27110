"""Fetch-location: where item X is now, for picking arms and the WMS (the service's hot path).

An item id, the EPC of one of its tags, or a bare EPC outside the layout; one at a time or in
batches. The answer follows formats.md section 4, with the slot decision beside it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import Connection, Select, bindparam, func, select
from sqlalchemy.orm import Session, aliased

from shelfscan.errors import InputError, NotFoundError
from shelfscan.estimates.models import TagEstimate
from shelfscan.inventory.json_fields import iso, orientation_json
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.slot_fusion import UNCERTAIN
from shelfscan.inventory.slot_table import load_slots
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item, Slot, Tag

observed_slot = aliased(Slot)
assigned_slot = aliased(Slot)
probable_slot = aliased(Slot)

#: The columns of a location row, each labelled: every reader (the ORM path, the precompiled fast
#: lane, the async PostgreSQL lane) takes them by name.
LOCATION_COLUMNS = (
    Item.item_id.label("item_id"),
    ItemPosition.x_m.label("x_m"),
    ItemPosition.y_m.label("y_m"),
    ItemPosition.z_m.label("z_m"),
    ItemPosition.sigma_x_m.label("sigma_x_m"),
    ItemPosition.sigma_y_m.label("sigma_y_m"),
    ItemPosition.sigma_z_m.label("sigma_z_m"),
    ItemPosition.qx.label("qx"),
    ItemPosition.qy.label("qy"),
    ItemPosition.qz.label("qz"),
    ItemPosition.qw.label("qw"),
    ItemPosition.yaw_rad.label("yaw_rad"),
    ItemPosition.up_axis.label("up_axis"),
    ItemPosition.orientation_candidates.label("orientation_candidates"),
    observed_slot.slot_id.label("slot_id"),
    ItemPosition.plugin.label("plugin"),
    Pass.pass_id.label("pass_id"),
    ItemPosition.observed_at.label("observed_at"),
    assigned_slot.slot_id.label("assigned_slot_id"),
    ItemPosition.approach_x.label("approach_x"),
    ItemPosition.approach_y.label("approach_y"),
    ItemPosition.approach_z.label("approach_z"),
    ItemPosition.passes_fused.label("passes_fused"),
    ItemPosition.misplaced.label("misplaced"),
    ItemPosition.distance_m.label("distance_m"),
    ItemPosition.confidence.label("confidence"),
    ItemPosition.status.label("status"),
    ItemPosition.p_assigned.label("p_assigned"),
    probable_slot.slot_id.label("most_probable_slot_id"),
    ItemPosition.slot_probabilities.label("slot_probabilities"),
    ItemPosition.status_reason.label("status_reason"),
)


def location_query() -> Select:  # type: ignore[type-arg]
    return (
        select(*LOCATION_COLUMNS)
        .select_from(Item)
        .join(ItemPosition, ItemPosition.item_pk == Item.id)
        .join(Pass, Pass.id == ItemPosition.pass_pk)
        .outerjoin(observed_slot, observed_slot.id == ItemPosition.slot_pk)
        .outerjoin(assigned_slot, assigned_slot.id == Item.slot_pk)
        .outerjoin(probable_slot, probable_slot.id == ItemPosition.most_probable_slot_pk)
    )


def _fields(row: Any) -> Mapping[str, Any]:
    """A location row by column name, whichever driver path made it."""
    return row._mapping if hasattr(row, "_mapping") else row


def location_json(row: Any) -> dict[str, Any]:
    """A row of the location query as formats.md section 4 (plus the fetch extras)."""
    r = _fields(row)
    out: dict[str, Any] = {
        "item_id": r["item_id"],
        "position_m": [r["x_m"], r["y_m"], r["z_m"]],
        "sigma_m": [r["sigma_x_m"], r["sigma_y_m"], r["sigma_z_m"]],
    }
    orientation = orientation_json(r["qx"], r["qy"], r["qz"], r["qw"], r["yaw_rad"], r["up_axis"])
    if orientation is not None:
        out["orientation"] = orientation
    candidates = r["orientation_candidates"]
    if isinstance(candidates, str):  # the fast paths skip the JSON result processor
        candidates = json.loads(candidates)
    if candidates:
        # ambiguous when the orientation record is absent: these say what it could be
        out["orientation_candidates"] = candidates
    out.update(
        {
            "slot_id": r["slot_id"],
            "plugin": r["plugin"],
            "pass_id": r["pass_id"],
            "observed_at": iso(r["observed_at"]),
            "assigned_slot_id": r["assigned_slot_id"],
            "misplaced": bool(r["misplaced"]),
            "distance_m": r["distance_m"],
            "confidence": r["confidence"],
            "passes_fused": r["passes_fused"],
        }
    )
    out.update(
        _slot_fields(
            r["status"],
            r["p_assigned"],
            r["most_probable_slot_id"],
            r["slot_probabilities"],
            r["status_reason"],
        )
    )
    if r["approach_x"] is not None:
        out["approach_normal"] = [r["approach_x"], r["approach_y"], r["approach_z"]]
    return out


def _slot_fields(
    status: str | None,
    p_assigned: float | None,
    most_probable: str | None,
    slot_probabilities: Any,
    status_reason: str | None,
) -> dict[str, Any]:
    """The slot decision of a position row: status, P(assigned), the most probable slot, the
    posterior per slot, and for an uncertain item its candidates and the reason."""
    if isinstance(slot_probabilities, str):  # the fast paths skip the JSON result processor
        slot_probabilities = json.loads(slot_probabilities)
    out: dict[str, Any] = {
        "status": status,
        "p_assigned": p_assigned,
        "most_probable_slot_id": most_probable,
        "slot_probabilities": slot_probabilities,
    }
    if status == UNCERTAIN and slot_probabilities is not None:
        out["candidate_slots"] = candidate_slots(slot_probabilities)
        out["status_reason"] = status_reason
    return out


def candidate_slots(slot_probabilities: dict[str, float], *, min_p: float = 0.01) -> list[dict[str, Any]]:
    """The slots an uncertain item may stand in, most probable first (``slot_id`` null: in no
    slot, the remainder); those under ``min_p`` are left out."""
    rest = max(0.0, 1.0 - sum(slot_probabilities.values()))
    pairs: list[tuple[str | None, float]] = [*slot_probabilities.items(), (None, rest)]
    pairs = [(slot, p) for slot, p in pairs if p >= min_p]
    pairs.sort(key=lambda sp: (-sp[1], sp[0] or ""))
    return [{"slot_id": slot, "probability": round(p, 4)} for slot, p in pairs]


#: The fetch-location statement, built and compiled once per dialect: at hundreds of requests per
#: second, building and compiling the select each time cost more CPU than the database did.
BY_ITEM_ID = location_query().where(Item.item_id == bindparam("key"))
_compiled_by_dialect: dict[str, tuple[str, tuple[str, ...] | None]] = {}


def _fetch_one(connection: Connection, key: str) -> Any:
    name = connection.dialect.name
    cached = _compiled_by_dialect.get(name)
    if cached is None:
        compiled = BY_ITEM_ID.compile(dialect=connection.dialect)
        cached = (str(compiled), tuple(compiled.positiontup) if compiled.positional else None)  # type: ignore[arg-type]
        _compiled_by_dialect[name] = cached
    sql, positions = cached
    params: Any = (key,) * len(positions) if positions is not None else {"key": key}
    row = connection.exec_driver_sql(sql, params).first()
    if row is None:
        return None
    # exec_driver_sql skips the result processors; observed_at comes back as the driver gives it.
    return _with_utc(row)


def _with_utc(row: Any) -> dict[str, Any]:
    values = dict(_fields(row))
    observed = values["observed_at"]
    if isinstance(observed, str):
        observed = datetime.fromisoformat(observed)
    if isinstance(observed, datetime) and observed.tzinfo is None:
        observed = observed.replace(tzinfo=UTC)
    values["observed_at"] = observed
    return values


def locate(session: Session | Connection, key: str) -> dict[str, Any]:
    """Where item ``key`` (an item id, or the EPC of one of its tags, or a bare EPC) is now.

    Takes a session or a plain connection: the API answers it on an autocommit connection.
    """
    found = locate_many(session, [key])
    if found["not_found"]:
        raise NotFoundError(found["not_found"][0]["reason"])
    return found["locations"][0]


def locate_fast(connection: Connection, key: str) -> dict[str, Any]:
    """:func:`locate` for the hot path: an item id is one precompiled query on ``connection``;
    anything else (an EPC, an unknown id) takes the general path."""
    row = _fetch_one(connection, key)
    if row is not None:
        return location_json(row)
    return locate(connection, key)


def locate_many(session: Session | Connection, keys: Sequence[str]) -> dict[str, Any]:
    """Batch form of :func:`locate`: ``{"locations": [...], "not_found": [{"id", "reason"}]}``, in
    the order asked. Item ids take one query, EPCs one more, and the reasons for what is not found
    three more, however many ids the batch has."""
    if not keys:
        return {"locations": [], "not_found": []}
    by_item = {
        row.item_id: row for row in session.execute(location_query().where(Item.item_id.in_(set(keys))))
    }
    results: dict[str, dict[str, Any]] = {k: location_json(by_item[k]) for k in keys if k in by_item}
    rest = [k for k in keys if k not in results]
    if rest:
        epcs = {k.upper(): k for k in rest}
        tag_query = (
            location_query()
            .add_columns(Tag.epc.label("tag_epc"))
            .join(Tag, Tag.item_pk == Item.id)
            .where(Tag.epc.in_(list(epcs)))
        )
        for row in session.execute(tag_query):
            key = epcs[row.tag_epc]
            results[key] = {**location_json(row), "epc": row.tag_epc}
        rest = [k for k in rest if k not in results]
    reasons = _why_not_found_many(session, rest)
    not_found = [{"id": k, "reason": reasons[k]} for k in rest]
    bare = [nf for nf in not_found if nf["reason"] is None]
    for nf in bare:
        results[nf["id"]] = _bare_tag_location(session, nf["id"].upper())
    return {
        "locations": [results[k] for k in keys if k in results],
        "not_found": [nf for nf in not_found if nf["reason"] is not None],
    }


def _why_not_found_many(session: Session | Connection, keys: Sequence[str]) -> dict[str, str | None]:
    """Why each key has no position (None: an EPC outside the layout that was located), in three queries."""
    if not keys:
        return {}
    upper = {k.upper() for k in keys}
    items = set(session.scalars(select(Item.item_id).where(Item.item_id.in_(set(keys)))))
    tag_items = {
        epc: item_id
        for epc, item_id in session.execute(
            select(Tag.epc, Item.item_id).join(Item, Tag.item_pk == Item.id).where(Tag.epc.in_(upper))
        )
    }
    estimated = set(session.scalars(select(TagEstimate.epc).where(TagEstimate.epc.in_(upper)).distinct()))
    reasons: dict[str, str | None] = {}
    for key in keys:
        epc = key.upper()
        if key in items:
            reasons[key] = f"item {key!r} is in the layout but has not been located by any pass yet"
        elif epc in tag_items:
            reasons[key] = (
                f"EPC {epc} belongs to item {tag_items[epc]!r}, which has not been located by any pass yet"
            )
        elif epc in estimated:
            reasons[key] = None
        else:
            reasons[key] = f"no item with id {key!r} and no EPC {epc!r} is known"
    return reasons


def _bare_tag_location(session: Session | Connection, epc: str) -> dict[str, Any]:
    observed = func.coalesce(TagEstimate.observed_at, Pass.started_at, Pass.created_at)
    row = session.execute(
        select(
            TagEstimate.x_m,
            TagEstimate.y_m,
            TagEstimate.z_m,
            TagEstimate.sigma_x_m,
            TagEstimate.sigma_y_m,
            TagEstimate.sigma_z_m,
            TagEstimate.plugin,
            Pass.pass_id,
            observed,
        )
        .join(Pass, Pass.id == TagEstimate.pass_pk)
        .where(TagEstimate.epc == epc)
        .order_by(observed.desc(), TagEstimate.id.desc())
        .limit(1)
    ).one()
    x, y, z, sx, sy, sz, plugin, pass_id, seen = row
    return {
        "item_id": None,
        "epc": epc,
        "position_m": [x, y, z],
        "sigma_m": [sx, sy, sz],
        "slot_id": _slot_containing(session, x, y, z),
        "plugin": plugin,
        "pass_id": pass_id,
        "observed_at": iso(seen),
    }


def _slot_containing(session: Session | Connection, x: float, y: float, z: float) -> str | None:
    boxes = load_slots(
        session,
        Slot.min_x_m <= x,
        Slot.max_x_m >= x,
        Slot.min_y_m <= y,
        Slot.max_y_m >= y,
        Slot.min_z_m <= z,
        Slot.max_z_m >= z,
    )
    return boxes.containing(np.array([x, y, z]))


def parse_keys(raw: Sequence[str] | None, *, field: str = "ids", limit: int = 1000) -> list[str]:
    """Validated ids of a batch request."""
    if not raw:
        raise InputError(f"{field}: give at least one item id or EPC")
    if len(raw) > limit:
        raise InputError(f"{field}: at most {limit} ids per request, got {len(raw)}")
    keys = [str(k).strip() for k in raw]
    if any(not k for k in keys):
        raise InputError(f"{field}: ids must be non-empty strings")
    if any("\x00" in k for k in keys):
        raise InputError(f"{field}: an id contains a NUL byte")
    return keys
