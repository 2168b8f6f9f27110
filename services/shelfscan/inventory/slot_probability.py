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

An item of known height ``2 h`` mostly rests on its slot's board (ours; the layout's ``dims_m``
give the height): its centroid then stands at ``z_r = z_lo + h``, not anywhere in the box's
height. The height factor of ``L(s)`` becomes, with probability ``u`` (:data:`P_NOT_RESTING`:
stacked on another item, lying on a side, a bag that slumps) that it does not rest, ::

    f_z(s) = (1 - u) p((mu_z - z_r) / r) / r + u [F((z_hi - mu_z) / sigma_z) - F((z_lo - mu_z) / sigma_z)] / (z_hi - z_lo)   (R1)

with ``r = sqrt(sigma_z^2 + rho^2)``, ``rho`` (:data:`REST_SIGMA_M`) how far a base sits from its
board (a sagging board, a lean, a label under it), and ``p``, ``F`` the normal (or t) density and
CDF. An item taller than the slot, or of unknown height, keeps the box average. "Elsewhere" keeps
the box masses' remainder above.
"""

from __future__ import annotations

import numpy as np
from scipy.special import log_ndtr, stdtr
from scipy.stats import norm, t

#: Slots farther than this many sigmas from an estimate on some axis hold less than 1e-9 of its
#: mass: they are not candidates.
CANDIDATE_N_SIGMA = 6.0
#: Sigmas are floored here: a noiseless estimate is a point, not a division by zero.
MIN_SIGMA_M = 1e-6
#: ``u`` of (R1): the share of items that do not rest on their board (assumed, not fitted)
P_NOT_RESTING = 0.5
#: ``rho`` of (R1): how far a resting item's base sits from its board (assumed, not fitted)
REST_SIGMA_M = 0.05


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


def log_height_factor(
    position_z_m: np.ndarray,
    sigma_z_m: np.ndarray,
    box_min_z_m: np.ndarray,
    box_max_z_m: np.ndarray,
    half_height_m: np.ndarray,
    dof: float | None = None,
) -> np.ndarray:
    """``log f_z`` of (R1), broadcasting its arguments; where ``half_height_m`` is NaN or the item
    does not fit the slot's height, the box average ``log(F(hi) - F(lo)) - log(hi - lo)``."""
    mu = np.asarray(position_z_m, dtype=float)
    sigma = np.maximum(np.asarray(sigma_z_m, dtype=float), MIN_SIGMA_M)
    lo = np.asarray(box_min_z_m, dtype=float)
    hi = np.asarray(box_max_z_m, dtype=float)
    half = np.asarray(half_height_m, dtype=float)
    box = log_interval_mass((lo - mu) / sigma, (hi - mu) / sigma, dof) - np.log(np.maximum(hi - lo, 1e-12))
    rests = np.isfinite(half) & (2.0 * np.nan_to_num(half) <= hi - lo)
    spread = np.sqrt(sigma**2 + REST_SIGMA_M**2)
    z = (mu - (lo + np.nan_to_num(half))) / spread
    point = (norm.logpdf(z) if dof is None else t.logpdf(z, dof)) - np.log(spread)
    mixed = np.logaddexp(np.log1p(-P_NOT_RESTING) + point, np.log(P_NOT_RESTING) + box)
    return np.where(rests, mixed, box)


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
    half_height_m: float | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``log L(s)`` per estimate and candidate slot ``(n, m)``, and ``log L(elsewhere)`` ``(n,)``.

    The equations are the module's: ``L(s)`` the box's Gaussian (given ``dof``: Student's t)
    mass over its volume, ``L(e)`` the mass outside every candidate over the rest of the site's
    volume. Given the items' ``half_height_m`` (per estimate, NaN where unknown), the height
    factor of ``L(s)`` is (R1)'s.
    """
    log_mass = log_box_mass(position_m, sigma_m, box_min_m, box_max_m, dof)
    volume = np.maximum(box_volume_m3(box_min_m, box_max_m), 1e-12)
    log_l = log_mass - np.log(volume)[None, :]
    if half_height_m is not None:
        log_l = _with_height_factor(position_m, sigma_m, box_min_m, box_max_m, dof, half_height_m)
    outside = np.clip(1.0 - np.exp(log_mass).sum(axis=1), 0.0, 1.0)
    largest = float(volume.max()) if volume.size else 1.0
    rest_m3 = max(float(site_volume_m3) - float(volume.sum()), largest)
    with np.errstate(divide="ignore"):
        log_e = np.log(outside) - np.log(rest_m3)
    return log_l, log_e


def _with_height_factor(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    dof: float | None,
    half_height_m: float | np.ndarray,
) -> np.ndarray:
    """``log L(s)`` ``(n, m)`` with the box average across and (R1) in height."""
    mu = np.asarray(position_m, dtype=float).reshape(-1, 1, 3)
    sigma = np.maximum(np.asarray(sigma_m, dtype=float).reshape(-1, 1, 3), MIN_SIGMA_M)
    lo = np.asarray(box_min_m, dtype=float).reshape(1, -1, 3)
    hi = np.asarray(box_max_m, dtype=float).reshape(1, -1, 3)
    across = log_interval_mass(
        (lo[..., :2] - mu[..., :2]) / sigma[..., :2], (hi[..., :2] - mu[..., :2]) / sigma[..., :2], dof
    )
    across = (across - np.log(np.maximum(hi[..., :2] - lo[..., :2], 1e-12))).sum(axis=2)
    half = np.broadcast_to(np.asarray(half_height_m, dtype=float).reshape(-1, 1), across.shape)
    height = log_height_factor(mu[..., 2], sigma[..., 2], lo[..., 2], hi[..., 2], half, dof)
    return across + height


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
