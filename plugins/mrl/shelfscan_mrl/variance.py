"""Delta-method variance of each candidate and their inverse-variance combination (Eq. 5-6).

Paper Sec. 3.1: each candidate ``(x_i, y_i)`` of Eq. 4 is a function of the measured phases; its
first-order Taylor expansion around the expected phases (Eq. 5) gives its variance (Eq. 6), and
the final estimate is the inverse-variance weighted mean ``x = sum(x_i / Var x_i) / sum(1 / Var x_i)``.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np

#: MAD -> standard deviation for a normal distribution.
_MAD_TO_SIGMA = 1.4826

CombineMethod = Literal["weighted_mean", "weighted_median", "trimmed"]


def candidate_covariance(jacobian_m_per_rad: np.ndarray, noise_rad: float | np.ndarray) -> np.ndarray:
    """Covariance of each candidate from its Jacobian (Eq. 6, with the correlation kept).

    ``Cov = J Sigma J^T`` with ``Sigma = diag(sigma_I^2, sigma_J^2, sigma_K^2)`` on the three
    phases of the triad (the paper's Sec. 2.1 noise model is independent Gaussian phase error of
    0.1 rad for every read; ``noise_rad`` may be that scalar or a (3, m) array of per-read sigmas,
    see :mod:`.noise`). The paper writes
    Eq. 6 with ``Var(dtheta_1) = Var(dtheta_2) = 2 sigma^2`` and no covariance term; since the two
    differences share the middle read, ``Cov(dtheta_1, dtheta_2) = -sigma^2``, which taking the
    Jacobian with respect to the three phases includes.

    Parameters
    ----------
    jacobian_m_per_rad : (p, 3, m) derivatives of ``p`` outputs by the three phases.
    noise_rad : one-sigma phase noise, scalar or (3, m).

    Returns
    -------
    (p, p, m) covariance of the ``p`` outputs of each of the ``m`` candidates, in m^2.
    """
    variance_rad2 = np.broadcast_to(np.asarray(noise_rad, dtype=float) ** 2, jacobian_m_per_rad.shape[1:])
    return np.einsum("akm,km,bkm->abm", jacobian_m_per_rad, variance_rad2, jacobian_m_per_rad)


class Combined(NamedTuple):
    value: float
    variance: float  # of ``value``, m^2
    used: int  # candidates that entered the final mean


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The value at which the cumulative weight first reaches half the total."""
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def combine_candidates(
    values: np.ndarray,
    variances: np.ndarray,
    method: CombineMethod = "trimmed",
    trim_k: float = 3.0,
    cluster: np.ndarray | None = None,
) -> Combined:
    """Inverse-variance combination of candidates (paper Sec. 3.1), optionally robust.

    ``weighted_mean`` is the paper's estimator. Two robust variants are beyond the paper, against
    candidates from unwrapping slips or multipath that the noise model cannot see:
    ``weighted_median`` (same weights) and ``trimmed`` (drop candidates further than ``trim_k``
    robust standard deviations - 1.4826 x the weighted MAD - from the weighted median, then take
    the paper's weighted mean of the rest).

    The variance returned is the larger of the model variance ``1 / sum(w)`` (correct when the
    candidates are independent, which the triad scheme makes them within a segment) and the
    empirical one, ``weighted spread / n_eff`` with ``n_eff = (sum w)^2 / sum w^2``, which also
    catches errors the model does not know about.

    With ``cluster`` (for example each candidate's channel) the empirical variance is the
    cluster-robust (sandwich) variance of the weighted mean,
    ``C/(C-1) * sum_c (sum_{i in c} w_i (x_i - mean))^2 / (sum w)^2`` over the ``C`` clusters:
    beyond the paper, it lets errors shared by all candidates of one channel (multipath is
    frequency dependent) count once per channel rather than once per candidate.
    """
    values = np.asarray(values, dtype=float)
    weights = 1.0 / np.asarray(variances, dtype=float)
    keep = np.isfinite(values) & np.isfinite(weights) & (weights > 0)
    values, weights = values[keep], weights[keep]
    cluster = None if cluster is None else np.asarray(cluster)[keep]
    if values.size == 0:
        return Combined(float("nan"), float("nan"), 0)
    if method in ("weighted_median", "trimmed"):
        centre = weighted_median(values, weights)
        if method == "trimmed" and values.size >= 3:
            scale = _MAD_TO_SIGMA * weighted_median(np.abs(values - centre), weights)
            if scale > 0:
                inlier = np.abs(values - centre) <= trim_k * scale
                values, weights = values[inlier], weights[inlier]
                cluster = None if cluster is None else cluster[inlier]
    total_weight = weights.sum()
    mean = float((weights * values).sum() / total_weight)
    model_variance = 1.0 / total_weight
    n_effective = total_weight**2 / (weights**2).sum()
    spread_variance = float((weights * (values - mean) ** 2).sum() / total_weight) / n_effective
    value = mean
    if method == "weighted_median":
        value = centre
        # The median of normal data is sqrt(pi/2) times noisier than the mean.
        model_variance *= np.pi / 2.0
        spread_variance = float((weights * (values - centre) ** 2).sum() / total_weight) / n_effective
    if cluster is not None:
        labels, index = np.unique(cluster, return_inverse=True)
        if labels.size >= 2:
            score = np.bincount(index, weights=weights * (values - value), minlength=labels.size)
            spread_variance = float(labels.size / (labels.size - 1) * (score**2).sum() / total_weight**2)
    return Combined(value, float(max(model_variance, spread_variance)), int(values.size))
