"""Inventory questions: positions and tags as listed, what a slot holds, the decisions, the missing
(by the passes' coverage) and the unexpected. The CLI's ``positions``/``tags``, the reports and the API call these."""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from shelfscan.config import get_settings
from shelfscan.coverage.models import SlotCoverage
from shelfscan.coverage.service import MISSING, NOT_COVERED, UNREAD, item_states
from shelfscan.epcs.gs1 import normalize_gtin
from shelfscan.epcs.models import Epc
from shelfscan.errors import NotFoundError
from shelfscan.estimates.models import ItemEstimate, TagEstimate
from shelfscan.inventory.fusion import best_per_key, variance_m2
from shelfscan.inventory.json_fields import iso, orientation_json
from shelfscan.inventory.locate import (
    assigned_slot,
    location_json,
    location_query,
    observed_slot,
    probable_slot,
)
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.pass_error_models import load_models, model_of
from shelfscan.inventory.slot_fusion import UNCERTAIN
from shelfscan.inventory.slot_table import load_slots
from shelfscan.passes.models import Pass, ReadBlock
from shelfscan.sites.models import Item, ReferenceTag, Slot, Tag


def newest_then_least_uncertain(row: Any) -> tuple[float, float]:
    """Rank of an ``(estimate, ..., observed_at)`` row: newest first, then the least uncertain."""
    est, observed = row[0], row[-1]
    return (observed.timestamp() if observed else 0.0, -variance_m2(est))


def _pass_pk(session: Session, pass_id: str) -> int:
    pk = session.scalar(select(Pass.id).where(Pass.pass_id == pass_id))
    if pk is None:
        raise NotFoundError(f"pass {pass_id!r} does not exist")
    return pk


def items_of_gtin(gtin: str) -> Any:
    """The item keys with a tag whose EPC is a unit of product ``gtin`` (a GTIN-14), as a subquery."""
    return select(Tag.item_pk).join(Epc, Epc.epc == Tag.epc).where(Epc.gtin == gtin)


def item_positions(
    session: Session, *, pass_id: str | None = None, plugin: str | None = None, gtin: str | None = None
) -> list[dict[str, Any]]:
    """Every located item's position: the current fused one, or with ``pass_id``/``plugin`` the
    newest estimate from that pass and/or plugin (the least uncertain where a pass has several);
    with ``gtin`` (any GTIN length) only the units of that product, as their tags' EPCs say."""
    units = items_of_gtin(normalize_gtin(gtin)) if gtin is not None else None
    if pass_id is None and plugin is None:
        query = location_query().order_by(Item.item_id)
        if units is not None:
            query = query.where(Item.id.in_(units))
        return [location_json(r) for r in session.execute(query)]
    query = (
        select(
            ItemEstimate,
            Item.item_id,
            Pass.pass_id,
            func.coalesce(ItemEstimate.observed_at, Pass.started_at, Pass.created_at),
        )
        .join(Item, Item.id == ItemEstimate.item_pk)
        .join(Pass, Pass.id == ItemEstimate.pass_pk)
    )
    if pass_id is not None:
        query = query.where(ItemEstimate.pass_pk == _pass_pk(session, pass_id))
    if plugin is not None:
        query = query.where(ItemEstimate.plugin == plugin)
    if units is not None:
        query = query.where(ItemEstimate.item_pk.in_(units))
    best = best_per_key(session.execute(query), key=lambda r: r[1], rank=newest_then_least_uncertain)
    slots = load_slots(session)
    out = []
    for item_id in sorted(best):
        est, _, p_id, observed = best[item_id]
        row: dict[str, Any] = {
            "item_id": item_id,
            "position_m": [est.x_m, est.y_m, est.z_m],
            "sigma_m": [est.sigma_x_m, est.sigma_y_m, est.sigma_z_m],
        }
        orientation = orientation_json(est.qx, est.qy, est.qz, est.qw, est.yaw_rad, est.up_axis)
        if orientation is not None:
            row["orientation"] = orientation
        if est.orientation_candidates:
            row["orientation_candidates"] = est.orientation_candidates
        row.update(
            {
                "slot_id": slots.containing(np.array([est.x_m, est.y_m, est.z_m])),
                "plugin": est.plugin,
                "pass_id": p_id,
                "observed_at": iso(observed),
                # one pass's evidence, not a decision: that takes the prior and every pass
                "status": None,
                "most_probable_slot_id": most_probable_slot(est.slot_probabilities, est.p_no_slot),
                "slot_probabilities": est.slot_probabilities,
            }
        )
        out.append(row)
    return out


