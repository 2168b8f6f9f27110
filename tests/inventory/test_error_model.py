"""The pass error model: fitted on a pass's items against their assigned slots, it recovers how
far the sigmas held, and a confidently wrong estimate then stops being a confident flag."""

from __future__ import annotations

import numpy as np
import pytest
from shelfscan.inventory import error_model, slot_probability
from shelfscan.inventory.error_model import IDENTITY, MIN_ITEMS, ErrorModel, fit_error_model
from shelfscan.inventory.slot_evidence import PassEvidence, SiteSlots, decide_slot

#: a rack face like the aisle preset's: 1 m bays, 0.45 m levels, 0.5 m deep
BAYS, LEVELS = 12, 4
SIZE_M = np.array([1.0, 0.5, 0.45])


def rack() -> SiteSlots:
    lo = np.array([[b, 0.0, lv] for b in range(BAYS) for lv in range(LEVELS)], float) * SIZE_M
    return SiteSlots.build(list(range(lo.shape[0])), [f"S{i}" for i in range(lo.shape[0])], lo, lo + SIZE_M)


def scene(n: int, rng: np.random.Generator, true_sigma_m: np.ndarray, claimed_sigma_m: np.ndarray):  # type: ignore[no-untyped-def]
    """``n`` items uniform in random slots; estimates off by ``true_sigma_m``, claiming ``claimed_sigma_m``."""
    site = rack()
    slot = rng.integers(0, site.pk.size, n)
    x = site.min_m[slot] + rng.uniform(size=(n, 3)) * SIZE_M
    mu = x + rng.normal(size=(n, 3)) * true_sigma_m
    return site, slot, mu, np.tile(claimed_sigma_m, (n, 1))


