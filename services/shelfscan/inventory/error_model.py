"""How far one pass's sigmas can be trusted: a localizer's error model, fitted on the pass's own
items against the plan.

A plugin's sigma is a local statement (the curvature of its likelihood at the peak). Where
multipath bends the phases alike for many reads, or the search settles on the wrong lobe, the
error is larger than the sigma says, and a slot decision taken on that sigma is confidently wrong.
Most items of a pass stand in their assigned slots (the site's misplacement prior says how many
do not), so the pass itself shows how large the localizer's errors really were. The model (ours;
empirical Bayes, one fit per pass and plugin):

- the estimate ``mu`` of an item that stands in its slot box ``B`` (its centroid uniform in the
  box) is either *held*, ``mu ~ N(x, diag((s sigma)^2))``, with probability ``1 - eps``, or *lost*
  (a wrong lobe, an image path taken for the direct one), with probability ``eps``: per axis
  Student's t with ``nu`` degrees of freedom and scale ``sqrt((s sigma)^2 + t^2)``, ``t`` per axis
  (a straight track resolves along it far better than across; ``nu`` lets the tails be heavier
  than a Gaussian's, which is ``nu`` None). ``nu`` is 4 or more: a localizer's estimate lies in
  its search region, a few metres around the antennas that read the tag, so its errors have a
  finite variance, and a t of 1 or 2 degrees of freedom (infinite variance) puts mass metres away,
  where no localizer's estimate lands;
- every item of the pass is taken to stand in its assigned slot, except those heard too far from
  it to stand there (``heard_from``, left out by the caller): with them, 5 % of a pass's items
  displaced by metres took the lost spread to the grid's 3 m, and an item 4 m from its slot stayed
  "uncertain". The few displaced within earshot of their slots widen the fitted errors, which makes
  the decisions more cautious. The other choice, a misplaced
  component in the fit, cannot be told apart from the localizer's own tails on one pass and lets
  the fit explain those tails away as misplacements: a flag for every estimate the localizer lost.
  A false flag sends someone to a shelf for nothing and teaches them to ignore the report; a
  cautious "needs a look" is settled by the next pass.

With the mass of a box under a Gaussian, ``M(B; mu, Sigma)`` (``slot_probability.log_box_mass``),
the likelihood of item ``i`` is::

    L_i = [(1 - eps) M(B_i; mu_i, s sigma_i) + eps M_nu(B_i; mu_i, sqrt(s^2 sigma_i^2 + t^2))] / V_i   (E1)

with ``M_nu`` the box's mass under the per-axis t. ``(s, eps, t_x, t_y, t_z, nu)`` maximise
``sum_i log L_i`` over a fixed grid (:data:`SCALES`, :data:`OUTLIER_SHARES`,
:data:`OUTLIER_SIGMAS_M`, :data:`OUTLIER_DOFS`); the grid spans what a localizer could do, from
sigmas four times too pessimistic to sixteen times too optimistic and lost spreads from 0.1 m to
3 m, and is not chosen from any data set. A pass with fewer than :data:`MIN_ITEMS` items in
assigned slots keeps the plugin's word (the identity model).

The fitted model then scores every slot of every estimate of the pass the same way
(:func:`slot_log_likelihoods`): the slot's likelihood is the mixture of its held and lost masses,
times, where the pass has one, the heard height's likelihood of the slot's level
(``height_evidence``, V2), which the model carries as ``height``, and the likelihood of the slot's
stretch of track given where along it the item was heard from (``along_track_evidence``, A2),
carried as ``along``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri, stdtrit

from shelfscan.inventory import along_track_evidence, height_evidence, slot_probability
from shelfscan.inventory.along_track_evidence import AlongTrackMap
from shelfscan.inventory.height_evidence import HeightMap
from shelfscan.localize.even_rows import even_rows
from shelfscan.localize.heard_position import HeardPosition

SCALES = 2.0 ** (np.arange(-4, 9) / 2.0)
OUTLIER_SHARES = np.array([0.0, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9])
OUTLIER_SIGMAS_M = np.array([0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0])
#: the lost component's degrees of freedom; None: Gaussian. Finite variance only (module docstring);
#: models stored with 1 or 2 before are still read (``total_sigma_m``)
OUTLIER_DOFS = (4.0, None)
#: fewer items in assigned slots than this and the fit says too little to overrule the plugin
MIN_ITEMS = 30
#: the fit uses at most this many items, evenly spread over the pass (plenty for six numbers)
MAX_FIT_ITEMS = 600


@dataclass(frozen=True)
class ErrorModel:
    """``s``, ``eps`` and the per-axis ``t`` of (E1); the identity (the plugin's sigma as it is) by default."""

    sigma_scale: float = 1.0
    p_outlier: float = 0.0
    outlier_sigma_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    outlier_dof: float | None = None
    #: items the fit used (0: not fitted)
    n_items: int = 0
    #: items of the pass left out of the fit: heard too far from their slot to stand in it
    #: (``heard_from`` H2)
    n_heard_elsewhere: int = 0
    #: how the pass's heard heights follow the items' heights (``height_evidence``); None: unused
    height: HeightMap | None = None
    #: how the pass's heard positions along the track follow the items' (``along_track_evidence``); None: unused
    along: AlongTrackMap | None = None

    def held_sigma_m(self, sigma_m: np.ndarray) -> np.ndarray:
        return self.sigma_scale * np.asarray(sigma_m, dtype=float)

    def lost_sigma_m(self, sigma_m: np.ndarray) -> np.ndarray:
        held = self.held_sigma_m(sigma_m)
        return np.sqrt(held**2 + np.asarray(self.outlier_sigma_m, dtype=float) ** 2)

    def widest_sigma_m(self, sigma_m: np.ndarray) -> np.ndarray:
        """The sigma that bounds both components: for finding candidate slots."""
        return self.lost_sigma_m(sigma_m) if self.p_outlier > 0 else self.held_sigma_m(sigma_m)

    def total_sigma_m(self, sigma_m: np.ndarray) -> np.ndarray:
        """What a position reports as its sigma: the mixture's standard deviation per axis,
        ``sqrt((1 - eps) (s sigma)^2 + eps v (s^2 sigma^2 + t^2))`` with ``v = nu / (nu - 2)``
        the t's variance per unit scale squared. A t with ``nu <= 2`` has no variance; the
        Gaussian of the same interquartile range stands in, ``v = (T_nu^-1(3/4) / Phi^-1(3/4))^2``
        (2.20 for ``nu`` = 1, 1.47 for 2)."""
        held = self.held_sigma_m(sigma_m)
        lost = self.lost_sigma_m(sigma_m)
        return np.sqrt(
            (1.0 - self.p_outlier) * held**2 + self.p_outlier * _t_variance(self.outlier_dof) * lost**2
        )

    def as_dict(self) -> dict[str, float | int | list[float]]:
        return {
            "sigma_scale": self.sigma_scale,
            "p_outlier": self.p_outlier,
            "outlier_sigma_m": list(self.outlier_sigma_m),
            "outlier_dof": self.outlier_dof,
            "items": self.n_items,
            "items_heard_elsewhere": self.n_heard_elsewhere,
            "height": None if self.height is None else self.height.as_dict(),
            "along_track": None if self.along is None else self.along.as_dict(),
        }


IDENTITY = ErrorModel()


def _t_variance(dof: float | None) -> float:
    """Variance of Student's t with ``dof`` degrees of freedom per unit scale squared (1 for the
    Gaussian, ``dof`` None); for ``dof <= 2``, that of the Gaussian with its interquartile range."""
    if dof is None:
        return 1.0
    if dof > 2:
        return dof / (dof - 2.0)
    return float((stdtrit(dof, 0.75) / ndtri(0.75)) ** 2)


def _log_axis_density(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    dof: float | None = None,
) -> np.ndarray:
    """Per item and axis, ``log`` of its own box's interval mass over the interval's length: ``(n, 3)``.

    Summed over the axes this is ``log(M(B_i; mu_i, sigma_i) / V_i)``: the axes factorise.
    """
    lo = np.asarray(box_min_m, dtype=float)
    hi = np.asarray(box_max_m, dtype=float)
    sigma = np.maximum(np.asarray(sigma_m, dtype=float), slot_probability.MIN_SIGMA_M)
    mu = np.asarray(position_m, dtype=float)
    log_mass = slot_probability.log_interval_mass((lo - mu) / sigma, (hi - mu) / sigma, dof)
    return log_mass - np.log(np.maximum(hi - lo, 1e-12))


def fit_error_model(
    position_m: np.ndarray, sigma_m: np.ndarray, box_min_m: np.ndarray, box_max_m: np.ndarray
) -> ErrorModel:
    """``(s, eps, t_x, t_y, t_z, nu)`` maximising ``sum_i log L_i`` of (E1) over the grid.

    Parameters
    ----------
    position_m, sigma_m : (n, 3)
        The pass's item estimates and the plugin's per-axis sigmas.
    box_min_m, box_max_m : (n, 3)
        Each item's assigned slot box.
    """
    mu = np.asarray(position_m, dtype=float).reshape(-1, 3)
    n = mu.shape[0]
    if n < MIN_ITEMS:
        return IDENTITY
    take = even_rows(n, MAX_FIT_ITEMS)
    mu = mu[take]
    sigma = np.asarray(sigma_m, dtype=float).reshape(-1, 3)[take]
    lo = np.asarray(box_min_m, dtype=float).reshape(-1, 3)[take]
    hi = np.asarray(box_max_m, dtype=float).reshape(-1, 3)[take]
    n = mu.shape[0]
    n_t = OUTLIER_SIGMAS_M.size
    held = np.stack([_log_axis_density(mu, s * sigma, lo, hi).sum(axis=1) for s in SCALES])  # (S, n)
    with np.errstate(divide="ignore"):
        log_eps = np.log(OUTLIER_SHARES)
    log_keep = np.log1p(-OUTLIER_SHARES)
    best = (-np.inf, 0, 0, (0, 0, 0), None)
    for si, s in enumerate(SCALES):
        for dof in OUTLIER_DOFS:
            # per axis and t: (T, n, 3); a lost estimate's log density is the sum over the axes
            axis = np.stack(
                [
                    _log_axis_density(mu, np.sqrt((s * sigma) ** 2 + t**2), lo, hi, dof)
                    for t in OUTLIER_SIGMAS_M
                ]
            )
            lost = (
                axis[:, None, None, :, 0] + axis[None, :, None, :, 1] + axis[None, None, :, :, 2]
            ).reshape(n_t**3, n)
            buffer = np.empty_like(lost)
            for ei in range(OUTLIER_SHARES.size):
                if OUTLIER_SHARES[ei] == 0:
                    # no lost component: every t gives the held likelihood alone, as the first does
                    total = np.full(lost.shape[0], -np.inf)
                    total[0] = held[si].sum()
                else:
                    np.add(lost, log_eps[ei], out=buffer)
                    np.logaddexp(buffer, log_keep[ei] + held[si][None, :], out=buffer)  # (E1)
                    total = buffer.sum(axis=1)
                k = int(np.argmax(total))
                if total[k] > best[0]:
                    best = (float(total[k]), si, ei, np.unravel_index(k, (n_t, n_t, n_t)), dof)
    _, si, ei, ti, dof = best
    p_outlier = float(OUTLIER_SHARES[ei])
    if p_outlier == 0:
        return ErrorModel(sigma_scale=float(SCALES[si]), n_items=int(position_m.shape[0]))
    return ErrorModel(
        sigma_scale=float(SCALES[si]),
        p_outlier=p_outlier,
        outlier_sigma_m=tuple(float(OUTLIER_SIGMAS_M[j]) for j in ti),  # type: ignore[arg-type]
        outlier_dof=dof,
        n_items=int(position_m.shape[0]),
    )


def slot_log_likelihoods(
    position_m: np.ndarray,
    sigma_m: np.ndarray,
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    site_volume_m3: float,
    model: ErrorModel = IDENTITY,
    heard_height_m: float | None = None,
    heard_position: HeardPosition | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``slot_probability.slot_log_likelihoods`` under ``model``: per slot and for "elsewhere",
    ``(1 - eps) L_held + eps L_lost`` (module docstring), times the heard height's ``L_h`` (V2 of
    ``height_evidence``) where the model has a height map and the estimate a heard height, and
    times ``L_u`` (A2 of ``along_track_evidence``) where the model has an along-track map and the
    estimate a heard position with a heading."""
    held = slot_probability.slot_log_likelihoods(
        position_m, model.held_sigma_m(sigma_m), box_min_m, box_max_m, site_volume_m3
    )
    if model.p_outlier <= 0:
        log_l, log_e = held
    else:
        lost = slot_probability.slot_log_likelihoods(
            position_m, model.lost_sigma_m(sigma_m), box_min_m, box_max_m, site_volume_m3, model.outlier_dof
        )
        w_held, w_lost = np.log1p(-model.p_outlier), np.log(model.p_outlier)
        log_l = np.logaddexp(w_held + held[0], w_lost + lost[0])
        log_e = np.logaddexp(w_held + held[1], w_lost + lost[1])
    if model.height is not None and heard_height_m is not None and np.isfinite(heard_height_m):
        slots_h, elsewhere_h = height_evidence.log_likelihood(
            model.height, float(heard_height_m), np.asarray(box_min_m)[:, 2], np.asarray(box_max_m)[:, 2]
        )
        log_l, log_e = log_l + slots_h[None, :], log_e + elsewhere_h
    if (
        model.along is not None
        and heard_position is not None
        and heard_position.track_heading_rad is not None
    ):
        slots_u, elsewhere_u = along_track_evidence.log_likelihood(
            model.along,
            np.array([heard_position.x_m, heard_position.y_m]),
            heard_position.track_heading_rad,
            np.asarray(box_min_m),
            np.asarray(box_max_m),
        )
        log_l, log_e = log_l + slots_u[None, :], log_e + elsewhere_u
    return log_l, log_e