def most_probable_slot(probabilities: dict[str, float] | None, p_no_slot: float | None) -> str | None:
    if not probabilities:
        return None
    slot, p = max(probabilities.items(), key=lambda sp: (sp[1], sp[0]))
    return slot if p >= (p_no_slot or 0.0) else None


def tag_positions(
    session: Session, *, pass_id: str | None = None, plugin: str | None = None
) -> list[dict[str, Any]]:
    """Per-tag positions, newest per EPC (within ``pass_id``/``plugin`` when given)."""
    query = select(
        TagEstimate, Pass.pass_id, func.coalesce(TagEstimate.observed_at, Pass.started_at, Pass.created_at)
    ).join(Pass, Pass.id == TagEstimate.pass_pk)
    if pass_id is not None:
        query = query.where(TagEstimate.pass_pk == _pass_pk(session, pass_id))
    if plugin is not None:
        query = query.where(TagEstimate.plugin == plugin)
    best = best_per_key(session.execute(query), key=lambda r: r[0].epc, rank=newest_then_least_uncertain)
    # sigma_m is the spread the pass's tag error model says the plugin's estimates had
    models = load_models(session, {e.pass_pk for e, _, _ in best.values()}, subject="tag")
    out = []
    for epc, (e, p, _) in sorted(best.items()):
        plugin_sigma_m = [e.sigma_x_m, e.sigma_y_m, e.sigma_z_m]
        out.append(
            {
                "epc": epc,
                "position_m": [e.x_m, e.y_m, e.z_m],
                "sigma_m": model_of(models, e).total_sigma_m(np.array(plugin_sigma_m)).tolist(),
                "plugin_sigma_m": plugin_sigma_m,
                "plugin": e.plugin,
                "pass_id": p,
            }
        )
    return out


def items_in_slot(session: Session, slot_id: str) -> dict[str, Any]:
    """Items planned for a slot and items observed in it (each with its current position)."""
    slot_pk = session.scalar(select(Slot.id).where(Slot.slot_id == slot_id))
    if slot_pk is None:
        raise NotFoundError(f"slot {slot_id!r} does not exist")
    assigned = sorted(session.scalars(select(Item.item_id).where(Item.slot_pk == slot_pk)))
    observed = [
        location_json(r)
        for r in session.execute(
            location_query().where(ItemPosition.slot_pk == slot_pk).order_by(Item.item_id)
        )
    ]
    seen = {o["item_id"] for o in observed}
    located = (
        {r.item_id for r in session.execute(location_query().where(Item.item_id.in_(assigned)))}
        if assigned
        else set()
    )
    return {
        "slot_id": slot_id,
        "assigned_item_ids": assigned,
        "observed": observed,
        "assigned_not_observed_here": [i for i in assigned if i not in seen],
        "assigned_never_located": [i for i in assigned if i not in located],
    }


def misplaced_rows(session: Session) -> list[dict[str, Any]]:
    """Rows of the misplacement report (formats.md section 4), most confident first."""
    rows = _decision_rows(session, ItemPosition.misplaced.is_(True))
    rows.sort(key=lambda row: (-(row["confidence"] or 0.0), row["item_id"]))
    return rows


def uncertain_rows(session: Session) -> list[dict[str, Any]]:
    """The "needs a look" items (status uncertain), the least likely in their slot first; each row
    as a misplacement row plus ``p_assigned``, ``passes_fused`` and the ``reason`` in words."""
    rows = _decision_rows(session, ItemPosition.status == UNCERTAIN)
    rows.sort(key=lambda row: (row["p_assigned"], row["item_id"]))
    return rows


def _decision_rows(session: Session, where: Any) -> list[dict[str, Any]]:
    query = (
        select(
            Item.item_id,
            assigned_slot.slot_id.label("assigned_slot_id"),
            observed_slot.slot_id.label("observed_slot_id"),
            ItemPosition.x_m,
            ItemPosition.y_m,
            ItemPosition.z_m,
            ItemPosition.distance_m,
            ItemPosition.confidence,
            Pass.pass_id,
            ItemPosition.sigma_x_m,
            ItemPosition.sigma_y_m,
            ItemPosition.sigma_z_m,
            ItemPosition.observed_at,
            ItemPosition.plugin,
            probable_slot.slot_id.label("most_probable_slot_id"),
            ItemPosition.slot_probabilities,
            ItemPosition.status,
            ItemPosition.p_assigned,
            ItemPosition.passes_fused,
            ItemPosition.status_reason,
        )
        .select_from(ItemPosition)
        .join(Item, Item.id == ItemPosition.item_pk)
        .join(Pass, Pass.id == ItemPosition.pass_pk)
        .outerjoin(assigned_slot, assigned_slot.id == Item.slot_pk)
        .outerjoin(observed_slot, observed_slot.id == ItemPosition.slot_pk)
        .outerjoin(probable_slot, probable_slot.id == ItemPosition.most_probable_slot_pk)
        .where(where)
    )
    return [
        {
            "item_id": r.item_id,
            "assigned_slot_id": r.assigned_slot_id,
            "observed_slot_id": r.observed_slot_id,
            "position_m": [r.x_m, r.y_m, r.z_m],
            "distance_m": r.distance_m,
            "confidence": r.confidence,
            "pass_id": r.pass_id,
            "sigma_m": [r.sigma_x_m, r.sigma_y_m, r.sigma_z_m],
            "observed_at": iso(r.observed_at),
            "plugin": r.plugin,
            "most_probable_slot_id": r.most_probable_slot_id,
            "slot_probabilities": r.slot_probabilities,
            "status": r.status,
            "p_assigned": r.p_assigned,
            "passes_fused": r.passes_fused,
            "reason": r.status_reason,
        }
        for r in session.execute(query)
    ]


