"""The ``shelfml`` localizer: calibrated coherent maximum likelihood with image paths and slot hypotheses."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import BaseModel
from scipy.special import logsumexp
from shelfscan.localize.api import (
    ItemEstimate,
    LocalizationResult,
    NotLocated,
    PassData,
    Progress,
    TagEstimate,
)
from shelfscan.localize.image_paths import surface_arrays
from shelfscan.localize.items import item_from_tags

from . import __version__
from .locate import NONE_KEY, Located, locate_tag, peak_coherence, track_sigma
from .params import ShelfmlParams
from .reads import carrier_key, pi_jump_fraction, tag_reads

#: a tag whose reads span fewer carriers than this is left to the single-channel methods in ``auto``
MIN_CARRIERS_FOR_AUTO = 4
#: tags (with the most reads) that decide the pi ambiguity when no within-dwell jumps show it
PI_TEST_TAGS = 6


class ShelfmlLocalizer:
    """Per pass: the pi-ambiguity decision and the calibration; per tag: the slot hypotheses, the coherent
    grid, MAP fits with image paths, Laplace evidences; per item: slot probabilities from its tags'
    evidences (its tags stand in one slot).
    """

    name: ClassVar[str] = "shelfml"
    version: ClassVar[str] = __version__
    Params: ClassVar[type[ShelfmlParams]] = ShelfmlParams
    conformance_scene: ClassVar[str] = "stacked"
    #: whether the pass shows pi flips is decided on all its tags together (``_multiplier``), so
    #: a shard of the pass could decide otherwise: the core localizes it as one job
    whole_pass: ClassVar[bool] = True
    # No ``auto_order`` yet, so ``auto`` does not run it: on ``aisle`` it takes about 30 reads/s of
    # CPU and its slot probabilities are still overconfident (README, "Weaknesses"). It runs by name.

    def accepts(self, data: PassData) -> frozenset[str]:
        """Tags whose reads hop over several carriers, or that the pass calibration covers."""
        carriers: dict[str, set[int]] = {}
        calibrated: set[str] = set()
        cal = data.calibration if data.calibration is not None and data.calibration.source != "none" else None
        for g in data.groups:
            if g.n == 0:
                continue
            carriers.setdefault(g.epc, set()).update(np.unique(carrier_key(g.frequency_hz)).tolist())
            if cal is not None and np.isfinite(cal.offsets_for(g)[0]).any():
                calibrated.add(g.epc)
        epcs = set(data.epcs())
        return frozenset(
            e for e in epcs if len(carriers.get(e, ())) >= MIN_CARRIERS_FOR_AUTO or e in calibrated
        )

    def localize(
        self, data: PassData, params: BaseModel | None = None, progress: Progress | None = None
    ) -> LocalizationResult:
        # the core validated the parameters; called directly without them, the defaults
        params = params if isinstance(params, ShelfmlParams) else ShelfmlParams()
        result = LocalizationResult()
        groups = [g for g in data.groups if g.n > 0]
        antennas = sorted({(g.reader_id or "", g.antenna_port) for g in groups})
        antenna_index = {k: i for i, k in enumerate(antennas)}
        calibration = data.calibration if params.use_calibration else None
        surfaces = surface_arrays(data.surfaces)
        by_epc: dict[str, list] = {}
        for g in groups:
            by_epc.setdefault(g.epc, []).append(g)
        if params.pi_ambiguity == "auto":
            multiplier = self._multiplier(by_epc, antenna_index, calibration, params)
        else:
            multiplier = 2 if params.pi_ambiguity == "on" else 1
        epcs = data.epcs()
        located: dict[str, Located] = {}
        track_t, track_xyz = _track(groups)
        for done, epc in enumerate(epcs, start=1):
            reads = tag_reads(
                epc, by_epc.get(epc, []), antenna_index, calibration, multiplier, params.rssi_knee_dbm
            )
            item_id = data.tag_items.get(epc)
            item = data.items.get(item_id) if item_id is not None else None
            sigma_track = (
                track_sigma(reads.t_s, track_t, track_xyz, params.odometry_sigma_per_m) if reads.n else 0.0
            )
            outcome = locate_tag(reads, data.slots, item, surfaces, params, sigma_track)
            if isinstance(outcome, NotLocated):
                result.not_located.append(outcome)
            else:
                located[epc] = outcome
                result.tags.append(_tag_estimate(outcome))
            if progress is not None:
                progress(done, len(epcs))
        estimates = {t.epc: t for t in result.tags}
        for item_id in sorted(data.items):
            item = data.items[item_id]
            placed = item_from_tags(item, estimates)
            if isinstance(placed, NotLocated):
                result.not_located.append(placed)
                continue
            probs = _slot_probabilities([located[t.epc] for t in item.tags if t.epc in located])
            sigma = np.asarray(placed.sigma_m, float)
            result.items.append(
                ItemEstimate(
                    item_id=item_id,
                    position_m=placed.position_m,
                    sigma_m=sigma,
                    quality=placed.quality,
                    slot_probabilities=probs,
                    covariance_m2=np.diag(sigma**2),
                )
            )
        return result

    @staticmethod
    def _multiplier(by_epc: dict, antenna_index: dict, calibration, params: ShelfmlParams) -> int:
        """2 (doubled phases) where the pass shows pi flips: near-pi jumps within a dwell, or else the
        best-read tags (reference tags included) are more coherent doubled than single (``peak_coherence``)."""
        groups = [g for gs in by_epc.values() for g in gs]
        if pi_jump_fraction(groups) > params.flip_fraction:
            return 2
        busiest = sorted(by_epc, key=lambda e: (-sum(g.n for g in by_epc[e]), e))[:PI_TEST_TAGS]
        single = double = 0.0
        for epc in busiest:
            for m in (1, 2):
                reads = tag_reads(epc, by_epc[epc], antenna_index, calibration, m, params.rssi_knee_dbm)
                c = peak_coherence(reads, params)
                single, double = (single + c, double) if m == 1 else (single, double + c)
        return 2 if double > single else 1


def _track(groups: list) -> tuple[np.ndarray, np.ndarray]:
    """The pass's antenna track of its lowest (reader, port) in time order, for the distance driven."""
    if not groups:
        return np.zeros(0), np.zeros((0, 3))
    first = min((g.reader_id or "", g.antenna_port) for g in groups)
    mine = [g for g in groups if (g.reader_id or "", g.antenna_port) == first]
    t = np.concatenate([g.t_s for g in mine])
    xyz = np.vstack([g.antenna_xyz_m for g in mine])
    order = np.argsort(t, kind="stable")
    return t[order], xyz[order]


