"""An item's estimates across passes and plugins: the evidence its current position was fused from,
and what came before."""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from shelfscan.errors import NotFoundError
from shelfscan.estimates.models import ItemEstimate
from shelfscan.inventory.json_fields import iso
from shelfscan.inventory.queries import most_probable_slot
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item, Slot


def item_history(session: Session, item_id: str) -> dict[str, Any]:
    """``{"item_id", "sku", "assigned_slot_id", "aisle_id", "estimates": [...]}``, newest first.

    Each estimate: pass, plugin (and version), when it was observed, position and sigma, quality,
    tags used, and P(assigned slot) from that pass alone with the pass's most probable slot (null
    until the inventory derived its slot probabilities, or when "in no slot" was the most probable).
    """
    item = session.execute(
        select(Item.id, Item.item_id, Item.sku, Slot.slot_id, Slot.aisle_id)
        .outerjoin(Slot, Slot.id == Item.slot_pk)
        .where(Item.item_id == item_id)
    ).first()
    if item is None:
        raise NotFoundError(f"item {item_id!r} is not in the layout")
    observed = func.coalesce(ItemEstimate.observed_at, Pass.started_at, Pass.created_at)
    rows = session.execute(
        select(ItemEstimate, Pass.pass_id, observed.label("observed"))
        .join(Pass, Pass.id == ItemEstimate.pass_pk)
        .where(ItemEstimate.item_pk == item.id)
        .order_by(observed.desc(), ItemEstimate.id.desc())
    ).all()
    estimates = []
    for est, pass_id, seen in rows:
        estimates.append(
            {
                "pass_id": pass_id,
                "plugin": est.plugin,
                "plugin_version": est.plugin_version,
                "observed_at": iso(seen),
                "position_m": [est.x_m, est.y_m, est.z_m],
                "sigma_m": [est.sigma_x_m, est.sigma_y_m, est.sigma_z_m],
                "quality": est.quality,
                "tags_used": est.tags_used,
                "p_assigned": (est.slot_probabilities or {}).get(item.slot_id),
                "most_probable_slot_id": most_probable_slot(est.slot_probabilities, est.p_no_slot),
            }
        )
    return {
        "item_id": item.item_id,
        "sku": item.sku,
        "assigned_slot_id": item.slot_id,
        "aisle_id": item.aisle_id,
        "estimates": estimates,
    }
