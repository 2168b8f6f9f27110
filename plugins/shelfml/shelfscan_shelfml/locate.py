"""One tag: search region, candidate hypotheses (slots, or a free search), coarse grid, MAP fits, evidences.

The hypotheses of a tag are the candidate slots (``slots``) and "none of them" (a flat prior over
the search region). Each is searched on the coarse grid of (G1) plus its log prior; the best few
grid points of every hypothesis within ``prune_log_evidence`` of the best are refined by (F2) and
their Laplace evidences (F3) summed (distinct maxima of one hypothesis are alternative lobes).

The phase noise scale ``sigma`` and the evidence fraction ``tau`` are fitted once per tag, on the
free fit, and shared by all its hypotheses so their evidences compare:

    sigma = max(1.4826 median |r_i|, m sigma_min),   tau = min((1 - rho) / (1 + rho), n_dwell / n)      (E1)

with ``rho`` the lag-one correlation of the time-ordered residuals within each group (the
effective sample size of an AR(1) sequence; Bayley & Hammersley 1946) and ``n_dwell`` the number
of (antenna, channel) dwells: multipath bends neighbouring reads alike, and reads within one dwell
share the channel's error.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.special import logsumexp
from shelfscan.localize.api import ItemLayout, NotLocated, SlotBox
from shelfscan.localize.image_paths import front_side, mirrored
from shelfscan.localize.search_region import antenna_aperture, search_region

from .coarse import antenna_tables, separated_peaks, table_score
from .fit import Fit, SurfaceModel, fit_hypothesis
from .params import ShelfmlParams
from .reads import TagReads, time_clusters
from .slots import candidate_slots, slot_hypothesis

NONE_KEY = ""


@dataclass(frozen=True)
class Located:
    epc: str
    position_m: np.ndarray
    cov_m2: np.ndarray
    log_evidence: dict[str, float]  # per slot id; NONE_KEY: in none of them
    best_key: str
    reads_used: int
    sigma_rad: float
    tau: float
    fits: dict[str, Fit] = field(default_factory=dict)


def track_sigma(t_s: np.ndarray, pass_t_s: np.ndarray, pass_xyz_m: np.ndarray, per_m: float) -> float:
    """The reported track's horizontal position uncertainty at the tag's reads (T1).

    Wheel odometry integrates a scale error and a heading drift, so the track is off by an error
    that grows with the distance driven (docs/simulator.md, "Robot"); to first order

        sigma_track = per_m * L(t)                                                                  (T1)

    with ``L(t)`` the path length driven from the start of the pass to the tag's mean read time and
    ``per_m`` the odometry's relative accuracy (a property of the robot, ``odometry_sigma_per_m``).
    No fit of one tag's phases can see this error: it moves every read of the tag alike.
    """
    if per_m <= 0 or pass_t_s.size < 2:
        return 0.0
    step = np.linalg.norm(np.diff(pass_xyz_m[:, :2], axis=0), axis=1)
    driven = np.concatenate([[0.0], np.cumsum(step)])
    return float(per_m * np.interp(float(np.mean(t_s)), pass_t_s, driven))


def evidence_fraction(residual_rad: np.ndarray, reads: TagReads) -> float:
    """``tau`` of (E1)."""
    r = np.asarray(residual_rad, float)
    same = (np.diff(reads.group) == 0) & (np.diff(reads.antenna) == 0)
    den = float(np.sum(r**2))
    rho = 0.0
    if den > 0 and same.any():
        rho = float(np.clip(np.sum((r[:-1] * r[1:])[same]) / den, 0.0, 0.98))
    n_dwell = np.unique(reads.dwell).size
    return float(min((1.0 - rho) / (1.0 + rho), n_dwell / max(reads.n, 1)))


def sandwich_fraction(fit: Fit, tau: float) -> float:
    """(E2): the likelihood temperature at which the Laplace covariance matches the sandwich (F4).

        tau_S = tau tr(C_laplace) / tr(C_sandwich)   (at most tau)                                 (E2)

    so that the evidences of the slot hypotheses count the reads' information no more than the
    scatter of their cluster scores supports (generalised-Bayes tempering; Grunwald & van Ommen 2017).
    """
    if fit.sandwich_m2 is None:
        return tau
    t_lap = float(np.trace(fit.cov_m2))
    t_sw = float(np.trace(fit.sandwich_m2))
    if not (np.isfinite(t_lap) and np.isfinite(t_sw)) or t_sw <= 0 or t_lap <= 0:
        return tau
    return float(min(tau, tau * t_lap / t_sw))


def surface_model(
    reads: TagReads,
    centre_m: np.ndarray,
    points_m: np.ndarray,
    normals: np.ndarray,
    reflections: np.ndarray,
    params: ShelfmlParams,
) -> SurfaceModel:
    """The surfaces worth modelling for this tag: antennas in front, tag region in front, a strong enough image."""
    keep = []
    if points_m.shape[0]:
        ant_front = front_side(reads.xyz_m, points_m, normals).mean(axis=1) > 0.5
        tag_front = front_side(centre_m[None], points_m, normals)[:, 0]
        images = mirrored(reads.xyz_m, points_m, normals)
        d0 = np.linalg.norm(reads.xyz_m - centre_m, axis=1)
        ds = np.linalg.norm(images - centre_m, axis=2)
        amp = np.where(np.isfinite(reflections), np.abs(reflections), 1.0)
        strong = (amp[:, None] * d0[None] / ds).max(axis=1) >= params.max_surface_gain
        keep = np.flatnonzero(ant_front & tag_front & strong)
    if len(keep) == 0:
        return SurfaceModel(np.zeros((0, reads.n, 3)), np.zeros(0, complex), np.zeros(0), np.zeros((0, 3)))
    images = mirrored(reads.xyz_m, points_m[keep], normals[keep])
    r = reflections[keep]
    sigma = np.where(
        np.isfinite(r), np.maximum(np.abs(r), 0.05) / np.sqrt(2.0), params.reflection_prior_sigma
    )
    return SurfaceModel(
        images, np.zeros(keep.size, complex), sigma, normals[keep], params.surface_offset_sigma_m
    )


def _grid(lower: np.ndarray, upper: np.ndarray, step: float) -> np.ndarray:
    axes = [
        np.arange(lo, hi + 0.5 * step, step) if hi > lo else np.array([lo]) for lo, hi in zip(lower, upper)
    ]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


def locate_tag(
    reads: TagReads,
    slots: tuple[SlotBox, ...],
    item: ItemLayout | None,
    surfaces: tuple[np.ndarray, np.ndarray, np.ndarray],
    params: ShelfmlParams,
    track_sigma_m: float = 0.0,
) -> Located | NotLocated:
    """Locate one tag (module docstring); ``track_sigma_m`` is the reported track's horizontal uncertainty
    where the tag was read (``track_sigma``), added to its covariance and to the slots' walls."""
    epc = reads.epc
    m = reads.multiplier
    if reads.usable_reads < params.min_reads:
        if reads.n_raw >= params.min_reads and reads.usable_reads < params.min_reads:
            return NotLocated(
                epc,
                f"only {reads.usable_reads} of {reads.n_raw} reads share a phase group (a calibrated antenna, "
                f"or an uncalibrated channel) with another read of this tag; needs {params.min_reads}: "
                "calibrate the pass (reference tags in layout.json) or read it longer",
            )
        return NotLocated(epc, f"too few reads: {reads.n_raw} (needs at least {params.min_reads})")
    aperture = antenna_aperture(reads.xyz_m, reads.antenna)
    if aperture.extent_m[0] < params.min_aperture_m:
        return NotLocated(
            epc,
            f"the antenna moved only {aperture.extent_m[0]:.3f} m while reading this tag (needs "
            f"{params.min_aperture_m} m): a stationary antenna cannot locate it",
        )
    dims = 3 if aperture.extent_m[1] >= params.min_3d_aperture_m else 2
    region = search_region(
        reads.xyz_m,
        reads.boresight,
        antenna=reads.antenna,
        aperture=aperture,
        dims=dims,
        min_range_m=params.min_range_m,
        max_range_m=params.max_range_m,
        along_margin_m=params.along_margin_m,
        cross_margin_m=params.cross_margin_m,
    )
    step = params.grid_step_m / m
    hyps = []
    if params.use_slots and slots:
        for slot in candidate_slots(
            slots, reads.xyz_m, aperture.axes[0], params.slot_window_margin_m, params.max_range_m
        ):
            hyps.append(
                slot_hypothesis(
                    slot,
                    item,
                    epc,
                    margin_m=params.slot_margin_m,
                    edge_sigma_m=float(np.hypot(params.slot_edge_sigma_m, track_sigma_m)),
                    height_sigma_m=params.height_sigma_m,
                )
            )
    if hyps:
        # "none of them" is searched near the candidate slots only: beyond, the shelf back or the
        # next bay's read window hides the tag
        lo = np.min([h.lower_m for h in hyps], axis=0) - params.none_margin_m
        hi = np.max([h.upper_m for h in hyps], axis=0) + params.none_margin_m
        box_local = region.to_local(np.array(np.meshgrid(*zip(lo, hi))).reshape(3, -1).T)
        new_lo = np.maximum(region.lower_m, box_local.min(axis=0))
        new_hi = np.minimum(region.upper_m, box_local.max(axis=0))
        if np.all(new_hi > new_lo):
            region = dataclasses.replace(region, lower_m=new_lo, upper_m=new_hi)
    corner_local = np.array(np.meshgrid(*zip(region.lower_m, region.upper_m))).reshape(region.dims, -1).T
    corners = [region.to_map(corner_local)]
    for h in hyps:
        corners.append(np.array(np.meshgrid(*zip(h.lower_m, h.upper_m))).reshape(3, -1).T)
    corners_m = np.vstack(corners)
    # the grid sums coherently within stretches of the track only (semi-coherent): the image paths'
    # phase changes slowly along the track, and the direct-path model's peak would follow it
    blocks = (
        time_clusters(reads.t_s, reads.antenna, params.coarse_block_s) * (reads.n_groups + 1) + reads.group
    )
    _, coarse_group = np.unique(blocks, return_inverse=True)
    coarse_reads = dataclasses.replace(reads, group=coarse_group, n_groups=int(coarse_group.max()) + 1)
    tables = antenna_tables(
        coarse_reads,
        corners_m,
        step,
        params.coarse_max_reads,
        pool_cells=2,
        rho_lo_m=params.min_range_m,
        along_reach_m=params.along_margin_m + params.slot_window_margin_m,
    )
    if not tables:
        return NotLocated(epc, "no antenna moved along a line while reading this tag")
    # free search (the "none" hypothesis): pooled tables on a grid twice as coarse, then its best peaks
    free_local = _grid(region.lower_m, region.upper_m, 4.0 * step)
    free_map = region.to_map(free_local)
    free_score = table_score(tables, free_map, pooled=True)
    centre = free_map[int(np.argmax(free_score))]
    surf_arrays = surfaces if params.use_surfaces else (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    smodel = surface_model(reads, centre, *surf_arrays, params)
    sigma0 = m * params.min_phase_sigma_rad
    common = dict(robust_scale=params.robust_scale, delta_sigma_m=params.chip_delay_sigma_m)
    best_free: Fit | None = None
    for idx in separated_peaks(free_local, free_score, 2, 0.04):
        f = fit_hypothesis(
            reads,
            smodel,
            region.origin_m,
            region.axes,
            free_local[idx],
            None,
            sigma_rad=sigma0,
            tau=1.0,
            **common,
        )
        if best_free is None or f.neg_log_post < best_free.neg_log_post:
            best_free = f
    assert best_free is not None
    r = best_free.residual_rad * np.sqrt(reads.weight)
    sigma = max(1.4826 * float(np.median(np.abs(r))), sigma0)
    tau = evidence_fraction(r / sigma, reads)
    clusters = time_clusters(reads.t_s, reads.antenna, params.cluster_s)
    probe = fit_hypothesis(
        reads,
        smodel,
        region.origin_m,
        region.axes,
        best_free.x,
        None,
        sigma_rad=sigma,
        tau=tau,
        clusters=clusters,
        max_nfev=20,
        **common,
    )
    tau = min(tau, sandwich_fraction(probe, tau))
    volume = float(np.prod(region.upper_m - region.lower_m))
    unresolved_span = 2.0 * params.cross_margin_m if dims == 2 else 1.0
    free = fit_hypothesis(
        reads,
        smodel,
        region.origin_m,
        region.axes,
        best_free.x,
        None,
        sigma_rad=sigma,
        tau=tau,
        log_prior_norm=-np.log(volume * unresolved_span),
        clusters=clusters,
        **common,
    )
    log_z: dict[str, float] = {NONE_KEY: free.log_evidence}
    fits: dict[str, Fit] = {NONE_KEY: free}
    if hyps:
        n_coarse = sum(
            min(np.sum(reads.antenna == a), params.coarse_max_reads) for a in np.unique(reads.antenna)
        )
        kappa = tau / sigma**2 * reads.n / max(n_coarse, 1)
        coarse = []
        for h in hyps:
            pts = _grid(h.lower_m, h.upper_m, step)
            score = kappa * table_score(tables, pts, pooled=False) - 0.5 * _prior_sq(h.prior, pts)
            coarse.append((h, pts, score))
        best_coarse = max(float(s.max()) for _, _, s in coarse)
        pruned: dict[str, float] = {}
        eye = np.eye(3)
        for h, pts, score in coarse:
            if float(score.max()) < best_coarse - params.prune_log_evidence:
                pruned[h.slot_id] = float(score.max()) - best_coarse
                continue
            zs = []
            best_h: Fit | None = None
            for idx in separated_peaks(pts, score, params.peaks_per_hypothesis, 0.03):
                f = fit_hypothesis(
                    reads,
                    smodel,
                    np.zeros(3),
                    eye,
                    pts[idx],
                    h.prior,
                    sigma_rad=sigma,
                    tau=tau,
                    log_prior_norm=h.prior.log_norm(),
                    clusters=clusters,
                    **common,
                )
                if not np.isfinite(f.log_evidence):
                    continue
                if best_h is not None and np.linalg.norm(f.position_m - best_h.position_m) < 0.01:
                    continue  # the same maximum reached twice
                zs.append(f.log_evidence)
                if best_h is None or f.log_evidence > best_h.log_evidence:
                    best_h = f
            if best_h is not None:
                log_z[h.slot_id] = float(logsumexp(zs))
                fits[h.slot_id] = best_h
        log_z[NONE_KEY] += _outside_log_fraction(free, hyps, volume * unresolved_span)
        refined = [v for k, v in log_z.items() if k != NONE_KEY]
        if refined:
            # a pruned slot keeps its grid deficit below the best refined one as its (tiny) evidence
            for slot_id, deficit in pruned.items():
                log_z[slot_id] = max(refined) + deficit
    keys = [k for k in log_z if k in fits]
    lz = np.array([log_z[k] for k in keys])
    post = np.exp(lz - logsumexp(lz))
    best_key = keys[int(np.argmax(lz))]
    best = fits[best_key]
    cov = np.zeros((3, 3))
    for k, w in zip(keys, post):
        dmu = fits[k].position_m - best.position_m
        cov += w * (_finite_cov(fits[k].reported_cov_m2) + np.outer(dmu, dmu))
    cov[:2, :2] += track_sigma_m**2 * np.eye(2)
    if best_key == NONE_KEY and region.unresolved_axis is not None:
        cov = cov + params.unresolved_sigma_m**2 * np.outer(region.unresolved_axis, region.unresolved_axis)
    if not np.all(np.isfinite(cov)) or not np.all(np.isfinite(best.position_m)):
        return NotLocated(epc, "the phases do not determine the position (singular fit)")
    local = region.to_local(best.position_m)[0]
    if best_key == NONE_KEY and not (
        np.all(local >= region.lower_m - 0.05) and np.all(local <= region.upper_m + 0.05)
    ):
        return NotLocated(epc, "the best fit left the search region (no consistent position)")
    return Located(epc, best.position_m, cov, log_z, best_key, reads.n, sigma, tau, fits)


def _outside_log_fraction(free: Fit, hyps: list, volume_m3: float) -> float:
    """ "None of them" has its flat prior outside the candidate slots' boxes only (N1):

        log Z_none = log Z_flat + log P(outside | fit) + log(V / (V - sum_h V_h))                   (N1)

    with ``P(outside | fit)`` the free fit's Gaussian mass outside every box (per-axis normal
    integrals, boxes taken as disjoint) and ``V_h`` the boxes' volumes inside the search volume ``V``.
    """
    from scipy.special import ndtr

    mu = free.position_m
    sig = np.sqrt(np.clip(np.diag(_finite_cov(free.reported_cov_m2)), 1e-12, None))
    inside = 0.0
    v_slots = 0.0
    for h in hyps:
        lo, hi = h.prior.lower_m, h.prior.upper_m
        inside += float(np.prod(ndtr((hi - mu) / sig) - ndtr((lo - mu) / sig)))
        v_slots += float(np.prod(hi - lo))
    outside = max(1.0 - inside, 1e-300)
    rest = max(volume_m3 - v_slots, 1e-3 * volume_m3)
    return float(np.log(outside) + np.log(volume_m3 / rest))


def _prior_sq(prior, pts: np.ndarray) -> np.ndarray:
    below = np.maximum(prior.lower_m - pts, 0.0) / prior.edge_sigma_m
    above = np.maximum(pts - prior.upper_m, 0.0) / prior.edge_sigma_m
    r = below + above
    if prior.has_height:
        r[:, 2] = (pts[:, 2] - prior.height_mean_m) / prior.height_sigma_m
    return np.sum(r**2, axis=1)


def _finite_cov(c: np.ndarray) -> np.ndarray:
    return c if np.all(np.isfinite(c)) else np.diag(np.full(3, 1.0))


def peak_coherence(reads: TagReads, params: ShelfmlParams) -> float:
    """The best normalised (G1) over the tag's free search region (0 where it cannot be searched).

    Used to decide the pi ambiguity: with flips, single phases are incoherent (near 0) while doubled
    ones are not; without, doubling the phases quadruples the noise variance, so the doubled
    coherence is lower (about the fourth power of the single one for small noise).
    """
    if reads.usable_reads < params.min_reads:
        return 0.0
    aperture = antenna_aperture(reads.xyz_m, reads.antenna)
    if aperture.extent_m[0] < params.min_aperture_m:
        return 0.0
    dims = 3 if aperture.extent_m[1] >= params.min_3d_aperture_m else 2
    region = search_region(
        reads.xyz_m,
        reads.boresight,
        antenna=reads.antenna,
        aperture=aperture,
        dims=dims,
        min_range_m=params.min_range_m,
        max_range_m=params.max_range_m,
        along_margin_m=params.along_margin_m,
        cross_margin_m=params.cross_margin_m,
    )
    corner_local = np.array(np.meshgrid(*zip(region.lower_m, region.upper_m))).reshape(region.dims, -1).T
    step = params.grid_step_m / reads.multiplier
    tables = antenna_tables(
        reads,
        region.to_map(corner_local),
        step,
        params.coarse_max_reads,
        2,
        rho_lo_m=params.min_range_m,
        along_reach_m=params.along_margin_m,
    )
    if not tables:
        return 0.0
    pts = region.to_map(_grid(region.lower_m, region.upper_m, 4.0 * step))
    total = sum(
        float(reads.weight[np.isin(np.arange(reads.n), np.flatnonzero(reads.antenna == a))].sum())
        for a in np.unique(reads.antenna)
    )
    return float(table_score(tables, pts, pooled=True).max() / max(total, 1e-12))
