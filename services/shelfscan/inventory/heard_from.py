"""Where each item was heard from in a pass, and which items cannot stand in their assigned slot.

A tag is read only while an antenna passes near it, so the antenna positions that read an item's
tags surround where the item really stands, whichever lobe the localizer took. Their mean
weighted by the read power, ``c_i`` (``shelfscan.localize.heard_position``, W2; stored with each
item estimate, :func:`heard_centres`), is therefore evidence of the item's place that does not
come from its estimate ``mu_i``. Over one pass and plugin, every estimate lies within

    R = max_i |mu_i - c_i|_h                                                               (H1)

of its item's read centroid (``|.|_h`` the horizontal distance: map ``z`` is up and the antennas'
heights say little of a shelf's place along the aisle). An item whose assigned slot box ``B_i``
lies farther than that from its centroid,

    d_h(c_i, B_i) > R                                                                       (H2)

was heard from a stretch of track where no estimate of the pass, lost or not, placed anything
as far from it as its slot: it stands elsewhere (ours). Such items are left out of the pass's
error model fit (``pass_error_models``): taken as in their slots they teach the fit a lost
spread of metres along the aisle, and the fitted model then forgives every move. ``R`` is the
pass's own largest distance, so one wild estimate makes the test more lenient, never stricter,
and an item moved within the read window of its slot (a level up, the next place along) is never
left out.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from shelfscan.epcs.models import Epc
from shelfscan.passes.reads import iter_reads
from shelfscan.sites.models import Tag

#: items per query: SQLite allows 32766 bound parameters, PostgreSQL's driver 65535
_CHUNK_ITEMS = 5000


def heard_centres(session: Session, pass_pk: int, rows: Iterable[Any]) -> dict[tuple[int, int], np.ndarray]:
    """``c_i`` per (pass, item) for estimate rows of one pass (with ``item_pk``, ``heard_x_m`` and
    ``heard_y_m``): as stored, else (estimates stored before heard positions were) read from the
    pass's reads by :func:`read_centroids`. Heights are NaN where stored: only ``x, y`` are used."""
    out: dict[tuple[int, int], np.ndarray] = {}
    missing = set()
    for r in rows:
        if r.heard_x_m is None or r.heard_y_m is None:
            missing.add(r.item_pk)
        else:
            out[(pass_pk, r.item_pk)] = np.array([r.heard_x_m, r.heard_y_m, np.nan])
    if missing:
        out.update(read_centroids(session, {pass_pk}, sorted(missing)))
    return out


def read_centroids(
    session: Session, pass_pks: set[int], item_pks: Sequence[int]
) -> dict[tuple[int, int], np.ndarray]:
    """Antenna position of the reads of each item's tags weighted by their power (W2), per (pass,
    item), read back from the stored reads: where it was heard from."""
    out: dict[tuple[int, int], np.ndarray] = {}
    if not pass_pks:
        return out
    for start in range(0, len(item_pks), _CHUNK_ITEMS):
        out.update(_centroids(session, pass_pks, item_pks[start : start + _CHUNK_ITEMS]))
    return out


def _centroids(
    session: Session, pass_pks: set[int], item_pks: Sequence[int]
) -> dict[tuple[int, int], np.ndarray]:
    item_of_epc = dict(
        session.execute(
            select(Epc.id, Tag.item_pk).join(Tag, Tag.epc == Epc.epc).where(Tag.item_pk.in_(item_pks))
        ).all()
    )
    if not item_of_epc:
        return {}
    connection = session.connection()
    out: dict[tuple[int, int], np.ndarray] = {}
    for pass_pk in sorted(pass_pks):
        sums: dict[int, np.ndarray] = defaultdict(lambda: np.zeros(4))
        for raw, _ in iter_reads(connection, pass_pk, list(item_of_epc)):
            items, inverse = np.unique(
                [item_of_epc[int(e)] for e in raw["epc_pk"].tolist()], return_inverse=True
            )
            power = 10.0 ** (np.asarray(raw["rssi_dbm"], dtype=float) / 10.0)  # (W2)'s weights
            xyz = power[:, None] * np.column_stack(
                [raw["antenna_x_m"], raw["antenna_y_m"], raw["antenna_z_m"], np.ones(len(inverse))]
            )
            part = np.zeros((len(items), 4))
            np.add.at(part, inverse, xyz)
            for item_pk, row in zip(items.tolist(), part, strict=True):
                sums[item_pk] += row
        out.update({(pass_pk, i): s[:3] / s[3] for i, s in sums.items()})
    return out


def heard_elsewhere(
    centroid_m: np.ndarray, estimate_m: np.ndarray, box_min_m: np.ndarray, box_max_m: np.ndarray
) -> np.ndarray:
    """(H2) per item: its assigned box is farther from where it was heard than (H1) allows.

    All arrays ``(n, 3)`` (map ``x, y, z``; only ``x, y`` are used), one row per item of one pass
    and plugin; a row with a NaN centroid (no reads of its tags) is never left out.
    """
    c = np.asarray(centroid_m, dtype=float).reshape(-1, 3)[:, :2]
    mu = np.asarray(estimate_m, dtype=float).reshape(-1, 3)[:, :2]
    lo = np.asarray(box_min_m, dtype=float).reshape(-1, 3)[:, :2]
    hi = np.asarray(box_max_m, dtype=float).reshape(-1, 3)[:, :2]
    known = np.all(np.isfinite(c), axis=1)
    if not known.any():
        return np.zeros(c.shape[0], dtype=bool)
    reach_m = float(np.max(np.linalg.norm(mu[known] - c[known], axis=1)))  # (H1)
    outside = np.maximum(np.maximum(lo - c, c - hi), 0.0)
    with np.errstate(invalid="ignore"):
        return known & (np.linalg.norm(outside, axis=1) > reach_m)  # (H2)
