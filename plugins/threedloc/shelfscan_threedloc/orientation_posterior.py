"""The posterior over a box's flip states from the rigid phase likelihood (R3) (ours).

Each flip state ``s`` (which item axis points up) is refined by (R3) to one or more local optima
``L_{s,j}`` (yaw lobes). For von Mises phase noise of concentration ``kappa = 1 / sigma^2`` on
independent reads, the log likelihood of a pose with the group offsets profiled out is
``kappa N L + const`` (``cos r ~ 1 - r^2 / 2`` summed over the reads, (R4)). The reads are not
independent: multipath bends neighbouring reads alike on every nearby carrier, so ``N`` reads hold
only ``N_eff = N / tau`` independent reads' worth of evidence, ``tau`` the integrated
autocorrelation time of the residual phases (O3, :func:`~.rigid_refine.effective_read_count`).
The scale of the log likelihood is therefore

    lambda = N_eff / sigma^2,   sigma^2 = 2 (1 - L_max)                                  (O1)

with ``sigma^2`` and ``N_eff`` measured at the best pose (the phase noise model of (R4), nothing
fitted to a benchmark). A flip state's evidence sums its lobes (the yaw is a nuisance here), and
with a uniform prior over the six flip states

    P(s | reads) = sum_j exp(lambda L_{s,j}) / sum_{s', j} exp(lambda L_{s',j})          (O2)

Flip states whose pose could not be formed have no term (probability 0 among the compared ones).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.special import logsumexp

#: floor of sigma^2 in (O1): a noiseless pass would otherwise make every posterior 0 or 1 exactly
MIN_PHASE_VARIANCE_RAD2 = 1e-4


def likelihood_scale(n_effective: float, best_likelihood: float) -> float:
    """``lambda`` of (O1): nats per unit of ``L``, from the effective read count (O3) and ``L_max``."""
    sigma2 = max(2.0 * (1.0 - float(best_likelihood)), MIN_PHASE_VARIANCE_RAD2)
    return float(n_effective) / sigma2


def flip_posterior(lobe_likelihoods: Sequence[np.ndarray], scale: float) -> np.ndarray:
    """(O2): the posterior of each flip state from its lobes' likelihoods ``L_{s,j}``, shape ``(S,)``."""
    log_evidence = np.array(
        [logsumexp(scale * np.asarray(v, dtype=float)) if len(v) else -np.inf for v in lobe_likelihoods]
    )
    if not np.any(np.isfinite(log_evidence)):
        return np.zeros(len(lobe_likelihoods))
    return np.exp(log_evidence - logsumexp(log_evidence[np.isfinite(log_evidence)]))