def _latest_pass_pk(session: Session) -> int:
    pk = session.scalar(
        select(Pass.id)
        .order_by(func.coalesce(Pass.started_at, Pass.created_at).desc(), Pass.id.desc())
        .limit(1)
    )
    if pk is None:
        raise NotFoundError("no pass has been ingested yet")
    return pk


def missing_items(session: Session, *, pass_id: str | None = None) -> dict[str, Any]:
    """What the pass's coverage makes of the items it did not read (``pass_id`` defaults to the
    newest pass): ``missing``, assigned to a slot the pass covered and unread in
    ``missing_after_passes`` covered passes in a row; ``unread``, covered but unread in fewer so
    far; ``not_covered``, assigned to a slot the pass did not cover (never missing).
    ``slots_scanned`` is the number of slots the pass covered; ``coverage_known`` is false for a
    pass whose coverage was never decided (``shelfscan coverage compute``), which then lists none.
    """
    settings = get_settings()
    pass_pk = _pass_pk(session, pass_id) if pass_id else _latest_pass_pk(session)
    counts = dict(
        session.execute(
            select(SlotCoverage.covered, func.count())
            .where(SlotCoverage.pass_pk == pass_pk)
            .group_by(SlotCoverage.covered)
        ).all()
    )
    states = item_states(session, settings, window=[pass_pk])
    grouped: dict[str, list[dict[str, Any]]] = {MISSING: [], UNREAD: [], NOT_COVERED: []}
    for state in sorted(states.values(), key=lambda s: s["item_id"]):
        if state["coverage"] in grouped:
            row = {"item_id": state["item_id"], "assigned_slot_id": state["assigned_slot_id"]}
            if state["coverage"] != NOT_COVERED:
                row["unread_passes"] = state["unread_passes"]
            grouped[state["coverage"]].append(row)
    pass_name = session.scalar(select(Pass.pass_id).where(Pass.id == pass_pk))
    return {
        "pass_id": pass_name,
        "slots_scanned": counts.get(True, 0),
        "missing": grouped[MISSING],
        "unread": grouped[UNREAD],
        "not_covered": grouped[NOT_COVERED],
        "slots_not_covered": counts.get(False, 0),
        "coverage_known": bool(counts),
        "missing_after_passes": settings.missing_after_passes,
    }


def unexpected_epcs(session: Session, *, pass_id: str | None = None) -> dict[str, Any]:
    """EPCs a pass read (or located) that are neither an item's tag nor a reference tag."""
    pass_pk = _pass_pk(session, pass_id) if pass_id else _latest_pass_pk(session)
    known = select(Tag.epc).union(select(ReferenceTag.epc))
    known_set = set(session.scalars(known))
    read_epcs = set(
        session.scalars(
            select(Epc.epc).where(
                Epc.id.in_(select(ReadBlock.epc_pk).where(ReadBlock.pass_pk == pass_pk).distinct())
            )
        )
    )
    located = {e.epc: e for e in session.scalars(select(TagEstimate).where(TagEstimate.pass_pk == pass_pk))}
    out = []
    for epc in sorted((read_epcs | set(located)) - known_set):
        row: dict[str, Any] = {"epc": epc, "position_m": None, "sigma_m": None}
        if epc in located:
            e = located[epc]
            row.update(
                position_m=[e.x_m, e.y_m, e.z_m],
                sigma_m=[e.sigma_x_m, e.sigma_y_m, e.sigma_z_m],
                plugin=e.plugin,
            )
        out.append(row)
    pass_name = session.scalar(select(Pass.pass_id).where(Pass.id == pass_pk))
    return {"pass_id": pass_name, "unexpected": out}
