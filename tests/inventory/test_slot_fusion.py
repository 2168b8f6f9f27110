"""Fusing slot evidence across passes under the misplacement prior, and the three outcomes
(inventory.slot_fusion, inventory.slot_evidence)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm
from shelfscan.inventory.slot_evidence import PassEvidence, SiteSlots, decide_slot
from shelfscan.inventory.slot_fusion import (
    IN_PLACE,
    MISPLACED,
    UNCERTAIN,
    decide,
    fuse_passes,
    hypothesis_prior,
    listed_log_likelihood,
)

THRESHOLDS = {"misplaced_below": 0.05, "in_place_above": 0.95, "error_correlation": 1.0}


def two_slots() -> SiteSlots:
    """Slot A [0,1]^3 and slot B [1,2]x[0,1]x[0,1], as the API tests' seed."""
    return SiteSlots.build(
        [11, 12], ["A", "B"], np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.array([[1.0, 1, 1], [2.0, 1, 1]])
    )


def test_the_prior_puts_one_minus_epsilon_on_the_assigned_slot_and_spreads_the_rest():
    prior = hypothesis_prior(3, 1, 0.05)
    assert prior.tolist() == pytest.approx([0.05 / 3, 0.95, 0.05 / 3, 0.05 / 3])
    assert hypothesis_prior(2, None, 0.05).tolist() == pytest.approx([1 / 3] * 3)


def test_two_agreeing_passes_sharpen_the_posterior():
    one_pass = np.log([[0.7, 0.3, 1e-9]])
    prior = hypothesis_prior(2, None, 0.05)
    once = fuse_passes(one_pass, prior)
    twice = fuse_passes(np.vstack([one_pass, one_pass]), prior)
    assert once[0] == pytest.approx(0.7, abs=1e-6)
    assert twice[0] == pytest.approx(0.49 / (0.49 + 0.09), abs=1e-6)
    assert twice[0] > once[0]


def test_the_prior_matters_as_expected():
    evidence = np.log([[0.2, 0.8, 1e-9]])  # the pass favours B four to one; A is assigned
    p_a = [fuse_passes(evidence, hypothesis_prior(2, 0, eps))[0] for eps in (0.01, 0.05, 0.2, 0.5)]
    assert p_a == sorted(p_a, reverse=True)  # a likelier misplacement lowers P(assigned)
    # by hand: 0.95 * 0.2 / (0.95 * 0.2 + 0.025 * 0.8 + 0.025 * 1e-9)
    assert p_a[1] == pytest.approx(0.19 / (0.19 + 0.02), rel=1e-6)
    # evidence that says nothing leaves the prior as it was
    flat = fuse_passes(np.zeros((1, 3)), hypothesis_prior(2, 0, 0.05))
    assert flat.tolist() == pytest.approx(hypothesis_prior(2, 0, 0.05).tolist())


def test_passes_that_contradict_each_other_outright_leave_a_finite_posterior():
    certain_a = np.array([[0.0, -np.inf, -np.inf]])
    certain_b = np.array([[-np.inf, 0.0, -np.inf]])
    post = fuse_passes(np.vstack([certain_a, certain_b]), hypothesis_prior(2, 0, 0.05))
    assert np.all(np.isfinite(post)) and post.sum() == pytest.approx(1.0)
    assert post[0] == pytest.approx(0.95 / (0.95 + 0.025))  # the prior decides between them


def test_a_slot_a_plugin_did_not_list_gets_the_largest_likelihood_its_answer_allows():
    log_l = listed_log_likelihood({"B": 0.9}, 0.1, ["A", "B"])
    assert np.exp(log_l).tolist() == pytest.approx([0.1, 0.9, 0.1])
    log_l = listed_log_likelihood({"B": 0.6, "C": 0.02}, 0.38, ["A", "B", "C"])
    assert np.exp(log_l).tolist() == pytest.approx([0.02, 0.6, 0.02, 0.38])
    # a listed slot the layout no longer has is "elsewhere" now
    log_l = listed_log_likelihood({"B": 0.6, "GONE": 0.3}, 0.1, ["A", "B"])
    assert np.exp(log_l).tolist() == pytest.approx([0.1, 0.6, 0.4])


@pytest.mark.parametrize(
    "p, outcome",
    [(0.01, MISPLACED), (0.0499, MISPLACED), (0.05, UNCERTAIN), (0.95, UNCERTAIN), (0.951, IN_PLACE)],
)
def test_decision_thresholds(p, outcome):
    assert decide(p, misplaced_below=0.05, in_place_above=0.95) == outcome


def test_one_pass_inside_the_assigned_slot_is_in_place_and_inside_another_is_misplaced():
    site = two_slots()
    inside = decide_slot(
        site, 0, [PassEvidence(np.array([0.5, 0.5, 0.5]), np.full(3, 0.02))], epsilon=0.05, **THRESHOLDS
    )
    assert inside.status == IN_PLACE and inside.p_assigned == pytest.approx(1.0) and inside.most_probable == 0
    assert inside.reason is None
    other = decide_slot(
        site, 0, [PassEvidence(np.array([1.5, 0.5, 0.5]), np.full(3, 0.02))], epsilon=0.05, **THRESHOLDS
    )
    assert other.status == MISPLACED and other.p_assigned < 1e-100 and other.most_probable == 1
    assert set(other.posterior) == {"A", "B"}  # the assigned slot is always listed


