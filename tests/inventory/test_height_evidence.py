"""The heard height's map (V1), fitted on the pass's items, and its slot evidence (V2): a level
the position cannot tell apart is told by how loud each antenna heard the item."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from shelfscan.inventory import height_evidence
from shelfscan.inventory.error_model import ErrorModel
from shelfscan.inventory.height_evidence import MIN_ITEMS, fit_height_map
from shelfscan.inventory.slot_evidence import PassEvidence, SiteSlots, decide_slot

LEVELS_M = np.array([0.15, 0.6, 1.05, 1.5, 1.95])


def _items(n: int, rng: np.random.Generator, offset_m: float, slope: float, noise_m: float):  # type: ignore[no-untyped-def]
    level = rng.integers(0, 4, n)
    lo, hi = LEVELS_M[level], LEVELS_M[level + 1]
    z = rng.uniform(lo, hi)
    return offset_m + slope * z + rng.standard_t(4, n) * noise_m, lo, hi


def test_the_fit_recovers_the_map_and_survives_a_few_moved_items() -> None:
    rng = np.random.default_rng(3)
    heard, lo, hi = _items(300, rng, 0.5, 0.55, 0.05)
    heard[:10] += 0.6  # moved items: heard where they are, scored against where they should be
    m = fit_height_map(heard, lo, hi)
    assert m is not None
    assert abs(m.slope - 0.55) < 0.05 and abs(m.offset_m - 0.5) < 0.05
    assert 0.03 < m.scale_m < 0.12
    assert (m.z_min_m, m.z_max_m) == (0.15, 1.95)


def test_no_map_where_the_heard_height_does_not_follow_the_height() -> None:
    rng = np.random.default_rng(4)
    heard, lo, hi = _items(300, rng, 0.75, 0.0, 0.01)  # one antenna height: always the same
    assert fit_height_map(heard, lo, hi) is None
    few = MIN_ITEMS - 1
    heard, lo, hi = _items(few, rng, 0.5, 0.55, 0.05)
    assert fit_height_map(heard, lo, hi) is None
    nan = np.full(300, np.nan)
    assert fit_height_map(nan, np.full(300, 0.15), np.full(300, 0.6)) is None


def test_the_likelihood_favours_the_level_the_item_was_heard_at() -> None:
    m = height_evidence.HeightMap(offset_m=0.5, slope=0.55, scale_m=0.05, z_min_m=0.15, z_max_m=1.95)
    heard = 0.5 + 0.55 * 1.25  # an item standing in level 3
    log_l, log_e = height_evidence.log_likelihood(m, heard, LEVELS_M[:-1], LEVELS_M[1:])
    assert int(np.argmax(log_l)) == 2
    assert log_l[2] > log_e > log_l[0]  # "anywhere" lies between the right level and a far one


def _rack() -> SiteSlots:
    lo = np.array([[0.0, 0.9, z] for z in LEVELS_M[:-1]])
    hi = np.array([[1.0, 1.4, z] for z in LEVELS_M[1:]])
    return SiteSlots.build(list(range(4)), ["L1", "L2", "L3", "L4"], lo, hi)


def test_a_position_between_two_levels_is_decided_by_the_heard_height() -> None:
    site = _rack()
    # assigned level 2, placed 0.25 m into level 3 with a sigma of 0.1 m: the position leaves
    # it uncertain (P(assigned) about 0.57 under the prior)
    evidence = PassEvidence(np.array([0.5, 1.15, 1.3]), np.array([0.05, 0.05, 0.1]))
    args = {"epsilon": 0.05, "misplaced_below": 0.05, "in_place_above": 0.95, "error_correlation": 1.0}
    plain = decide_slot(site, 1, [evidence], **args)
    m = height_evidence.HeightMap(offset_m=0.5, slope=0.55, scale_m=0.04, z_min_m=0.15, z_max_m=1.95)
    model = replace(ErrorModel(), height=m)
    heard_in_3 = replace(evidence, error_model=model, heard_height_m=0.5 + 0.55 * 1.3)
    heard_in_2 = replace(evidence, error_model=model, heard_height_m=0.5 + 0.55 * 0.85)
    moved = decide_slot(site, 1, [heard_in_3], **args)
    stays = decide_slot(site, 1, [heard_in_2], **args)
    assert plain.status == "uncertain"
    assert moved.status == "misplaced"
    assert stays.p_assigned is not None and plain.p_assigned is not None
    assert stays.p_assigned > plain.p_assigned + 0.2
    # without a heard height the model's map changes nothing
    unheard = decide_slot(site, 1, [replace(evidence, error_model=model)], **args)
    assert unheard.p_assigned == plain.p_assigned
