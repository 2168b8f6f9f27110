"""Items rest on their board (R1 of ``slot_probability``): with its height known, an item's
centroid is expected at the board plus half its height, not anywhere in the slot's height."""

from __future__ import annotations

import numpy as np
from shelfscan.inventory import slot_probability
from shelfscan.inventory.slot_evidence import PassEvidence, SiteSlots, decide_slot
from shelfscan.inventory.slot_probability import log_height_factor

LEVELS_M = np.array([0.15, 0.6, 1.05, 1.5, 1.95])


def _box_average(mu: float, sigma: float, lo: float, hi: float) -> float:
    return float(
        slot_probability.log_interval_mass(np.array((lo - mu) / sigma), np.array((hi - mu) / sigma))
        - np.log(hi - lo)
    )


def test_resting_height_is_likelier_than_the_top_of_the_box_and_unknown_heights_keep_the_box() -> None:
    lo, hi, half = 0.6, 1.05, 0.1  # a 20 cm item on the board at 0.6 m: its centroid at 0.7 m
    at_rest = float(log_height_factor(0.7, 0.03, lo, hi, half))
    near_top = float(log_height_factor(0.98, 0.03, lo, hi, half))
    assert at_rest > _box_average(0.7, 0.03, lo, hi) > near_top
    # unknown height, or an item taller than the slot: the box average as before
    for unknown in (np.nan, 0.3):
        assert float(log_height_factor(0.98, 0.03, lo, hi, unknown)) == _box_average(0.98, 0.03, lo, hi)


def test_the_factor_is_a_density_over_heights() -> None:
    # (R1) integrates to one over mu_z for a given slot: a likelihood comparable across slots
    z = np.linspace(-1.0, 3.0, 40001)
    density = np.exp(log_height_factor(z, 0.05, 0.6, 1.05, 0.1))
    assert abs(np.trapezoid(density, z) - 1.0) < 1e-3


def _rack() -> SiteSlots:
    lo = np.array([[0.0, 0.9, z] for z in LEVELS_M[:-1]])
    hi = np.array([[1.0, 1.4, z] for z in LEVELS_M[1:]])
    return SiteSlots.build(list(range(4)), ["L1", "L2", "L3", "L4"], lo, hi)


def test_a_short_item_seen_high_in_its_level_looks_like_it_stands_a_level_up() -> None:
    site = _rack()
    # assigned level 2; a 20 cm item placed at 1.02 m: inside level 2's box, but 32 cm above
    # where it would stand there and 13 cm below where it would stand on level 3's board
    evidence = [PassEvidence(np.array([0.5, 1.15, 1.02]), np.array([0.05, 0.05, 0.08]))]
    args = {"epsilon": 0.05, "misplaced_below": 0.05, "in_place_above": 0.95}
    box = decide_slot(site, 1, evidence, **args)
    resting = decide_slot(site, 1, evidence, half_height_m=0.1, **args)
    assert box.p_assigned is not None and resting.p_assigned is not None
    assert resting.p_assigned < box.p_assigned
    # the level above gains: at least twice as probable against the assigned one (half the
    # items are taken not to rest on their board, so the box average keeps half the weight)
    odds = resting.posterior["L3"] / resting.posterior["L2"]
    assert odds > 2 * box.posterior["L3"] / box.posterior["L2"]
