"""Keeping ``item_positions`` current: every item's fused position and its slot decision.

Called in the transaction that wrote a pass's estimates (the flow that localizes a stored pass),
so the fetch-location answer changes together with the estimates behind it.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import delete, func, insert, select, update
from sqlalchemy.orm import Session

from shelfscan.config import Settings, get_settings
from shelfscan.db.base import utcnow
from shelfscan.estimates.models import ItemEstimate
from shelfscan.inventory import geometry
from shelfscan.inventory.fusion import Fused, best_per_key, fuse
from shelfscan.inventory.heard_from import heard_centres
from shelfscan.inventory.models import ItemPosition
from shelfscan.inventory.pass_error_models import Models, load_models, model_of
from shelfscan.inventory.slot_evidence import PassEvidence, SiteSlots, decide_slot, derive_pass_probabilities
from shelfscan.inventory.slot_fusion import MISPLACED
from shelfscan.inventory.slot_table import load_slots
from shelfscan.localize.heard_position import HeardPosition
from shelfscan.passes.models import Pass
from shelfscan.sites.models import Item

#: SQLite allows 32766 bound parameters; stay well below it.
_CHUNK = 5000


def _chunks(values: Sequence[int]) -> Iterable[Sequence[int]]:
    for start in range(0, len(values), _CHUNK):
        yield values[start : start + _CHUNK]


def refresh_positions(
    session: Session,
    *,
    pass_pk: int | None = None,
    item_pks: Iterable[int] | None = None,
    settings: Settings | None = None,
) -> int:
    """Recompute the current position of the items a pass located (or of ``item_pks``; or of every
    item with estimates when both are None). Returns how many items now have a position.

    Call it in the transaction that wrote the estimates; it replaces the items' rows, so running it
    twice changes nothing.
    """
    settings = settings or get_settings()
    if item_pks is not None:
        pks = sorted(set(item_pks))
    elif pass_pk is not None:
        located = select(ItemEstimate.item_pk).where(ItemEstimate.pass_pk == pass_pk)
        # Items this pass positioned before a re-run that no longer locates them need a recompute too.
        previous = select(ItemPosition.item_pk).where(ItemPosition.pass_pk == pass_pk)
        pks = sorted(set(session.scalars(located)) | set(session.scalars(previous)))
    else:
        pks = sorted(set(session.scalars(select(ItemEstimate.item_pk).distinct())))
    if not pks:
        return 0

    sites = _site_slots(session)

    positioned = 0
    now = utcnow()
    for chunk in _chunks(pks):
        # written a chunk at a time: a night's items' rows would otherwise all be held at once
        rows: list[dict[str, Any]] = []
        derived: list[dict[str, Any]] = []
        items = {i.id: i for i in session.scalars(select(Item).where(Item.id.in_(chunk)))}
        estimates: dict[int, list[Any]] = defaultdict(list)
        query = (
            select(ItemEstimate, func.coalesce(ItemEstimate.observed_at, Pass.started_at, Pass.created_at))
            .join(Pass, Pass.id == ItemEstimate.pass_pk)
            .where(ItemEstimate.item_pk.in_(chunk))
        )
        for est, observed in session.execute(query):
            estimates[est.item_pk].append((est, observed))
        pass_pks = {e.pass_pk for group in estimates.values() for e, _ in group}
        models = load_models(session, pass_pks)
        fused: dict[int, _FusedItem] = {}
        for item_pk in chunk:
            group = estimates.get(item_pk)
            item = items.get(item_pk)
            if not group or item is None:
                continue
            derived.extend(_derived_probabilities(item, group, sites.get(item.site_pk) or _NO_SLOTS, models))
            fused[item_pk] = _fuse_item(group, models, settings)
        toward = _approach_centroids(session, items, fused)
        for item_pk, f in fused.items():
            item = items[item_pk]
            site = sites.get(item.site_pk) or _NO_SLOTS
            rows.append(
                _position_row(item, f, toward.get((f.newest.pass_pk, item_pk)), site, models, settings, now)
            )
        session.execute(delete(ItemPosition).where(ItemPosition.item_pk.in_(chunk)))
        for start in range(0, len(derived), _CHUNK):
            session.execute(update(ItemEstimate), derived[start : start + _CHUNK])
        if rows:
            session.execute(insert(ItemPosition), rows)
        positioned += len(rows)
    return positioned


@dataclass(frozen=True)
class _Site:
    slots: SiteSlots
    row_of_pk: dict[int, int]


_NO_SLOTS = _Site(SiteSlots.build([], [], np.zeros((0, 3)), np.zeros((0, 3))), {})


def _site_slots(session: Session) -> dict[int, _Site]:
    """Every site's slots as arrays, keyed by site pk."""
    return {pk: _Site(slots, slots.index_of_pk()) for pk, slots in load_slots(session).by_site().items()}


