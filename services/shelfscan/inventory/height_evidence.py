"""The heard height as evidence of an item's level, its map learnt on the pass's own items.

``shelfscan.localize.heard_height`` gives, per item and pass, the height ``h`` it was heard best
from (W1). How ``h`` follows the item's height depends on the rig and the racks, so the map is
fitted on the pass itself, from the items in their assigned slots (ours; empirical Bayes, as
``error_model`` fits how far the positions' sigmas hold)::

    h ~ a + b z + s T_4,   z uniform over the slot box's height [z_lo, z_hi]               (V1)

with ``T_4`` Student's t with 4 degrees of freedom (the few misplaced items and the tags heard
through a reflection only widen it). ``a`` and ``b`` come from a Huber-weighted least-squares
fit of ``h`` on the slot's mid-height, ``s`` from the residuals' median absolute deviation (it
takes in the spread of the items' heights about their level's middle too, which (V2) counts
again: the evidence errs on the cautious side).
The slot's likelihood, its height interval mapped by (V1), is::

    L_h(slot) = [T_4((a + b z_hi - h) / s) - T_4((a + b z_lo - h) / s)] / (b (z_hi - z_lo))    (V2)

and "elsewhere" takes the same over the height range of the slots the fit saw. Being read
power, ``h`` does not share the phase-based localizers' failure (a wrong lobe about the track, a
level above or below), so (V2) multiplies the position's slot likelihood as independent
evidence. Where ``b`` is below :data:`MIN_SLOPE` (one antenna height, or heights the rig cannot
tell apart) or fewer than :data:`MIN_ITEMS` items were in assigned slots, there is no map and
the decision is the position's alone.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from shelfscan.inventory import slot_probability

#: fewer items in assigned slots than this and the map is not fitted (as ``error_model``)
MIN_ITEMS = 30
#: heard height per metre of item height below which the map says too little to use
MIN_SLOPE = 0.1
#: the residuals' scale is floored here: heard heights do not pin a level to the centimetre
MIN_SCALE_M = 0.02
#: degrees of freedom of (V1)'s residual
DOF = 4.0
#: Huber's constant, in residual scales; and the reweighting rounds of the fit
HUBER_K = 2.0
ROUNDS = 5


@dataclass(frozen=True)
class HeightMap:
    """``a``, ``b``, ``s`` of (V1) and the height range of the slots it was fitted on."""

    offset_m: float
    slope: float
    scale_m: float
    z_min_m: float
    z_max_m: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def fit_height_map(heard_m: np.ndarray, box_min_z_m: np.ndarray, box_max_z_m: np.ndarray) -> HeightMap | None:
    """(V1) from the pass's items in assigned slots: their heard heights and slot boxes' heights.

    Items without a heard height (NaN) are left out. None where there are too few items or the
    slope is below :data:`MIN_SLOPE`.
    """
    h = np.asarray(heard_m, dtype=float).ravel()
    lo = np.asarray(box_min_z_m, dtype=float).ravel()
    hi = np.asarray(box_max_z_m, dtype=float).ravel()
    ok = np.isfinite(h) & np.isfinite(lo) & np.isfinite(hi)
    if ok.sum() < MIN_ITEMS:
        return None
    h, lo, hi = h[ok], lo[ok], hi[ok]
    mid = 0.5 * (lo + hi)
    if np.ptp(mid) <= 0:
        return None  # every item on one level: the slope is not defined
    design = np.column_stack([np.ones_like(mid), mid])
    weight = np.ones_like(h)
    coef = np.zeros(2)
    scale = MIN_SCALE_M
    for _ in range(ROUNDS):
        coef = np.linalg.lstsq(design * weight[:, None], h * weight, rcond=None)[0]
        residual = h - design @ coef
        scale = max(1.4826 * float(np.median(np.abs(residual))), MIN_SCALE_M)
        weight = np.sqrt(1.0 / np.maximum(1.0, np.abs(residual) / (HUBER_K * scale)))
    offset, slope = float(coef[0]), float(coef[1])
    if slope < MIN_SLOPE:
        return None
    return HeightMap(offset, slope, scale, float(lo.min()), float(hi.max()))


def log_likelihood(
    height_map: HeightMap, heard_m: float, box_min_z_m: np.ndarray, box_max_z_m: np.ndarray
) -> tuple[np.ndarray, float]:
    """``log L_h`` of (V2) per slot ``(m,)``, and for "elsewhere" (the fitted height range)."""
    lo = np.asarray(box_min_z_m, dtype=float)
    hi = np.asarray(box_max_z_m, dtype=float)
    lo_all = np.append(lo, height_map.z_min_m)
    hi_all = np.append(hi, height_map.z_max_m)
    a, b, s = height_map.offset_m, height_map.slope, height_map.scale_m
    log_mass = slot_probability.log_interval_mass(
        (a + b * lo_all - heard_m) / s, (a + b * hi_all - heard_m) / s, DOF
    )
    out = log_mass - np.log(np.maximum(b * (hi_all - lo_all), 1e-12))
    return out[:-1], float(out[-1])