def fit(site: SiteSlots, slot: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> ErrorModel:
    return fit_error_model(mu, sigma, site.min_m[slot], site.max_m[slot])


def test_honest_sigmas_are_left_nearly_as_they_are() -> None:
    rng = np.random.default_rng(1)
    sigma = np.array([0.05, 0.10, 0.08])
    site, slot, mu, claimed = scene(400, rng, sigma, sigma)
    m = fit(site, slot, mu, claimed)
    assert 0.7 <= m.sigma_scale <= 1.42
    assert m.p_outlier <= 0.05
    assert m.n_items == 400


def test_sigmas_three_times_too_small_are_found_out() -> None:
    rng = np.random.default_rng(2)
    claimed = np.array([0.04, 0.08, 0.06])
    site, slot, mu, sig = scene(400, rng, 3.0 * claimed, claimed)
    m = fit(site, slot, mu, sig)
    assert 2.3 <= m.sigma_scale <= 4.0


def test_lost_estimates_show_up_as_outliers_with_their_spread() -> None:
    rng = np.random.default_rng(3)
    sigma = np.array([0.05, 0.08, 0.06])
    site, slot, mu, claimed = scene(500, rng, sigma, sigma)
    lost = rng.uniform(size=500) < 0.3
    mu[lost] += rng.normal(size=(int(lost.sum()), 3)) * 1.0
    m = fit(site, slot, mu, claimed)
    assert 0.15 <= m.p_outlier <= 0.45
    assert all(0.5 <= t <= 2.0 for t in m.outlier_sigma_m)
    assert m.sigma_scale <= 2.0  # the held ones were honest: the tails are not smeared over them


def test_too_few_items_keep_the_plugins_word() -> None:
    rng = np.random.default_rng(4)
    site, slot, mu, claimed = scene(MIN_ITEMS - 1, rng, np.full(3, 0.5), np.full(3, 0.01))
    assert fit(site, slot, mu, claimed) == IDENTITY


def test_the_identity_model_scores_slots_exactly_as_the_gaussian() -> None:
    site = rack()
    mu = np.array([[2.4, 0.3, 0.6]])
    sigma = np.array([[0.1, 0.2, 0.3]])
    plain = slot_probability.slot_log_likelihoods(mu, sigma, site.min_m, site.max_m, site.volume_m3)
    mixed = error_model.slot_log_likelihoods(mu, sigma, site.min_m, site.max_m, site.volume_m3, IDENTITY)
    np.testing.assert_array_equal(plain[0], mixed[0])
    np.testing.assert_array_equal(plain[1], mixed[1])


@pytest.mark.parametrize(
    "n_passes, rho, expected", [(1, 1.0, "uncertain"), (3, 0.0, "misplaced"), (3, 1.0, "uncertain")]
)
def test_a_confident_estimate_far_from_its_slot_is_not_a_confident_flag_when_lost_estimates_are_common(
    n_passes: int, rho: float, expected: str
) -> None:
    """One pass that says "two bays away" is as likely a lost estimate as a moved item; passes
    that agree on it are not, if their errors are independent; if each repeats the others' error
    (the same reflection every night), they say no more than one pass."""
    site = rack()
    assigned = 5 * LEVELS + 1
    far = site.min_m[assigned] + SIZE_M / 2 + np.array([2.0, 0.0, 0.0])
    sigma = np.array([0.03, 0.05, 0.04])
    kwargs = {"epsilon": 0.05, "misplaced_below": 0.05, "in_place_above": 0.95, "error_correlation": rho}
    trusting = decide_slot(site, assigned, [PassEvidence(far, sigma)], **kwargs)
    assert trusting.status == "misplaced"
    model = ErrorModel(sigma_scale=1.0, p_outlier=0.3, outlier_sigma_m=(1.0, 1.0, 1.0), n_items=300)
    careful = decide_slot(site, assigned, [PassEvidence(far, sigma, error_model=model)] * n_passes, **kwargs)
    assert careful.status == expected


def test_a_position_reports_the_mixtures_spread() -> None:
    sigma = np.array([0.1, 0.2, 0.3])
    gaussian = ErrorModel(sigma_scale=2.0, p_outlier=0.25, outlier_sigma_m=(0.4, 0.0, 1.2))
    # Gaussian lost component: sqrt((s sigma)^2 + eps t^2)
    np.testing.assert_allclose(gaussian.total_sigma_m(sigma), np.sqrt([0.04 + 0.04, 0.16, 0.36 + 0.36]))
    heavy = ErrorModel(sigma_scale=2.0, p_outlier=0.25, outlier_sigma_m=(0.4, 0.0, 1.2), outlier_dof=4.0)
    # t with 4 degrees of freedom: twice a Gaussian's variance at the same scale sqrt((s sigma)^2 + t^2);
    # (1 - eps) (s sigma)^2 + eps 2 ((s sigma)^2 + t^2)
    np.testing.assert_allclose(heavy.total_sigma_m(sigma), np.sqrt([0.03 + 0.10, 0.12 + 0.08, 0.27 + 0.90]))
    assert IDENTITY.total_sigma_m(sigma).tolist() == sigma.tolist()


def test_a_t_without_variance_reports_the_gaussian_of_its_interquartile_range() -> None:
    # Cauchy quartiles at +-1 scale; a Gaussian's at +-0.6745 sigma: sigma = 1 / 0.6745
    cauchy = ErrorModel(sigma_scale=1.0, p_outlier=1.0, outlier_sigma_m=(1.0, 1.0, 1.0), outlier_dof=1.0)
    np.testing.assert_allclose(cauchy.total_sigma_m(np.zeros(3)), np.full(3, 1.0 / 0.6744897501960817))


def test_lost_estimates_bounded_by_the_search_region_leave_a_far_move_flagged(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Lost estimates spread up to a metre (a search region's size) on every axis: an item seen
    2.5 bays from its slot is flagged under the fitted model; under a Cauchy lost component fitted
    to the same pass (the infinite-variance choice the grid no longer offers) it is not."""
    rng = np.random.default_rng(11)
    sigma = np.array([0.03, 0.05, 0.04])
    site, slot, mu, claimed = scene(400, rng, sigma, sigma)
    lost = rng.uniform(size=400) < 0.3
    mu[lost] += rng.uniform(-1.0, 1.0, size=(int(lost.sum()), 3))
    assigned = 2 * LEVELS + 1
    far = site.min_m[assigned] + SIZE_M / 2 + np.array([2.5, 0.0, 0.0])
    kwargs = {"epsilon": 0.05, "misplaced_below": 0.05, "in_place_above": 0.95, "error_correlation": 1.0}
    model = fit(site, slot, mu, claimed)
    assert model.outlier_dof is None or model.outlier_dof >= 4
    assert (
        decide_slot(site, assigned, [PassEvidence(far, sigma, error_model=model)], **kwargs).status
        == "misplaced"
    )
    monkeypatch.setattr(error_model, "OUTLIER_DOFS", (1.0,))
    cauchy = fit(site, slot, mu, claimed)
    assert cauchy.outlier_dof == 1.0
    assert (
        decide_slot(site, assigned, [PassEvidence(far, sigma, error_model=cauchy)], **kwargs).status
        != "misplaced"
    )
