"""How much each tag's point set counts in the joint fit of Eq. 8 (an extension of 3DLoc Sec. IV-C-2)."""

from __future__ import annotations

import numpy as np


def line_variance_weights(sigma_distance_m: np.ndarray, max_ratio: float = 100.0) -> np.ndarray:
    """Per-tag factors ``w_i = 1 / sigma_d0,i^2`` for Eq. 8, normalised to mean 1.

    Eq. 8 sums the squared residuals of every tag's points alike, so a tag whose profile multipath
    bent counts as much as a clean one. Each tag's own Theorem 1 fit (Eq. 4, 6) already says how
    well its points pin its distance ``d0`` down: ``sigma_d0`` grows with the scatter of the points
    about the line and shrinks with the reach of the sweep. On the simulator's multipath presets it
    ranks the tags' line errors far better than their RSSI does (measured in docs/accuracy.md), so
    it is the tag's weight. The fits' sigmas are lower bounds (correlated pairs), which cancels in
    the ratio.

    Parameters
    ----------
    sigma_distance_m : (n,) array
        ``sigma_d0`` of each tag's line; non-finite or non-positive values get the smallest weight.
    max_ratio : float
        Largest allowed ratio of two weights, so one very clean tag cannot silence the rest.

    Returns
    -------
    (n,) array, mean 1.
    """
    sigma = np.asarray(sigma_distance_m, dtype=float)
    if sigma.size == 0:
        return sigma
    good = np.isfinite(sigma) & (sigma > 0)
    if not good.any():
        return np.ones_like(sigma)
    w = np.zeros_like(sigma)
    w[good] = 1.0 / sigma[good] ** 2
    w = np.clip(w, w[good].max() / max_ratio, None)
    return w / w.mean()
