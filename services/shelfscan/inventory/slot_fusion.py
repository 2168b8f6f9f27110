"""Slot evidence from several passes, fused under the site's misplacement prior, and the decision.

Hypotheses are slots plus "elsewhere" (in none of them), always stored with "elsewhere" last.
By Bayes' rule, with the passes' evidence tempered for what they share::

    posterior(h) = prior(h) * [prod_p L_p(h)]^w / sum_h' prior(h') * [prod_p L_p(h')]^w,
    w = 1 / (1 + (n - 1) rho)                                                              (F1)

where ``L_p`` is pass ``p``'s likelihood up to a constant factor per pass (which cancels), ``n``
the passes and ``rho`` the share of a pass's error that the others repeat. Passes over the same
shelves are not independent: the shelf back and the floor reflect the same way every night, and
the item stands at the same place in its box, so a wrong lobe or an edge of the box taken on one
night is taken again on the next. ``1 + (n - 1) rho`` is the variance inflation of the mean of
``n`` equicorrelated measurements (Kish's design effect, *Survey Sampling*, 1965); for Gaussian
evidence of one size, (F1) with it gives the mean's likelihood with exactly that variance (ours:
a composite likelihood so adjusted). ``rho`` 0 is the plain product (independent passes), 1 counts
passes that agree as one pass's evidence. Probabilities a plugin gives under a uniform prior over
its candidates are such likelihoods; so are the core's (``inventory.slot_probability``).

The prior (ours): the item stands in its assigned slot with probability ``1 - epsilon``; the
rest, ``epsilon``, is spread evenly over every other hypothesis. Without an assigned slot the
prior is uniform.

A pass that did not list a slot some other pass listed (ours): the pass's answer bounds that
slot's probability by its remainder ``P(in no listed slot)`` and, if the plugin lists its
candidates most probable first, by its least probable listed slot; the slot gets the smaller of
the two. This is the largest likelihood the answer allows, so a pass that ignored a slot never
counts as evidence against it beyond what it said.

The decision: **misplaced** when ``P(assigned) < misplaced_below``, **in place** when
``P(assigned) > in_place_above``, else **uncertain**.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

IN_PLACE = "in_place"
MISPLACED = "misplaced"
UNCERTAIN = "uncertain"
STATUSES = (IN_PLACE, MISPLACED, UNCERTAIN)

#: Per-pass likelihoods are floored at this fraction of the pass's best hypothesis: two passes
#: that contradict each other outright (each rules out what the other found) leave every hypothesis
#: possible instead of none.
LOG_FLOOR = float(np.log(1e-300))


def hypothesis_prior(n_slots: int, assigned: int | None, epsilon: float) -> np.ndarray:
    """Prior over ``n_slots`` slots and "elsewhere" (last): ``1 - epsilon`` on ``assigned``,
    ``epsilon / n_slots`` on each of the other ``n_slots`` hypotheses; uniform without one."""
    n = n_slots + 1
    if assigned is None:
        return np.full(n, 1.0 / n)
    prior = np.full(n, epsilon / (n - 1)) if n > 1 else np.ones(1)
    prior[assigned] = 1.0 - epsilon if n > 1 else 1.0
    return prior


def listed_log_likelihood(
    probabilities: Mapping[str, float], remainder: float, slot_ids: Sequence[str]
) -> np.ndarray:
    """One pass's ``log L`` over ``slot_ids`` and "elsewhere" from probabilities a plugin listed.

    ``probabilities`` maps slot id to ``P`` under a uniform prior; ``remainder`` is ``P(in no
    listed slot)``, which is also the likelihood of "elsewhere". A slot of ``slot_ids`` the pass did
    not list gets ``min(remainder, least listed P)`` (module docstring). Listed slots not in
    ``slot_ids`` (not in the layout any more) count as "elsewhere".
    """
    listed = [float(p) for p in probabilities.values()]
    unlisted = min([float(remainder), *listed]) if listed else float(remainder)
    wanted = set(slot_ids)
    elsewhere = float(remainder) + sum(float(p) for s, p in probabilities.items() if s not in wanted)
    out = np.array([float(probabilities.get(s, unlisted)) for s in slot_ids] + [elsewhere])
    with np.errstate(divide="ignore"):
        return np.log(np.clip(out, 0.0, None))


def effective_passes(n_passes: int, correlation: float) -> float:
    """How many independent passes ``n_passes`` that share ``correlation`` of their errors are
    worth: ``n / (1 + (n - 1) rho)``, the ``n w`` of (F1)."""
    n = max(int(n_passes), 1)
    return n / (1.0 + (n - 1) * float(correlation))


def fuse_passes(log_likelihood: np.ndarray, prior: np.ndarray, correlation: float = 0.0) -> np.ndarray:
    """Posterior over the hypotheses from per-pass ``log L`` rows ``(passes, h)`` and a prior ``(h,)``.

    (F1) of the module docstring with ``rho`` = ``correlation`` (0: independent passes), computed
    in logs; each pass is first scaled to its best hypothesis and floored at :data:`LOG_FLOOR`. A
    pass with no finite likelihood carries no information, is skipped and does not count in ``n``.
    """
    log_l = np.atleast_2d(np.asarray(log_likelihood, dtype=float))
    top = np.max(log_l, axis=1, keepdims=True)
    informative = np.isfinite(top[:, 0])
    scaled = np.maximum(log_l[informative] - top[informative], LOG_FLOOR)
    n = max(scaled.shape[0], 1)
    weight = effective_passes(n, correlation) / n  # (F1)
    with np.errstate(divide="ignore"):
        log_post = np.log(np.asarray(prior, dtype=float)) + weight * scaled.sum(axis=0)
    log_post -= np.max(log_post)
    post = np.exp(log_post)
    return post / post.sum()


def decide(p_assigned: float, *, misplaced_below: float, in_place_above: float) -> str:
    """``misplaced`` below ``misplaced_below``, ``in_place`` above ``in_place_above``, else ``uncertain``."""
    if p_assigned < misplaced_below:
        return MISPLACED
    if p_assigned > in_place_above:
        return IN_PLACE
    return UNCERTAIN