def _derived_probabilities(item: Item, group: list[Any], site: _Site, models: Models) -> list[dict[str, Any]]:
    """The core's per-pass slot probabilities for the item's estimates that have none yet."""
    assigned = site.row_of_pk.get(item.slot_pk) if item.slot_pk is not None else None
    out = []
    for est, _ in group:
        if est.slot_probabilities_source is not None:
            continue
        probabilities, p_no_slot = derive_pass_probabilities(
            site.slots,
            np.array([est.x_m, est.y_m, est.z_m]),
            np.array([est.sigma_x_m, est.sigma_y_m, est.sigma_z_m]),
            assigned,
            model_of(models, est),
            est.heard_height_m,
            _heard_position_of(est),
        )
        out.append(
            {
                "id": est.id,
                "slot_probabilities": probabilities,
                "p_no_slot": p_no_slot,
                "slot_probabilities_source": "core",
            }
        )
    return out


@dataclass(frozen=True)
class _FusedItem:
    """An item's estimates, one per pass, and their fusion (``fusion.fuse``)."""

    chosen: list[Any]
    fused: Fused
    t_s: np.ndarray
    window_s: float

    @property
    def newest(self) -> ItemEstimate:
        return self.chosen[self.fused.newest][0]


def _approach_centroids(
    session: Session, items: Mapping[int, Item], fused: Mapping[int, _FusedItem]
) -> dict[tuple[int, int], np.ndarray]:
    """Where each item with dimensions (the approach face is computed for those alone) was heard
    from on its newest fused pass: as its estimate stored it, else read from that pass's reads."""
    by_pass: dict[int, list[ItemEstimate]] = defaultdict(list)
    for item_pk, f in fused.items():
        if items[item_pk].dim_x_m is not None:
            by_pass[f.newest.pass_pk].append(f.newest)
    out: dict[tuple[int, int], np.ndarray] = {}
    for pass_pk, newest in by_pass.items():
        out.update(heard_centres(session, pass_pk, newest))
    return out


def _fuse_item(group: list[Any], models: Models, settings: Settings) -> _FusedItem:
    # One estimate per pass: the most certain one (plugins run on the same reads are not independent),
    # by the spread its pass's error model says its errors really had.
    chosen = list(
        best_per_key(
            group, key=lambda eo: eo[0].pass_pk, rank=lambda eo: -float(np.sum(_sigma_m(eo[0], models) ** 2))
        ).values()
    )
    chosen.sort(key=lambda eo: (eo[1], eo[0].pass_pk))
    pos = np.array([[e.x_m, e.y_m, e.z_m] for e, _ in chosen])
    sig = np.array([_sigma_m(e, models) for e, _ in chosen])
    t_s = np.array([o.timestamp() if o else 0.0 for _, o in chosen])
    window_s = settings.fusion_window_h * 3600.0
    fused = fuse(
        pos,
        sig,
        t_s,
        window_s=window_s,
        k=settings.fusion_consistency_k,
        correlation=settings.fusion_error_correlation,
    )
    return _FusedItem(chosen, fused, t_s, window_s)


