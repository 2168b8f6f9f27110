"""Fetch-location: where item X is now, for picking arms and the WMS (the service's hot path).

An item id, the EPC of one of its tags (in hex, or as an EPC URI or GS1 Digital Link URI naming
its identity), or a bare EPC outside the layout; one at a time or in batches. This is the one
place a key becomes an item or an EPC (:func:`epc_candidates`). The answer follows formats.md
section 4, with the slot decision beside it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import ARRAY, ColumnElement, Connection, Select, String, any_, bindparam, func, select
from sqlalchemy.orm import InstrumentedAttribute, Session, aliased

from shelfscan.epcs.gs1 import ItemKey, parse_key
from shelfscan.epcs.service import epcs_of_identities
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
    """Where item ``key`` (an item id, the EPC of one of its tags in hex or as a GS1 URI, or a bare
    EPC) is now.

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


def among(
    session: Session | Connection, column: InstrumentedAttribute[str], values: Sequence[str] | set[str]
) -> ColumnElement[bool]:
    """``column`` is one of ``values``: one array parameter on PostgreSQL (``= ANY(%s)``), ``IN``
    elsewhere.

    An ``IN`` list of a thousand values is a thousand bind parameters, each rendered into the SQL,
    and psycopg splits that text again on every execution: at a 1,000-id batch that cost more CPU
    than the database's work, and the statement text differs with every batch size.
    """
    connection = session if isinstance(session, Connection) else session.connection()
    if connection.dialect.name == "postgresql":
        return column == any_(bindparam(None, sorted(values), type_=ARRAY(String)))
    return column.in_(sorted(values))


def locate_many(session: Session | Connection, keys: Sequence[str]) -> dict[str, Any]:
    """Batch form of :func:`locate`: ``{"locations": [...], "not_found": [{"id", "reason"}]}``, in
    the order asked. Item ids take one query, EPCs one more (and GS1 URIs one more before it), and
    the reasons for what is not found three more, however many ids the batch has."""
    if not keys:
        return {"locations": [], "not_found": []}
    by_item = _rows_by_item_id(session, set(keys))
    results: dict[str, dict[str, Any]] = {k: location_json(by_item[k]) for k in keys if k in by_item}
    rest = [k for k in keys if k not in results]
    candidates, reasons = epc_candidates(session, rest)
    wanted = {epc for k in rest for epc in candidates.get(k, ())}
    if wanted:
        tag_query = (
            location_query()
            .add_columns(Tag.epc.label("tag_epc"))
            .join(Tag, Tag.item_pk == Item.id)
            .where(among(session, Tag.epc, wanted))
        )
        by_epc = {row.tag_epc: row for row in session.execute(tag_query)}
        for key in rest:
            epc = next((e for e in candidates.get(key, ()) if e in by_epc), None)
            if epc is not None:
                results[key] = {**location_json(by_epc[epc]), "epc": epc}
        rest = [k for k in rest if k not in results]
    reasons.update(_why_not_found_many(session, [k for k in rest if k not in reasons], candidates))
    not_found = [{"id": k, "reason": reasons[k]} for k in rest]
    for nf in not_found:
        if nf["reason"] is None:
            epc = _bare_epc(session, candidates[nf["id"]])
            results[nf["id"]] = _bare_tag_location(session, epc)
    return {
        "locations": [results[k] for k in keys if k in results],
        "not_found": [nf for nf in not_found if nf["reason"] is not None],
    }


#: The batch statement, for the PostgreSQL driver path of :func:`_rows_by_item_id`.
BY_ITEM_IDS = location_query().where(Item.item_id == any_(bindparam("keys", type_=ARRAY(String))))
_by_item_ids_sql: list[str] = []


