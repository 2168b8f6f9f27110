"""Which slot an item stands in, from one pass's Gaussian estimate: per-slot likelihoods and
probabilities under a uniform prior over the candidates (the contract's convention for
``ItemEstimate.slot_probabilities``).

The model (ours): the item's true centroid ``x`` is uniform within the box of the slot it stands
in, and the pass measured ``mu ~ N(x, Sigma)`` with ``Sigma = diag(sigma^2)``. The likelihood of
"in slot s" is then the measurement density averaged over the box, and since the normal density is
symmetric in ``mu`` and ``x`` the integral is the Gaussian mass of the box around ``mu``::

    L(s) = (1 / V_s) * integral_{box_s} N(mu; x, Sigma) dx
         = (1 / V_s) * prod_{axis i} [Phi((hi_i - mu_i) / sigma_i) - Phi((lo_i - mu_i) / sigma_i)]

"Elsewhere" (in none of the candidate slots: on the floor, in the aisle, in a slot too far to be
a candidate) is uniform over the site's extent outside the candidates, volume
``V_e = V_site - sum_s V_s`` (never taken smaller than the largest candidate, so that a site
whose slots fill its extent still has room for "elsewhere"); its likelihood is the Gaussian mass
outside the candidates spread over it::

    L(e) = (1 - sum_s V_s L(s)) / V_e

With a uniform prior over the candidates and "elsewhere", ``P(s) = L(s) / (sum_c L(c) + L(e))``
and the remainder ``1 - sum_s P(s)`` is ``P(e)``. Candidate boxes are taken as disjoint (slots
share faces at most).
"""

from __future__ import annotations

import numpy as np
from scipy.special import log_ndtr, stdtr

#: Slots farther than this many sigmas from an estimate on some axis hold less than 1e-9 of its
#: mass: they are not candidates.
CANDIDATE_N_SIGMA = 6.0
#: Sigmas are floored here: a noiseless estimate is a point, not a division by zero.
MIN_SIGMA_M = 1e-6


def log_interval_mass(a: np.ndarray, b: np.ndarray, dof: float | None = None) -> np.ndarray:
    """``log(F(b) - F(a))`` for ``a <= b`` with ``F`` the standard normal CDF ``Phi`` or, given
    ``dof``, Student's t CDF with that many degrees of freedom; accurate far in either tail.

    An interval in the upper tail is mirrored into the lower one (``F(b) - F(a) = F(-a) -
    F(-b)``, both distributions being symmetric), where ``log Phi`` is exact
    (``scipy.special.log_ndtr``); then ``log(F(h) - F(l)) = log F(h) + log1p(-exp(log F(l) -
    log F(h)))``. Student's t tails fall as a power, so ``log(stdtr)`` needs no special care.
    """
    flip = a > 0
    lo = np.where(flip, -b, a)
    hi = np.where(flip, -a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        if dof is None:
            log_hi, log_lo = log_ndtr(hi), log_ndtr(lo)
        else:
            log_hi, log_lo = np.log(stdtr(dof, hi)), np.log(stdtr(dof, lo))
        out = log_hi + np.log1p(-np.exp(log_lo - log_hi))
    return np.where((hi > lo) & ~np.isnan(out), out, -np.inf)


def log_box_mass(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    dof: float | None = None,
) -> np.ndarray:
    """``log P(X in box_j)`` for ``X ~ N(position_i, diag(sigma_i^2))`` (or, given ``dof``,
    independent Student's t per axis with scales ``sigma_i``): shape ``(n, m)``.

    ``position_m``, ``sigma_m``: ``(n, 3)``; ``box_min_m``, ``box_max_m``: ``(m, 3)``. The mass is
    the product over axes of ``Phi((hi - mu) / sigma) - Phi((lo - mu) / sigma)``.
    """
    mu = np.asarray(position_m, dtype=float).reshape(-1, 1, 3)
    sigma = np.maximum(np.asarray(sigma_m, dtype=float).reshape(-1, 1, 3), MIN_SIGMA_M)
    lo = np.asarray(box_min_m, dtype=float).reshape(1, -1, 3)
    hi = np.asarray(box_max_m, dtype=float).reshape(1, -1, 3)
    return log_interval_mass((lo - mu) / sigma, (hi - mu) / sigma, dof).sum(axis=2)


def box_volume_m3(box_min_m: np.ndarray, box_max_m: np.ndarray) -> np.ndarray:
    return np.prod(np.asarray(box_max_m, float) - np.asarray(box_min_m, float), axis=-1)


def slot_log_likelihoods(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    site_volume_m3: float,
    dof: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``log L(s)`` per estimate and candidate slot ``(n, m)``, and ``log L(elsewhere)`` ``(n,)``.

    The equations are the module's: ``L(s)`` the box's Gaussian (given ``dof``: Student's t)
    mass over its volume, ``L(e)`` the mass outside every candidate over the rest of the site's
    volume.
    """
    log_mass = log_box_mass(position_m, sigma_m, box_min_m, box_max_m, dof)
    volume = np.maximum(box_volume_m3(box_min_m, box_max_m), 1e-12)
    log_l = log_mass - np.log(volume)[None, :]
    outside = np.clip(1.0 - np.exp(log_mass).sum(axis=1), 0.0, 1.0)
    largest = float(volume.max()) if volume.size else 1.0
    rest_m3 = max(float(site_volume_m3) - float(volume.sum()), largest)
    with np.errstate(divide="ignore"):
        log_e = np.log(outside) - np.log(rest_m3)
    return log_l, log_e


def normalize_log(log_l: np.ndarray, log_e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Probabilities under a uniform prior over the slots and "elsewhere": ``L / sum L``.

    A row whose every likelihood underflowed to zero says nothing; it is returned uniform.
    """
    log_all = np.concatenate([np.asarray(log_l, float), np.asarray(log_e, float)[:, None]], axis=1)
    top = np.max(log_all, axis=1, keepdims=True)
    dead = ~np.isfinite(top[:, 0])
    top[dead] = 0.0
    weight = np.exp(log_all - top)
    weight[dead] = 1.0
    p = weight / weight.sum(axis=1, keepdims=True)
    return p[:, :-1], p[:, -1]


def slot_probabilities(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    site_volume_m3: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``P(s | one pass)`` per estimate and candidate ``(n, m)``, and ``P(elsewhere)`` ``(n,)``.

    ``P(s) = L(s) / (sum_c L(c) + L(e))`` (module docstring); each row sums with its ``P(e)`` to 1.
    """
    return normalize_log(*slot_log_likelihoods(position_m, sigma_m, box_min_m, box_max_m, site_volume_m3))


def candidate_mask(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    n_sigma: float = CANDIDATE_N_SIGMA,
) -> np.ndarray:
    """``(n, m)``: box ``j`` overlaps ``position_i +- n_sigma * sigma_i`` on every axis."""
    mu = np.asarray(position_m, dtype=float).reshape(-1, 1, 3)
    reach = n_sigma * np.maximum(np.asarray(sigma_m, dtype=float).reshape(-1, 1, 3), MIN_SIGMA_M)
    lo = np.asarray(box_min_m, dtype=float).reshape(1, -1, 3)
    hi = np.asarray(box_max_m, dtype=float).reshape(1, -1, 3)
    return np.all((hi >= mu - reach) & (lo <= mu + reach), axis=2)
