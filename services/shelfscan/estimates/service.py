"""Storing a localization run's results: replace, never duplicate.

Each run of a plugin on a pass replaces that plugin's rows for the pass in one transaction, so a
retried or re-run job leaves exactly one result per (pass, plugin, tag) and (pass, plugin, item).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from datetime import datetime

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from shelfscan.estimates.models import ItemEstimate as ItemRow
from shelfscan.estimates.models import TagEstimate as TagRow
from shelfscan.localize.api import ItemEstimate, TagEstimate
from shelfscan.localize.heard_position import HeardPosition
from shelfscan.sites.models import Item

#: keys per ``IN (...)`` list: below SQLite's bound-parameter limit
_BATCH = 5_000


def replace_results(
    session: Session,
    *,
    pass_pk: int,
    plugin: str,
    plugin_version: str,
    params_hash: str,
    tags: Sequence[TagEstimate],
    items: Sequence[ItemEstimate],
    job_pk: int | None = None,
    tag_observed_at: Mapping[str, datetime] | None = None,
    item_observed_at: Mapping[str, datetime] | None = None,
    item_tags_used: Mapping[str, int] | None = None,
    item_heard_height_m: Mapping[str, float] | None = None,
    item_heard_position: Mapping[str, HeardPosition] | None = None,
    only_epcs: Collection[str] | None = None,
    only_items: Collection[str] | None = None,
) -> tuple[int, int]:
    """Replace ``plugin``'s estimates for the pass; return (tags stored, items stored).

    With ``only_epcs`` and ``only_items`` (one shard of a pass), only the rows of those tags and
    items are replaced; the rest of the pass's rows stay.

    Items not in the layout cannot be stored as item estimates (they have no row); their tags are
    still stored. ``item_heard_height_m`` is the height each item was heard best from
    (``shelfscan.localize.heard_height``) and ``item_heard_position`` where along the track it
    was heard from (``shelfscan.localize.heard_position``), the same whichever plugin placed it.
    """
    if only_epcs is None and only_items is None:
        session.execute(delete(TagRow).where(TagRow.pass_pk == pass_pk, TagRow.plugin == plugin))
        session.execute(delete(ItemRow).where(ItemRow.pass_pk == pass_pk, ItemRow.plugin == plugin))
    else:
        epcs, item_ids = sorted(only_epcs or ()), sorted(only_items or ())
        for start in range(0, len(epcs), _BATCH):
            session.execute(
                delete(TagRow).where(
                    TagRow.pass_pk == pass_pk,
                    TagRow.plugin == plugin,
                    TagRow.epc.in_(epcs[start : start + _BATCH]),
                )
            )
        for start in range(0, len(item_ids), _BATCH):
            keys = select(Item.id).where(Item.item_id.in_(item_ids[start : start + _BATCH]))
            session.execute(
                delete(ItemRow).where(
                    ItemRow.pass_pk == pass_pk, ItemRow.plugin == plugin, ItemRow.item_pk.in_(keys)
                )
            )
    common = {
        "pass_pk": pass_pk,
        "job_pk": job_pk,
        "plugin": plugin,
        "plugin_version": plugin_version,
        "params_hash": params_hash,
    }
    tag_rows = []
    for t in tags:
        p, s = np.asarray(t.position_m, float), np.asarray(t.sigma_m, float)
        tag_rows.append(
            {
                **common,
                "epc": t.epc,
                "x_m": p[0],
                "y_m": p[1],
                "z_m": p[2],
                "sigma_x_m": s[0],
                "sigma_y_m": s[1],
                "sigma_z_m": s[2],
                "quality": t.quality,
                "reads_used": int(t.reads_used),
                "observed_at": (tag_observed_at or {}).get(t.epc),
            }
        )
    item_pks = (
        dict(
            session.execute(
                select(Item.item_id, Item.id).where(Item.item_id.in_([i.item_id for i in items]))
            ).all()
        )
        if items
        else {}
    )
    item_rows = []
    for it in items:
        if it.item_id not in item_pks:
            continue
        p, s = np.asarray(it.position_m, float), np.asarray(it.sigma_m, float)
        o = it.orientation
        q = np.asarray(o.quaternion_xyzw, float) if o is not None else [None] * 4
        item_rows.append(
            {
                **common,
                "item_pk": item_pks[it.item_id],
                "x_m": p[0],
                "y_m": p[1],
                "z_m": p[2],
                "sigma_x_m": s[0],
                "sigma_y_m": s[1],
                "sigma_z_m": s[2],
                "qx": q[0],
                "qy": q[1],
                "qz": q[2],
                "qw": q[3],
                "yaw_rad": None if o is None else float(o.yaw_rad),
                "up_axis": None if o is None else o.up_axis,
                "orientation_candidates": orientation_candidates_json(plugin, it),
                "quality": it.quality,
                "tags_used": int((item_tags_used or {}).get(it.item_id, 0)),
                "observed_at": (item_observed_at or {}).get(it.item_id),
                "heard_height_m": (item_heard_height_m or {}).get(it.item_id),
                **_heard_position_columns((item_heard_position or {}).get(it.item_id)),
                **_slot_probability_columns(plugin, it),
            }
        )
    if tag_rows:
        session.execute(TagRow.__table__.insert(), _plain(tag_rows))
    if item_rows:
        session.execute(ItemRow.__table__.insert(), _plain(item_rows))
    return len(tag_rows), len(item_rows)


def _heard_position_columns(heard: HeardPosition | None) -> dict[str, float | None]:
    if heard is None:
        return {"heard_x_m": None, "heard_y_m": None, "track_heading_rad": None}
    return {"heard_x_m": heard.x_m, "heard_y_m": heard.y_m, "track_heading_rad": heard.track_heading_rad}


def orientation_candidates_json(plugin: str, item: ItemEstimate) -> list[dict[str, object]] | None:
    """The plugin's orientation candidates as stored (formats.md section 4), or None where it gave none.

    The contract: probabilities in [0, 1] summing to at most 1 (1e-6 of rounding allowed), most
    probable first; anything else is the plugin's error and fails the run, naming the item.
    """
    cands = item.orientation_candidates
    if not cands:
        return None
    probs = [float(c.probability) for c in cands]
    if any(not (0.0 <= v <= 1.0) for v in probs) or sum(probs) > 1.0 + 1e-6:
        raise ValueError(
            f"plugin {plugin!r}, item {item.item_id!r}: orientation candidate probabilities {probs} "
            "must lie in [0, 1] and sum to at most 1"
        )
    if any(a < b for a, b in zip(probs, probs[1:])):
        raise ValueError(
            f"plugin {plugin!r}, item {item.item_id!r}: orientation candidates not most probable first"
        )
    return [
        {
            "quaternion_xyzw": [float(v) for v in c.orientation.quaternion_xyzw],
            "yaw_rad": float(c.orientation.yaw_rad),
            "up_axis": c.orientation.up_axis,
            "probability": round(float(c.probability), 6),
        }
        for c in cands
    ]


def _slot_probability_columns(plugin: str, item: ItemEstimate) -> dict[str, object]:
    """The plugin's per-pass slot probabilities as stored, or nulls for the inventory to derive.

    The contract: probabilities in [0, 1] whose sum is at most 1, the remainder being P(in no
    listed slot). A sum above 1 by rounding (1e-6) is renormalized; anything else is the plugin's
    error and fails the run, naming the item.
    """
    given = item.slot_probabilities
    if given is None:
        return {"slot_probabilities": None, "p_no_slot": None, "slot_probabilities_source": None}
    probabilities = {str(k): float(v) for k, v in given.items()}
    bad = {k: v for k, v in probabilities.items() if not (0.0 <= v <= 1.0)}
    total = sum(probabilities.values())
    if bad or total > 1.0 + 1e-6:
        problem = f"{bad} outside [0, 1]" if bad else f"sum {total:.6g} > 1"
        raise ValueError(f"plugin {plugin!r}, item {item.item_id!r}: slot_probabilities {problem}")
    if total > 1.0:
        probabilities = {k: v / total for k, v in probabilities.items()}
        total = 1.0
    return {
        "slot_probabilities": probabilities,
        "p_no_slot": max(0.0, 1.0 - total),
        "slot_probabilities_source": "plugin",
    }


def _plain(rows: list[dict]) -> list[dict]:
    """numpy scalars to Python numbers, which every DBAPI driver accepts."""
    return [{k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()} for row in rows]