def _rows_by_item_id(session: Session | Connection, keys: set[str]) -> dict[str, Mapping[str, Any]]:
    """The location rows of the items among ``keys``, by item id.

    On a PostgreSQL connection of its own (the API's), the precompiled statement runs on the
    driver's cursor, whose rows are plain dicts: at a thousand rows SQLAlchemy's row objects and
    result processing cost as much CPU as the query. psycopg gives the JSON columns decoded and
    the times zone-aware, as the ORM path does.
    """
    if isinstance(session, Connection) and session.dialect.name == "postgresql":
        if not _by_item_ids_sql:
            _by_item_ids_sql.append(str(BY_ITEM_IDS.compile(dialect=session.dialect)))
        from psycopg.rows import dict_row  # only here: SQLite's commands need not load the driver

        driver = session.connection.driver_connection
        with driver.cursor(row_factory=dict_row) as cursor:  # type: ignore[union-attr]
            cursor.execute(_by_item_ids_sql[0], {"keys": sorted(keys)})
            return {row["item_id"]: row for row in cursor}
    return {
        row.item_id: row
        for row in session.execute(location_query().where(among(session, Item.item_id, keys)))
    }


def epc_candidates(
    session: Session | Connection, keys: Sequence[str]
) -> tuple[dict[str, list[str]], dict[str, str]]:
    """The one place a key that is not an item id becomes EPCs: ``({key: [hex EPC, ...]}, {key:
    why it names none})``.

    A key is an EPC in hex (any case), an EPC pure identity, tag or raw URI, or a GS1 Digital Link
    URI (docs/gs1.md); a URI names the stored EPCs that decode to its identity (several where the
    same identity was written with different filter values). One query for all the URIs.
    """
    parsed: dict[str, ItemKey] = {}
    reasons: dict[str, str] = {}
    for key in keys:
        try:
            parsed[key] = parse_key(key)
        except InputError as exc:
            reasons[key] = exc.message
    by_identity = epcs_of_identities(
        session,
        epc_uris=[k.epc_uri for k in parsed.values() if k.epc_uri],
        element_strings=[k.element_string for k in parsed.values() if k.element_string],
    )
    candidates: dict[str, list[str]] = {}
    for key, item_key in parsed.items():
        identity = item_key.epc_uri or item_key.element_string
        if identity is not None:
            candidates[key] = by_identity.get(identity, [])
            if not candidates[key]:
                reasons[key] = f"no EPC read or planned decodes to {identity}"
        else:
            candidates[key] = [item_key.epc_hex or key.upper()]
    return candidates, reasons


def _why_not_found_many(
    session: Session | Connection, keys: Sequence[str], candidates: Mapping[str, Sequence[str]]
) -> dict[str, str | None]:
    """Why each key has no position (None: an EPC outside the layout that was located), in three queries."""
    if not keys:
        return {}
    epcs = {epc for k in keys for epc in candidates[k]}
    items = set(session.scalars(select(Item.item_id).where(among(session, Item.item_id, set(keys)))))
    tag_items = {
        epc: item_id
        for epc, item_id in session.execute(
            select(Tag.epc, Item.item_id)
            .join(Item, Tag.item_pk == Item.id)
            .where(among(session, Tag.epc, epcs))
        )
    }
    estimated = set(
        session.scalars(select(TagEstimate.epc).where(among(session, TagEstimate.epc, epcs)).distinct())
    )
    reasons: dict[str, str | None] = {}
    for key in keys:
        tagged = [e for e in candidates[key] if e in tag_items]
        if key in items:
            reasons[key] = f"item {key!r} is in the layout but has not been located by any pass yet"
        elif tagged:
            reasons[key] = (
                f"EPC {tagged[0]} belongs to item {tag_items[tagged[0]]!r}, which has not been located by any pass yet"
            )
        elif any(e in estimated for e in candidates[key]):
            reasons[key] = None
        elif candidates[key] == [key.upper()]:
            reasons[key] = f"no item with id {key!r} and no EPC {key.upper()!r} is known"
        else:
            reasons[key] = (
                f"{key!r} names EPC {candidates[key][0]}, which is no item's tag and no pass has located"
            )
    return reasons


def _bare_epc(session: Session | Connection, epcs: Sequence[str]) -> str:
    """Of the EPCs a key names, the one a plugin located (the first, when there is one choice)."""
    if len(epcs) == 1:
        return epcs[0]
    located = set(session.scalars(select(TagEstimate.epc).where(TagEstimate.epc.in_(epcs)).distinct()))
    return next(e for e in epcs if e in located)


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
