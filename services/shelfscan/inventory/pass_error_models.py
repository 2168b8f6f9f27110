"""Fitting each plugin's error models on a stored pass, keeping them, and reading them back.

Fitted in the transaction that wrote the pass's estimates, before the positions are refreshed, so
that every slot decision taken from the pass uses them (``error_model`` has the maths). Items and
tags get a model each: an item placed from two tags is off by less than either tag.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import fields, replace
from typing import Any, Literal

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from shelfscan.estimates.models import ItemEstimate, PassErrorModel, TagEstimate
from shelfscan.inventory.along_track_evidence import AlongTrackMap, fit_along_track_map
from shelfscan.inventory.error_model import IDENTITY, ErrorModel, fit_error_model
from shelfscan.inventory.heard_from import heard_centres, heard_elsewhere
from shelfscan.inventory.height_evidence import HeightMap, fit_height_map
from shelfscan.inventory.slot_table import load_slots
from shelfscan.sites.models import Item, Tag

Subject = Literal["item", "tag"]
#: (pass pk, plugin) -> the model its estimates are read with
Models = dict[tuple[int, str], ErrorModel]


def fit_pass_error_models(session: Session, pass_pk: int) -> dict[str, dict[str, ErrorModel]]:
    """Per subject ("item", "tag") and plugin that ran on the pass: its error model, fitted on its
    estimates of items with an assigned slot (for items: those whose slot probabilities the core
    derives, since a plugin's own probabilities are its word; for tags: the tags of such items,
    each within its item's slot), stored, replacing the pass's earlier models. Items heard too far
    from their slot to stand in it (``heard_from`` H2) are left out, and their tags with them.
    Where too few items had an assigned slot the model is the identity and nothing is stored."""
    item_rows = session.execute(
        select(
            ItemEstimate.plugin,
            *_position_columns(ItemEstimate),
            ItemEstimate.heard_height_m,
            ItemEstimate.heard_x_m,
            ItemEstimate.heard_y_m,
            ItemEstimate.track_heading_rad,
            Item.slot_pk,
            Item.site_pk,
            Item.id.label("item_pk"),
        )
        .join(Item, Item.id == ItemEstimate.item_pk)
        .where(
            ItemEstimate.pass_pk == pass_pk,
            ItemEstimate.slot_probabilities_source.is_distinct_from("plugin"),
        )
        # the fits take an even subsample of the rows in this order: the order in which shards
        # happened to store them must not change the model
        .order_by(Item.item_id, ItemEstimate.plugin)
    ).all()
    tag_rows = session.execute(
        select(
            TagEstimate.plugin,
            *_position_columns(TagEstimate),
            Item.slot_pk,
            Item.site_pk,
            Item.id.label("item_pk"),
        )
        .join(Tag, Tag.epc == TagEstimate.epc)
        .join(Item, Item.id == Tag.item_pk)
        .where(TagEstimate.pass_pk == pass_pk)
        .order_by(Item.item_id, TagEstimate.epc, TagEstimate.plugin)
    ).all()
    session.execute(delete(PassErrorModel).where(PassErrorModel.pass_pk == pass_pk))
    if not item_rows and not tag_rows:
        return {}
    sites = load_slots(session).by_site()
    rows_of = {pk: site.index_of_pk() for pk, site in sites.items()}
    centroids = heard_centres(session, pass_pk, item_rows)
    elsewhere = {
        plugin: _heard_elsewhere(group, centroids, pass_pk, sites, rows_of)
        for plugin, group in _by_plugin(item_rows).items()
    }
    out: dict[str, dict[str, ErrorModel]] = {}
    for subject, rows in (("item", item_rows), ("tag", tag_rows)):
        models = {}
        for plugin, group in sorted(_by_plugin(rows).items()):
            gone = elsewhere.get(plugin, set())
            model = _fit([r for r in group if r.item_pk not in gone], sites, rows_of)
            models[plugin] = replace(model, n_heard_elsewhere=len(gone)) if model.n_items > 0 else model
        out[subject] = models
        session.add_all(_row(pass_pk, plugin, subject, m) for plugin, m in models.items() if m.n_items > 0)
    session.flush()
    return out


def _by_plugin(rows: Iterable[Any]) -> dict[str, list]:
    by_plugin: dict[str, list] = defaultdict(list)
    for row in rows:
        by_plugin[row.plugin].append(row)
    return by_plugin


def _heard_elsewhere(
    group: list, centroids: dict[tuple[int, int], np.ndarray], pass_pk: int, sites: dict, rows_of: dict
) -> set[int]:
    """The items of one plugin's estimates on the pass that were heard too far from their assigned
    slot to stand in it (``heard_from`` H1, H2); ``rows_of`` maps site pk -> slot pk -> row."""
    rows, boxes = [], []
    for r in group:
        k = _slot_row(r, sites, rows_of)
        if k is not None:
            rows.append(r)
            boxes.append((sites[r.site_pk].min_m[k], sites[r.site_pk].max_m[k]))
    if not rows:
        return set()
    nan = np.full(3, np.nan)
    far = heard_elsewhere(
        np.array([centroids.get((pass_pk, r.item_pk), nan) for r in rows]),
        np.array([(r.x_m, r.y_m, r.z_m) for r in rows], dtype=float),
        np.array([b[0] for b in boxes]),
        np.array([b[1] for b in boxes]),
    )
    return {r.item_pk for r, out in zip(rows, far, strict=True) if out}


def _slot_row(r: Any, sites: dict, rows_of: dict) -> int | None:
    """The row of the estimate's item's assigned slot in its site's slot arrays, or None."""
    if r.slot_pk is None or sites.get(r.site_pk) is None:
        return None
    return rows_of[r.site_pk].get(r.slot_pk)


def _position_columns(table: Any) -> tuple:
    return (table.x_m, table.y_m, table.z_m, table.sigma_x_m, table.sigma_y_m, table.sigma_z_m)


def _row(pass_pk: int, plugin: str, subject: str, m: ErrorModel) -> PassErrorModel:
    return PassErrorModel(
        pass_pk=pass_pk,
        plugin=plugin,
        subject=subject,
        sigma_scale=m.sigma_scale,
        p_outlier=m.p_outlier,
        outlier_sigma_x_m=m.outlier_sigma_m[0],
        outlier_sigma_y_m=m.outlier_sigma_m[1],
        outlier_sigma_z_m=m.outlier_sigma_m[2],
        outlier_dof=m.outlier_dof,
        items_used=m.n_items,
        items_heard_elsewhere=m.n_heard_elsewhere,
        **_map_columns("height", HeightMap, m.height),
        **_map_columns("along", AlongTrackMap, m.along),
    )


def _map_columns(prefix: str, kind: type, value: Any) -> dict[str, float | None]:
    """A map's columns: its fields under ``prefix_``, all None without a map."""
    return {f"{prefix}_{f.name}": None if value is None else getattr(value, f.name) for f in fields(kind)}


def _stored_map(row: PassErrorModel, prefix: str, kind: type) -> Any:
    """The map stored in the row's ``prefix_`` columns (:func:`_map_columns`), None where any is null."""
    values = {f.name: getattr(row, f"{prefix}_{f.name}") for f in fields(kind)}
    if any(v is None for v in values.values()):
        return None
    return kind(**{name: float(v) for name, v in values.items()})


def _fit(group: list, sites: dict, rows_of: dict) -> ErrorModel:
    """One plugin's model from its estimates that belong to an item with an assigned slot, each
    scored against that slot's box; for items, with the heard heights' map (``height_evidence``)
    and the heard positions' map along the track (``along_track_evidence``)."""
    mu, sigma, lo, hi, heard, heard_xy, heading = [], [], [], [], [], [], []
    for r in group:
        k = _slot_row(r, sites, rows_of)
        if k is None:
            continue
        site = sites[r.site_pk]
        mu.append((r.x_m, r.y_m, r.z_m))
        sigma.append((r.sigma_x_m, r.sigma_y_m, r.sigma_z_m))
        lo.append(site.min_m[k])
        hi.append(site.max_m[k])
        h = getattr(r, "heard_height_m", None)  # tags have none: their models get no height map
        heard.append(np.nan if h is None else float(h))
        x, y, theta = (getattr(r, name, None) for name in ("heard_x_m", "heard_y_m", "track_heading_rad"))
        heard_xy.append((np.nan, np.nan) if x is None or y is None else (float(x), float(y)))
        heading.append(np.nan if theta is None else float(theta))
    if not mu:
        return IDENTITY
    lo_m, hi_m = np.array(lo, float), np.array(hi, float)
    model = fit_error_model(np.array(mu, float), np.array(sigma, float), lo_m, hi_m)
    if model.n_items == 0:
        return model
    return replace(
        model,
        height=fit_height_map(np.array(heard), lo_m[:, 2], hi_m[:, 2]),
        along=fit_along_track_map(np.array(heard_xy), np.array(heading), lo_m, hi_m),
    )


def load_models(session: Session, pass_pks: Iterable[int], subject: Subject = "item") -> Models:
    """The stored models of these passes for one subject, by (pass pk, plugin); a missing key
    reads as the identity."""
    pks = sorted(set(pass_pks))
    if not pks:
        return {}
    rows = session.scalars(
        select(PassErrorModel).where(PassErrorModel.pass_pk.in_(pks), PassErrorModel.subject == subject)
    )
    return {(r.pass_pk, r.plugin): as_model(r) for r in rows}


def as_model(row: PassErrorModel) -> ErrorModel:
    return ErrorModel(
        sigma_scale=float(row.sigma_scale),
        p_outlier=float(row.p_outlier),
        outlier_sigma_m=(
            float(row.outlier_sigma_x_m),
            float(row.outlier_sigma_y_m),
            float(row.outlier_sigma_z_m),
        ),
        outlier_dof=None if row.outlier_dof is None else float(row.outlier_dof),
        n_items=int(row.items_used),
        n_heard_elsewhere=int(row.items_heard_elsewhere or 0),
        height=_stored_map(row, "height", HeightMap),
        along=_stored_map(row, "along", AlongTrackMap),
    )


def model_of(models: Models, estimate: Any) -> ErrorModel:
    """The model a stored item or tag estimate is read with."""
    return models.get((estimate.pass_pk, estimate.plugin), IDENTITY)
