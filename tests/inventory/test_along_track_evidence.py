"""Where along the track an item was heard from as evidence of its bay (A1, A2): an estimate
on a wrong lobe a metre along the aisle is not taken for a move when the item was heard from its
own bay, and an item heard from another bay is."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from shelfscan.inventory import along_track_evidence
from shelfscan.inventory.along_track_evidence import MIN_ITEMS, AlongTrackMap, fit_along_track_map
from shelfscan.inventory.error_model import ErrorModel
from shelfscan.inventory.slot_evidence import PassEvidence, SiteSlots, decide_slot
from shelfscan.localize.heard_position import HeardPosition

BAYS_M = np.arange(0.0, 6.0, 1.0)  # the bays' low x: six bays of 1 m along the track (x)


def _items(n: int, rng: np.random.Generator, lag_m: float, scatter_m: float, heading: float = 0.0):  # type: ignore[no-untyped-def]
    """Items uniform in their bays of an aisle along ``heading``, heard from the track 0.8 m in front."""
    bay = rng.integers(0, BAYS_M.size, n)
    along = BAYS_M[bay] + rng.uniform(0.0, 1.0, n)
    u = np.array([np.cos(heading), np.sin(heading)])
    normal = np.array([-u[1], u[0]])
    heard = (along + lag_m + scatter_m * rng.standard_t(4, n))[:, None] * u - 0.8 * normal
    corners = np.stack(
        [BAYS_M[bay][:, None] * u + 0.9 * normal, (BAYS_M[bay] + 1)[:, None] * u + 1.4 * normal]
    )
    lo = np.column_stack([corners.min(axis=0), np.zeros(n)])
    hi = np.column_stack([corners.max(axis=0), np.full(n, 0.5)])
    return heard, np.full(n, heading % np.pi), lo, hi


def test_the_fit_recovers_the_lag_and_the_scatter_along_any_heading() -> None:
    for heading in (0.0, 0.7, np.pi / 2):
        rng = np.random.default_rng(5)
        heard, theta, lo, hi = _items(400, rng, 0.1, 0.15, heading)
        m = fit_along_track_map(heard, theta, lo, hi)
        assert m is not None
        assert abs(m.offset_m - 0.1) <= 0.05
        assert 0.1 < m.scale_m < 0.22


def test_no_map_from_too_few_items_or_none_with_a_heading() -> None:
    rng = np.random.default_rng(6)
    heard, theta, lo, hi = _items(MIN_ITEMS - 1, rng, 0.0, 0.15)
    assert fit_along_track_map(heard, theta, lo, hi) is None
    heard, theta, lo, hi = _items(300, rng, 0.0, 0.15)
    assert fit_along_track_map(heard, np.full(300, np.nan), lo, hi) is None


def _aisle() -> SiteSlots:
    lo = np.array([[x, 0.9, 0.0] for x in BAYS_M])
    hi = np.array([[x + 1.0, 1.4, 0.5] for x in BAYS_M])
    return SiteSlots.build(list(range(6)), [f"B{k + 1}" for k in range(6)], lo, hi)


def test_the_likelihood_favours_the_bay_the_item_was_heard_from() -> None:
    m = AlongTrackMap(offset_m=0.0, scale_m=0.15, x_min_m=0.0, x_max_m=6.0, y_min_m=0.9, y_max_m=1.4)
    site = _aisle()
    log_l, log_e = along_track_evidence.log_likelihood(m, np.array([2.5, 0.1]), 0.0, site.min_m, site.max_m)
    assert int(np.argmax(log_l)) == 2
    assert log_l[2] > log_e > log_l[4]


def test_a_lost_estimate_a_bay_away_is_not_a_move_when_the_item_was_heard_from_its_bay() -> None:
    site = _aisle()
    args = {"epsilon": 0.05, "misplaced_below": 0.05, "in_place_above": 0.95, "error_correlation": 1.0}
    # assigned bay 3 (x 2-3), placed confidently in bay 5
    evidence = PassEvidence(np.array([4.5, 1.15, 0.25]), np.array([0.1, 0.1, 0.1]))
    plain = decide_slot(site, 2, [evidence], **args)
    m = AlongTrackMap(offset_m=0.0, scale_m=0.15, x_min_m=0.0, x_max_m=6.0, y_min_m=0.9, y_max_m=1.4)
    model = replace(ErrorModel(sigma_scale=1.0, p_outlier=0.3, outlier_sigma_m=(0.5, 0.2, 0.2)), along=m)
    lost = decide_slot(
        site, 2, [replace(evidence, error_model=model, heard_position=HeardPosition(2.5, 0.1, 0.0))], **args
    )
    moved = decide_slot(
        site, 2, [replace(evidence, error_model=model, heard_position=HeardPosition(4.5, 0.1, 0.0))], **args
    )
    assert plain.status == "misplaced"
    assert lost.status != "misplaced" and lost.p_assigned is not None and lost.p_assigned > 0.3
    assert moved.status == "misplaced"
    # without a heading (a robot that stood still) the map says nothing
    still = replace(evidence, error_model=model, heard_position=HeardPosition(2.5, 0.1, None))
    without = decide_slot(site, 2, [replace(evidence, error_model=model)], **args)
    assert decide_slot(site, 2, [still], **args).p_assigned == without.p_assigned