def _tag_estimate(loc: Located) -> TagEstimate:
    cov = 0.5 * (loc.cov_m2 + loc.cov_m2.T)
    sigma = np.maximum(np.sqrt(np.clip(np.diag(cov), 0.0, None)), 1e-4)
    worst = float(sigma.max())
    quality = "good" if worst < 0.05 else "fair" if worst < 0.2 else "poor"
    return TagEstimate(
        epc=loc.epc,
        position_m=np.asarray(loc.position_m, float),
        sigma_m=sigma,
        quality=quality,
        reads_used=loc.reads_used,
        covariance_m2=cov,
    )


def _slot_probabilities(tags: list[Located]) -> dict[str, float] | None:
    """P(slot | reads) for the item under a uniform prior over its candidate slots and "none" (one prior share).

    Its tags stand in one slot, so the item's evidence for a slot is the product of its tags'
    (independent reads); a slot one tag had no hypothesis for (outside its read window, or pruned)
    takes that tag's lowest evidence, a bound from above.
    """
    if not tags:
        return None
    keys = sorted(set().union(*(t.log_evidence for t in tags)) | {NONE_KEY})
    if keys == [NONE_KEY]:
        return None
    total = np.zeros(len(keys))
    for t in tags:
        floor = min(t.log_evidence.values())
        total += np.array([t.log_evidence.get(k, floor) for k in keys])
    post = np.exp(total - logsumexp(total))
    return {k: float(p) for k, p in zip(keys, post, strict=True) if k != NONE_KEY}