def _position_row(
    item: Item,
    f: _FusedItem,
    seen_from: np.ndarray | None,
    site: _Site,
    models: Models,
    settings: Settings,
    now: datetime,
) -> dict[str, Any]:
    chosen, fused, t_s, window_s = f.chosen, f.fused, f.t_s, f.window_s
    newest, observed = chosen[fused.newest]
    oriented = next((chosen[i][0] for i in fused.used if chosen[i][0].qw is not None), None)
    # the orientation's own candidates, else (every fused estimate ambiguous) the newest candidates
    candidates = (
        oriented.orientation_candidates
        if oriented is not None
        else next(
            (chosen[i][0].orientation_candidates for i in fused.used if chosen[i][0].orientation_candidates),
            None,
        )
    )
    # an older pass inside the window left out means it disagreed: the item moved
    moved = any(i not in fused.used and t_s[fused.newest] - t_s[i] <= window_s for i in range(len(chosen)))

    position = fused.position_m
    slots = site.slots
    slot_index = slots.containing(position)
    assigned = site.row_of_pk.get(item.slot_pk) if item.slot_pk is not None else None
    decision = decide_slot(
        slots,
        assigned,
        [_evidence(chosen[i][0], models) for i in fused.used],
        epsilon=settings.misplaced_prior,
        misplaced_below=settings.misplaced_below_p,
        in_place_above=settings.in_place_above_p,
        error_correlation=settings.fusion_error_correlation,
        older_pass_disagreed=moved,
    )
    distance_m = None
    if assigned is not None:
        distance_m, _ = geometry.distance_to_box(position, slots.min_m[assigned], slots.max_m[assigned])
    approach = None
    if item.dim_x_m is not None and seen_from is not None:
        direction = seen_from - position
        direction[2] = 0.0  # an arm comes from the aisle side, not from above or below
        if np.linalg.norm(direction) > 1e-9:
            toward_m = direction / np.linalg.norm(direction)
            if oriented is not None:
                rotation = geometry.quaternion_matrix(
                    np.array([oriented.qx, oriented.qy, oriented.qz, oriented.qw])
                )
                approach = geometry.approach_normal(toward_m, rotation)
            elif candidates:
                # ambiguous: a face only where every candidate puts the same one toward the aisle
                approach = geometry.agreed_approach_normal(
                    toward_m,
                    [
                        geometry.quaternion_matrix(np.array(c["quaternion_xyzw"], dtype=float))
                        for c in candidates
                    ],
                )
            else:
                approach = geometry.approach_normal(toward_m, None)
    return {
        "item_pk": item.id,
        "x_m": float(position[0]),
        "y_m": float(position[1]),
        "z_m": float(position[2]),
        "sigma_x_m": float(fused.sigma_m[0]),
        "sigma_y_m": float(fused.sigma_m[1]),
        "sigma_z_m": float(fused.sigma_m[2]),
        "qx": oriented.qx if oriented else None,
        "qy": oriented.qy if oriented else None,
        "qz": oriented.qz if oriented else None,
        "qw": oriented.qw if oriented else None,
        "yaw_rad": oriented.yaw_rad if oriented else None,
        "up_axis": oriented.up_axis if oriented else None,
        "orientation_candidates": candidates or None,
        "approach_x": None if approach is None else float(approach[0]),
        "approach_y": None if approach is None else float(approach[1]),
        "approach_z": None if approach is None else float(approach[2]),
        "slot_pk": None if slot_index is None else int(slots.pk[slot_index]),
        "pass_pk": newest.pass_pk,
        "plugin": newest.plugin,
        "observed_at": observed,
        "passes_fused": len(fused.used),
        "distance_m": distance_m,
        "status": decision.status,
        "misplaced": decision.status == MISPLACED,
        "p_assigned": decision.p_assigned,
        "confidence": None if decision.p_assigned is None else 1.0 - decision.p_assigned,
        "most_probable_slot_pk": None
        if decision.most_probable is None
        else int(slots.pk[decision.most_probable]),
        "slot_probabilities": decision.posterior,
        "status_reason": decision.reason,
        "updated_at": now,
    }


def _heard_position_of(est: ItemEstimate) -> HeardPosition | None:
    """The stored estimate's heard position (``shelfscan.localize.heard_position``), or None."""
    if est.heard_x_m is None or est.heard_y_m is None:
        return None
    return HeardPosition(est.heard_x_m, est.heard_y_m, est.track_heading_rad)


def _sigma_m(est: ItemEstimate, models: Models) -> np.ndarray:
    """The estimate's sigma as its pass's error model says its errors spread (the mixture's
    standard deviation): what the fused position reports."""
    return model_of(models, est).total_sigma_m(np.array([est.sigma_x_m, est.sigma_y_m, est.sigma_z_m]))


def _evidence(est: ItemEstimate, models: Models) -> PassEvidence:
    """A stored estimate as slot evidence: the plugin's probabilities, or its Gaussian under its
    pass's error model."""
    plugin_given = est.slot_probabilities_source == "plugin"
    return PassEvidence(
        position_m=np.array([est.x_m, est.y_m, est.z_m]),
        sigma_m=np.array([est.sigma_x_m, est.sigma_y_m, est.sigma_z_m]),
        probabilities=est.slot_probabilities if plugin_given else None,
        p_no_slot=est.p_no_slot if plugin_given else None,
        error_model=model_of(models, est),
        heard_position=_heard_position_of(est),
        heard_height_m=est.heard_height_m,
    )