def test_an_estimate_near_the_border_needs_a_look_and_says_why():
    site = two_slots()
    edge = decide_slot(
        site, 0, [PassEvidence(np.array([1.06, 0.5, 0.5]), np.full(3, 0.05))], epsilon=0.05, **THRESHOLDS
    )
    # L(A) = Phi(-1.2) / 1 m^3, L(B) = 1 - Phi(-1.2); the prior 0.95 / 0.025 / 0.025
    a, b = norm.cdf(-1.2), norm.sf(-1.2)
    assert edge.p_assigned == pytest.approx(0.95 * a / (0.95 * a + 0.025 * b), rel=1e-4)
    assert edge.status == UNCERTAIN
    assert (
        edge.reason
        == f"P(assigned A) = {edge.p_assigned:.2f}; next B ({1 - edge.p_assigned:.2f}); read in one pass only"
    )


def test_more_agreeing_passes_settle_what_one_pass_left_open_when_their_errors_are_independent():
    site = two_slots()
    near = PassEvidence(np.array([1.06, 0.5, 0.5]), np.full(3, 0.05))
    ratio = norm.sf(-1.2) / norm.cdf(-1.2)  # L(B) / L(A) per pass
    independent = {**THRESHOLDS, "error_correlation": 0.0}
    p_a = []
    for n in (1, 2, 4):
        decision = decide_slot(site, 0, [near] * n, epsilon=0.05, **independent)
        assert decision.p_assigned == pytest.approx(0.95 / (0.95 + 0.025 * ratio**n), rel=1e-4)
        p_a.append((decision.p_assigned, decision.status))
    assert [s for _, s in p_a] == [UNCERTAIN, UNCERTAIN, MISPLACED]
    assert p_a[0][0] > p_a[1][0] > p_a[2][0]


@pytest.mark.parametrize("rho", [0.5, 1.0])
def test_passes_that_share_their_errors_count_as_fewer_passes(rho: float) -> None:
    """Four passes that repeat one estimate, read as sharing ``rho`` of their errors, weigh
    ``4 / (1 + 3 rho)`` passes (F1): with every error shared, exactly one pass."""
    site = two_slots()
    near = PassEvidence(np.array([1.06, 0.5, 0.5]), np.full(3, 0.05))
    ratio = norm.sf(-1.2) / norm.cdf(-1.2)
    kwargs = {**THRESHOLDS, "error_correlation": rho}
    one = decide_slot(site, 0, [near], epsilon=0.05, **kwargs)
    four = decide_slot(site, 0, [near] * 4, epsilon=0.05, **kwargs)
    assert four.p_assigned == pytest.approx(0.95 / (0.95 + 0.025 * ratio ** (4 / (1 + 3 * rho))), rel=1e-4)
    if rho == 1.0:
        assert four.p_assigned == pytest.approx(one.p_assigned, rel=1e-9)
        assert four.status == one.status == UNCERTAIN
        assert four.reason is not None
        assert four.reason.endswith(
            "; 4 passes, which count as one: the same shelves mislead each pass alike"
        )
    else:
        assert four.p_assigned < one.p_assigned
        assert four.reason is not None and "4 passes, which count as 1.6" in four.reason


def test_a_pass_without_evidence_does_not_count_among_the_shared_passes():
    evidence = np.log([[0.2, 0.8, 1e-9]])
    silent = np.full((1, 3), -np.inf)
    prior = hypothesis_prior(2, 0, 0.05)
    alone = fuse_passes(evidence, prior, correlation=0.5)
    beside = fuse_passes(np.vstack([evidence, silent]), prior, correlation=0.5)
    assert beside.tolist() == pytest.approx(alone.tolist())


def test_plugin_probabilities_are_used_instead_of_the_gaussian():
    site = two_slots()
    # the position lies deep in A, but the plugin's own evidence prefers B
    given = PassEvidence(np.array([0.5, 0.5, 0.5]), np.full(3, 0.02), {"A": 0.02, "B": 0.98}, 0.0)
    decision = decide_slot(site, 0, [given], epsilon=0.05, **THRESHOLDS)
    assert decision.p_assigned == pytest.approx(0.95 * 0.02 / (0.95 * 0.02 + 0.025 * 0.98), rel=1e-6)
    assert decision.status == UNCERTAIN and decision.most_probable == 1
    # mixed with a pass whose Gaussian is firmly in B, the item is misplaced
    gaussian_b = PassEvidence(np.array([1.5, 0.5, 0.5]), np.full(3, 0.02))
    assert decide_slot(site, 0, [given, gaussian_b], epsilon=0.05, **THRESHOLDS).status == MISPLACED


def test_without_an_assigned_slot_there_is_no_decision():
    decision = decide_slot(
        two_slots(),
        None,
        [PassEvidence(np.array([1.5, 0.5, 0.5]), np.full(3, 0.02))],
        epsilon=0.05,
        **THRESHOLDS,
    )
    assert decision.status is None and decision.p_assigned is None and decision.most_probable == 1


def test_a_moved_item_says_so():
    site = two_slots()
    edge = PassEvidence(np.array([1.06, 0.5, 0.5]), np.full(3, 0.05))
    decision = decide_slot(site, 0, [edge], epsilon=0.05, older_pass_disagreed=True, **THRESHOLDS)
    assert decision.reason.endswith("an older pass saw it elsewhere, so only the newer ones count (moved?)")
