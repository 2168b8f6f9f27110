"""An item's slot decision from its passes: the candidate slots of a site, each pass's likelihood
over them (the plugin's probabilities, or the core's from the position and sigma), the fused
posterior and the outcome with its reason in words.

The numerics are ``slot_probability`` (one pass, from a Gaussian), ``error_model`` (how far the
pass's sigmas hold) and ``slot_fusion`` (passes and the prior); this module only gathers the
hypotheses and the words.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from shelfscan.inventory import error_model, slot_fusion, slot_probability
from shelfscan.inventory.error_model import IDENTITY, ErrorModel
from shelfscan.inventory.geometry import BoxIndex
from shelfscan.localize.heard_position import HeardPosition

#: Slots kept in a stored posterior besides the assigned one: those at least this probable.
KEEP_P = 1e-6


@dataclass(frozen=True)
class SiteSlots:
    """The slots of one site as arrays, with a k-d tree on their centres for candidate lookup."""

    pk: np.ndarray
    slot_id: tuple[str, ...]
    min_m: np.ndarray
    max_m: np.ndarray
    #: Volume of the bounding box of the site's slots: the "site's extent" of the elsewhere model.
    volume_m3: float
    #: The boxes with a k-d tree on their centres, for candidates and containment.
    boxes: BoxIndex

    @classmethod
    def build(
        cls, pk: Sequence[int], slot_id: Sequence[str], min_m: np.ndarray, max_m: np.ndarray
    ) -> SiteSlots:
        min_m = np.asarray(min_m, dtype=float).reshape(-1, 3)
        max_m = np.asarray(max_m, dtype=float).reshape(-1, 3)
        extent = max_m.max(axis=0) - min_m.min(axis=0) if len(pk) else np.zeros(3)
        return cls(
            pk=np.asarray(pk, dtype=np.int64),
            slot_id=tuple(slot_id),
            min_m=min_m,
            max_m=max_m,
            volume_m3=float(np.prod(extent)),
            boxes=BoxIndex(min_m, max_m),
        )

    def index_of_pk(self) -> dict[int, int]:
        return {int(p): i for i, p in enumerate(self.pk)}

    @cached_property
    def index_of_id(self) -> dict[str, int]:
        """Slot id -> index; built once per site, not once per item."""
        return {s: i for i, s in enumerate(self.slot_id)}

    def containing(self, position_m: np.ndarray) -> int | None:
        """Index of the smallest slot that contains the point, or None."""
        return self.boxes.containing(position_m)

    def candidates(self, position_m: np.ndarray, sigma_m: np.ndarray) -> list[np.ndarray]:
        """Per estimate, the indices (sorted) of the slots within ``CANDIDATE_N_SIGMA`` sigmas."""
        position_m = np.asarray(position_m, dtype=float).reshape(-1, 3)
        sigma_m = np.asarray(sigma_m, dtype=float).reshape(-1, 3)
        if self.pk.size == 0:
            return [np.zeros(0, dtype=np.int64) for _ in range(position_m.shape[0])]
        n_sigma = slot_probability.CANDIDATE_N_SIGMA
        radius = n_sigma * np.linalg.norm(np.maximum(sigma_m, slot_probability.MIN_SIGMA_M), axis=1)
        near = self.boxes.tree.query_ball_point(position_m, radius + self.boxes.reach_m)
        out = []
        for i, idx in enumerate(near):
            idx = np.asarray(sorted(idx), dtype=np.int64)
            if idx.size:
                keep = slot_probability.candidate_mask(
                    position_m[i], sigma_m[i], self.min_m[idx], self.max_m[idx], n_sigma
                )[0]
                idx = idx[keep]
            out.append(idx)
        return out


@dataclass(frozen=True)
class PassEvidence:
    """One pass's estimate of the item: where, how sure, and the plugin's slot probabilities if any."""

    position_m: np.ndarray
    sigma_m: np.ndarray
    #: From the plugin (slot id -> P, with ``p_no_slot`` the remainder); None: derive from the Gaussian.
    probabilities: Mapping[str, float] | None = None
    p_no_slot: float | None = None
    #: How far this pass's sigmas hold (fitted on the pass's items); applies to the Gaussian only.
    error_model: ErrorModel = IDENTITY
    #: The height the item was heard best from (``shelfscan.localize.heard_height``), or None;
    #: evidence of its level where the error model has a height map.
    heard_height_m: float | None = None
    #: Where along the track the item was heard from (``shelfscan.localize.heard_position``), or
    #: None; evidence of its bay where the error model has an along-track map.
    heard_position: HeardPosition | None = None


@dataclass(frozen=True)
class SlotDecision:
    status: str | None
    p_assigned: float | None
    #: index into the site's slots, None when "in no slot" is the most probable
    most_probable: int | None
    p_most_probable: float
    #: slot id -> posterior, the assigned slot and all slots at least ``KEEP_P`` probable
    posterior: dict[str, float]
    p_elsewhere: float
    reason: str | None


def derive_pass_probabilities(
    site: SiteSlots,
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    assigned: int | None,
    model: ErrorModel = IDENTITY,
    heard_height_m: float | None = None,
    heard_position: HeardPosition | None = None,
) -> tuple[dict[str, float], float]:
    """The core's per-pass slot probabilities for one estimate: over its candidates and the
    assigned slot, with P(elsewhere) as the remainder (``slot_probability.normalize_log`` of
    ``error_model.slot_log_likelihoods``), rounded for storage (:func:`significant`)."""
    idx = site.candidates(position_m, model.widest_sigma_m(sigma_m))[0]
    if assigned is not None and assigned not in idx:
        idx = np.sort(np.append(idx, assigned))
    p, p_e = slot_probability.normalize_log(
        *error_model.slot_log_likelihoods(
            position_m,
            sigma_m,
            site.min_m[idx],
            site.max_m[idx],
            site.volume_m3,
            model,
            heard_height_m,
            heard_position,
        )
    )
    return {site.slot_id[j]: significant(p[0, k]) for k, j in enumerate(idx)}, significant(p_e[0])


def decide_slot(
    site: SiteSlots,
    assigned: int | None,
    passes: Sequence[PassEvidence],
    *,
    epsilon: float,
    misplaced_below: float,
    in_place_above: float,
    error_correlation: float,
    older_pass_disagreed: bool = False,
) -> SlotDecision:
    """Fuse the passes' slot evidence under the prior and decide (``slot_fusion``); the passes
    share ``error_correlation`` of their errors (``rho`` of ``slot_fusion`` F1).

    Hypotheses: the assigned slot, every candidate of a pass without plugin probabilities, every
    slot a plugin listed, and "elsewhere". A pass without plugin probabilities is scored over all
    of them from its Gaussian (``slot_probability.slot_log_likelihoods``), so it never needs the
    "not listed" rule a plugin's answer does.
    """
    index_of_id = site.index_of_id
    derived = [p for p in passes if p.probabilities is None]
    hyp: set[int] = set() if assigned is None else {assigned}
    if derived:
        for idx in site.candidates(
            np.array([p.position_m for p in derived]),
            np.array([p.error_model.widest_sigma_m(p.sigma_m) for p in derived]),
        ):
            hyp.update(int(i) for i in idx)
    for p in passes:
        if p.probabilities is not None:
            hyp.update(index_of_id[s] for s in p.probabilities if s in index_of_id)
    order = np.array(sorted(hyp), dtype=np.int64)
    ids = [site.slot_id[i] for i in order]
    rows = []
    for p in passes:
        if p.probabilities is None:
            log_l, log_e = error_model.slot_log_likelihoods(
                p.position_m,
                p.sigma_m,
                site.min_m[order],
                site.max_m[order],
                site.volume_m3,
                p.error_model,
                p.heard_height_m,
                p.heard_position,
            )
            rows.append(np.append(log_l[0], log_e[0]))
        else:
            remainder = p.p_no_slot if p.p_no_slot is not None else 1.0 - sum(p.probabilities.values())
            rows.append(slot_fusion.listed_log_likelihood(p.probabilities, max(remainder, 0.0), ids))
    a = None if assigned is None else int(np.flatnonzero(order == assigned)[0])
    prior = slot_fusion.hypothesis_prior(len(order), a, epsilon)
    post = slot_fusion.fuse_passes(
        np.array(rows).reshape(len(rows), len(order) + 1), prior, correlation=error_correlation
    )
    best = int(np.argmax(post))
    most_probable = None if best == len(order) else int(order[best])
    posterior = {
        ids[k]: significant(post[k])
        for k in range(len(order))
        if post[k] >= KEEP_P or (a is not None and k == a)
    }
    if a is None:
        return SlotDecision(None, None, most_probable, float(post[best]), posterior, float(post[-1]), None)
    p_assigned = float(post[a])
    status = slot_fusion.decide(p_assigned, misplaced_below=misplaced_below, in_place_above=in_place_above)
    reason = None
    if status == slot_fusion.UNCERTAIN:
        reason = _reason(ids, post, a, len(passes), older_pass_disagreed, error_correlation)
    return SlotDecision(
        status, p_assigned, most_probable, float(post[best]), posterior, float(post[-1]), reason
    )


def significant(p: float) -> float:
    """Six significant digits: enough to read, and a tiny P(assigned) stays visible."""
    return float(f"{float(p):.6g}")


def _reason(ids: list[str], post: np.ndarray, a: int, n_passes: int, moved: bool, rho: float) -> str:
    """Why an item needs a look: its odds in words, then what makes the evidence thin."""
    others = [k for k in np.argsort(-post, kind="stable") if k != a]
    first = f"P(assigned {ids[a]}) = {post[a]:.2f}"
    if others:
        k = int(others[0])
        label = "no slot" if k == len(ids) else ids[k]
        verb = "most probable" if post[k] > post[a] else "next"
        first += f"; {verb} {label} ({post[k]:.2f})"
    parts = [first]
    if moved:
        parts.append("an older pass saw it elsewhere, so only the newer ones count (moved?)")
    elif n_passes == 1:
        parts.append("read in one pass only")
    else:
        # why more nights did not settle it: they repeat each other's errors (slot_fusion F1)
        n_eff = slot_fusion.effective_passes(n_passes, rho)
        counted = "one" if n_eff < 1.05 else f"{n_eff:.1f}"
        parts.append(f"{n_passes} passes, which count as {counted}: the same shelves mislead each pass alike")
    return "; ".join(parts)
