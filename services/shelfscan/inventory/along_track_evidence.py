"""The position an item was heard from along the track as evidence of its bay, its map learnt on
the pass's own items.

``shelfscan.localize.heard_position`` gives, per item and pass, the power-weighted antenna
position ``c`` it was heard from and the track's direction ``u`` there (W2). Along ``u`` (ours;
empirical Bayes, as ``height_evidence`` learns the heard height's map)::

    u.c ~ u.x + a + s T_4,   x uniform over the slot box                                      (A1)

with ``T_4`` Student's t with 4 degrees of freedom. ``a`` (read timestamps that lag the antenna,
a beam that looks ahead) and ``s`` maximise the likelihood of the pass's items in their assigned
slots (those heard too far from them, ``heard_from`` H2, left out) over a fixed grid
(:data:`OFFSETS_M`, :data:`SCALES_M`: from a lag of half a metre either way, and from a few
centimetres to metres of scatter; not chosen from any data set). With the slot box's interval
``[l, h]`` along ``u``, the slot's likelihood is::

    L_u(slot) = [T_4((u.c - a - l) / s) - T_4((u.c - a - h) / s)] / (h - l)                    (A2)

and "elsewhere" takes the same over the interval that the fitted slots' extent spans along ``u``.
Being read power and track geometry, ``c`` does not share a phase-based localizer's failure (a
wrong lobe a metre or two along the track, taken with full confidence), so (A2) multiplies the
position's slot likelihood as independent evidence. It says nothing about the level or the
depth: a slot above or behind has the same interval along the track.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from shelfscan.inventory import slot_probability
from shelfscan.localize.even_rows import even_rows

#: fewer items with a heard position in assigned slots than this and no map is fitted (as ``error_model``)
MIN_ITEMS = 30
#: degrees of freedom of (A1)'s scatter
DOF = 4.0
#: the fit uses at most this many items, evenly spread over the pass (plenty for two numbers)
MAX_FIT_ITEMS = 600
OFFSETS_M = np.round(np.arange(-0.5, 0.5001, 0.05), 10)
SCALES_M = 0.03 * 1.25 ** np.arange(20)


@dataclass(frozen=True)
class AlongTrackMap:
    """``a`` and ``s`` of (A1), and the horizontal extent of the slots it was fitted on."""

    offset_m: float
    scale_m: float
    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def direction(track_heading_rad: np.ndarray) -> np.ndarray:
    """``u`` (n, 2) from the headings (n,)."""
    theta = np.asarray(track_heading_rad, dtype=float)
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def interval_along(
    u: np.ndarray, box_min_m: np.ndarray, box_max_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The interval ``[l, h]`` that each box's horizontal extent spans along ``u``.

    ``u`` (2,) or (n, 2) against boxes (m, 3) or (n, 3); broadcast as numpy does.
    """
    u = np.asarray(u, dtype=float)
    lo = np.asarray(box_min_m, dtype=float)[..., :2] * u
    hi = np.asarray(box_max_m, dtype=float)[..., :2] * u
    return np.minimum(lo, hi).sum(axis=-1), np.maximum(lo, hi).sum(axis=-1)


def _log_l(
    heard_u_m: np.ndarray, offset_m: float, scale_m: float, lo_m: np.ndarray, hi_m: np.ndarray
) -> np.ndarray:
    """``log L_u`` of (A2), elementwise."""
    x = np.asarray(heard_u_m, dtype=float) - offset_m
    mass = slot_probability.log_interval_mass((x - hi_m) / scale_m, (x - lo_m) / scale_m, DOF)
    return mass - np.log(np.maximum(hi_m - lo_m, 1e-12))


def fit_along_track_map(
    heard_xy_m: np.ndarray, track_heading_rad: np.ndarray, box_min_m: np.ndarray, box_max_m: np.ndarray
) -> AlongTrackMap | None:
    """(A1) from the pass's items in assigned slots: where they were heard from, the track's
    heading there, and their slot boxes (n, 3). Rows without a heading (NaN) are left out; None
    where fewer than :data:`MIN_ITEMS` remain."""
    c = np.asarray(heard_xy_m, dtype=float).reshape(-1, 2)
    theta = np.asarray(track_heading_rad, dtype=float).ravel()
    lo_box = np.asarray(box_min_m, dtype=float).reshape(-1, 3)
    hi_box = np.asarray(box_max_m, dtype=float).reshape(-1, 3)
    ok = np.isfinite(theta) & np.all(np.isfinite(c), axis=1)
    if ok.sum() < MIN_ITEMS:
        return None
    rows = np.flatnonzero(ok)
    rows = rows[even_rows(rows.size, MAX_FIT_ITEMS)]
    u = direction(theta[rows])
    lo, hi = interval_along(u, lo_box[rows], hi_box[rows])
    heard_u = (c[rows] * u).sum(axis=1)
    total = np.array([[_log_l(heard_u, a, s, lo, hi).sum() for s in SCALES_M] for a in OFFSETS_M])
    ai, si = np.unravel_index(int(np.argmax(total)), total.shape)
    return AlongTrackMap(
        float(OFFSETS_M[ai]),
        float(SCALES_M[si]),
        float(lo_box[ok, 0].min()),
        float(hi_box[ok, 0].max()),
        float(lo_box[ok, 1].min()),
        float(hi_box[ok, 1].max()),
    )


def log_likelihood(
    along_map: AlongTrackMap,
    heard_xy_m: np.ndarray,
    track_heading_rad: float,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
) -> tuple[np.ndarray, float]:
    """``log L_u`` of (A2) per slot ``(m,)``, and for "elsewhere" (the fitted slots' extent)."""
    u = direction(np.array(track_heading_rad))
    heard_u = float(np.asarray(heard_xy_m, dtype=float)[:2] @ u)
    lo, hi = interval_along(u, box_min_m, box_max_m)
    extent_lo, extent_hi = interval_along(
        u,
        np.array([along_map.x_min_m, along_map.y_min_m, 0.0]),
        np.array([along_map.x_max_m, along_map.y_max_m, 0.0]),
    )
    slots = _log_l(heard_u, along_map.offset_m, along_map.scale_m, lo, hi)
    elsewhere = _log_l(heard_u, along_map.offset_m, along_map.scale_m, extent_lo, extent_hi)
    return slots, float(elsewhere)
