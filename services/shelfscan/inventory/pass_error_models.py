"""Fitting each plugin's error model on a stored pass and keeping it with the pass's estimates.

Called in the transaction that wrote the pass's estimates, before the positions are refreshed, so
that every slot decision taken from the pass uses the model (``error_model`` has the maths).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from shelfscan.estimates.models import ItemEstimate
from shelfscan.inventory.error_model import IDENTITY, ErrorModel, fit_error_model
from shelfscan.inventory.slot_table import load_slots
from shelfscan.sites.models import Item


def fit_pass_error_models(session: Session, pass_pk: int) -> dict[str, ErrorModel]:
    """Per plugin that ran on the pass: its error model, fitted on the item estimates whose slot
    probabilities the core derives (a plugin's own probabilities are its word), stored on every
    such estimate of the pass. Returns the models by plugin."""
    rows = session.execute(
        select(
            ItemEstimate.id,
            ItemEstimate.plugin,
            ItemEstimate.x_m,
            ItemEstimate.y_m,
            ItemEstimate.z_m,
            ItemEstimate.sigma_x_m,
            ItemEstimate.sigma_y_m,
            ItemEstimate.sigma_z_m,
            Item.slot_pk,
            Item.site_pk,
        )
        .join(Item, Item.id == ItemEstimate.item_pk)
        .where(
            ItemEstimate.pass_pk == pass_pk,
            ItemEstimate.slot_probabilities_source.is_distinct_from("plugin"),
        )
    ).all()
    if not rows:
        return {}
    sites = load_slots(session).by_site()
    by_plugin: dict[str, list] = defaultdict(list)
    for row in rows:
        by_plugin[row.plugin].append(row)
    models: dict[str, ErrorModel] = {}
    updates = []
    for plugin, group in sorted(by_plugin.items()):
        models[plugin] = _fit(group, sites)
        m = models[plugin]
        fitted = m.n_items > 0
        updates.extend(
            {
                "id": r.id,
                "sigma_scale": m.sigma_scale if fitted else None,
                "p_outlier": m.p_outlier if fitted else None,
                **{
                    f"outlier_sigma_{axis}_m": m.outlier_sigma_m[i] if fitted else None
                    for i, axis in enumerate("xyz")
                },
                "outlier_dof": m.outlier_dof if fitted else None,
            }
            for r in group
        )
    for start in range(0, len(updates), 5000):
        session.execute(update(ItemEstimate), updates[start : start + 5000])
    return models


def _fit(group: list, sites: dict) -> ErrorModel:
    """One plugin's model from its estimates of items that have an assigned slot, each scored
    against its own slot's box."""
    mu, sigma, lo, hi = [], [], [], []
    rows_of = {pk: site.index_of_pk() for pk, site in sites.items()}
    for r in group:
        site = sites.get(r.site_pk)
        k = rows_of[r.site_pk].get(r.slot_pk) if site is not None and r.slot_pk is not None else None
        if k is None:
            continue
        mu.append((r.x_m, r.y_m, r.z_m))
        sigma.append((r.sigma_x_m, r.sigma_y_m, r.sigma_z_m))
        lo.append(site.min_m[k])
        hi.append(site.max_m[k])
    if not mu:
        return IDENTITY
    return fit_error_model(
        np.array(mu, float), np.array(sigma, float), np.array(lo, float), np.array(hi, float)
    )


def stored_model(estimate: ItemEstimate) -> ErrorModel:
    """The error model kept on a stored estimate; the identity where none was fitted."""
    if estimate.sigma_scale is None:
        return IDENTITY
    spread = (estimate.outlier_sigma_x_m, estimate.outlier_sigma_y_m, estimate.outlier_sigma_z_m)
    return ErrorModel(
        sigma_scale=float(estimate.sigma_scale),
        p_outlier=float(estimate.p_outlier or 0.0),
        outlier_sigma_m=tuple(float(v or 0.0) for v in spread),  # type: ignore[arg-type]
        outlier_dof=None if estimate.outlier_dof is None else float(estimate.outlier_dof),
    )
