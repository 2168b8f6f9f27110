"""Would a misplacement to a neighbouring slot be caught? The inventory's slot rule on predicted sigmas.

The inventory flags an item when the probability of its assigned slot falls below
``FLAG_BELOW`` (0.05; ``shelfscan.inventory.slot_probability`` and docs/slot-decision.md). For
an item assigned to slot ``s`` that stands in a neighbour ``n``, the plan draws the estimate a pass
would give at each of ``n``'s tag points ``q``: :math:`\\hat{\\mathbf x} = \\mathbf q +
\\hat{\\boldsymbol\\sigma}_q \\odot \\mathbf z`, with ``z`` a fixed set of standard normal draws,
and the slot probabilities of :func:`~shelfscan.inventory.slot_probability.slot_probabilities`
over the slots of the aisle. The detection probability is the share of draws with
:math:`P(s \\mid \\hat{\\mathbf x}) <` ``FLAG_BELOW``; the misplacement counts as detected when it is
at least ``DETECT_AT`` (a plan must be able to rely on the flag, so more likely than not is not
enough). The same draws at the slot's own points give the chance that an item standing where it
belongs is flagged all the same (with a sigma far above the slot's size the rule can only say
"elsewhere" and flags everything). A slot is *decidable* when its own tags are read, an item in it
is flagged at most ``1 - DETECT_AT`` of the time, and a misplacement to every neighbour is
detected.
"""

from __future__ import annotations

import numpy as np

from shelfscan.inventory.slot_probability import slot_probabilities

FLAG_BELOW = 0.05
DETECT_AT = 0.9
DRAWS = 64


def standard_draws(n: int = DRAWS, seed: int = 0) -> np.ndarray:
    """``(n, 3)`` fixed standard normal draws (seeded: a plan is reproducible)."""
    return np.random.default_rng([seed, 29]).standard_normal((n, 3))


def detection_probability(
    points_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    site_volume_m3: float,
    draws: np.ndarray,
) -> np.ndarray:
    """``(C,)``: for an item standing at one slot's tag points, the chance it is flagged if its
    assigned slot is candidate ``c``.

    ``points_m`` ``(K, 3)`` the slot's tag points, ``sigma_m`` ``(K, 3)`` the predicted sigma there
    (inf: not read or not resolved: such a point detects nothing); the ``C`` boxes are the
    candidate slots (the true one among them), ``draws`` ``(Z, 3)`` standard normal.
    """
    z = np.asarray(draws, float)
    finite = np.isfinite(sigma_m).all(axis=1)  # (K,)
    if not finite.any():
        return np.zeros(np.asarray(box_min_m).shape[0])
    sig = sigma_m[finite]
    mu = points_m[finite][:, None, :] + sig[:, None, :] * z[None, :, :]  # (K', Z, 3)
    p, _ = slot_probabilities(
        mu.reshape(-1, 3),
        np.broadcast_to(sig[:, None, :], mu.shape).reshape(-1, 3),
        box_min_m,
        box_max_m,
        site_volume_m3,
    )
    # an unread point flags nothing: it counts, as a miss, toward the mean over the slot's points
    return (p < FLAG_BELOW).sum(axis=0) / float(points_m.shape[0] * z.shape[0])


def site_volume_m3(box_min_m: np.ndarray, box_max_m: np.ndarray) -> float:
    """The bounding box of the slots, as the inventory takes the site's extent (``slot_evidence.SiteSlots``)."""
    return float(np.prod(np.asarray(box_max_m).max(axis=0) - np.asarray(box_min_m).min(axis=0)))
