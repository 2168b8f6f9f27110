"""One tag: from its read groups to a position, a per-axis sigma and a quality flag."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from shelfscan.localize.api import (
    NotLocated,
    PassCalibration,
    Quality,
    ReadGroup,
    Surface,
    Sweep,
    TagEstimate,
)
from shelfscan.localize.phase import channel_keys, coherence_groups, group_starts
from shelfscan.localize.search_region import (
    SearchRegion,
    antenna_aperture,
    clip_behind_planes,
    search_region,
)
from shelfscan.localize.uncertainty import sigma_of

from .likelihood import aggregate_reads, hologram_likelihood
from .params import HologramParams
from .peak import peak_covariance_m2, stencil_hessian
from .search import coarse_to_fine
from .segments import segments_from_lines, segments_from_sweeps, tabulated_objective

#: the core's sweeps must hold this share of a tag's reads to serve the coarse level
MIN_SEGMENT_COVERAGE = 0.9


@dataclass(frozen=True)
class TagReads:
    """A tag's usable reads from all its groups, with the hologram group (reader, antenna, channel) of each."""

    antenna_xyz_m: np.ndarray
    frequency_hz: np.ndarray
    phase_rad: np.ndarray
    group_key: np.ndarray
    #: which of the tag's read groups (reader antenna) each read came from
    antenna: np.ndarray
    t_s: np.ndarray
    #: (antenna_port, reader_id) of each source group
    antenna_key: tuple[tuple[int, str | None], ...]
    boresight: np.ndarray | None
    #: 2: (H2) sums doubled phases (the reader's pi ambiguity, ``likelihood.aggregate_reads``)
    multiplier: int = 1

    def take(self, keep: np.ndarray) -> TagReads:
        return TagReads(
            self.antenna_xyz_m[keep],
            self.frequency_hz[keep],
            self.phase_rad[keep],
            self.group_key[keep],
            self.antenna[keep],
            self.t_s[keep],
            self.antenna_key,
            self.boresight,
            self.multiplier,
        )

    @property
    def n(self) -> int:
        return int(self.phase_rad.shape[0])


def gather_reads(
    groups: Sequence[ReadGroup],
    multiplier: int = 1,
    calibration: PassCalibration | None = None,
    block_s: float = 2.0,
) -> TagReads:
    """Stack the groups' reads, one hologram group per (reader antenna, channel).

    Ingest guarantees finite phases, positions and positive carriers (``PassData``): no filter here.
    ``multiplier`` 2 makes (H2) sum doubled phases (``likelihood.aggregate_reads``). With a
    ``calibration`` (the core's pass calibration, known mod ``2 pi / multiplier`` or finer) a read
    whose cell it calibrated has the reader's offset removed, and the calibrated reads of one
    antenna form one group per ``block_s`` of time across every channel (the offset left is the
    tag's own, one per antenna: ``PassCalibration``); reads of cells it did not calibrate keep
    their channel's group.
    """
    if not groups:
        empty = np.zeros(0)
        none = np.zeros(0, dtype=np.int64)
        return TagReads(np.zeros((0, 3)), empty, empty, none, none, empty, (), None)
    xyz = np.concatenate([g.antenna_xyz_m for g in groups]).reshape(-1, 3)
    f = np.concatenate([g.frequency_hz for g in groups])
    phase = np.concatenate([g.phase_rad for g in groups])
    source = np.concatenate([np.full(g.n, i) for i, g in enumerate(groups)])
    t_s = np.concatenate([g.t_s for g in groups])
    bore = np.concatenate([g.boresight_xyz for g in groups]).reshape(-1, 3)
    channel = channel_keys(f)
    if calibration is not None:
        offset = np.concatenate([calibration.offsets_for(g)[0] for g in groups])
        known = np.isfinite(offset)
        phase = np.where(known, phase - np.nan_to_num(offset), phase)
        block = np.floor((t_s - t_s.min()) / block_s).astype(np.int64)
        key, _ = coherence_groups(source, np.where(known, -1, channel), np.where(known, block, -1))
    else:
        key, _ = coherence_groups(source, channel)
    bore_ok = bore[np.isfinite(bore).all(axis=1)]  # boresights may be unknown (NaN)
    boresight = None
    if bore_ok.shape[0]:
        mean = bore_ok.mean(axis=0)
        norm = np.linalg.norm(mean)
        boresight = mean / norm if norm > 1e-6 else None
    antenna_key = tuple((g.antenna_port, g.reader_id) for g in groups)
    return TagReads(xyz, f, phase, key, source, t_s, antenna_key, boresight, multiplier)


def drop_single_read_groups(reads: TagReads) -> TagReads:
    """A group with one read has no phase difference to compare: (H2) is 1 everywhere."""
    counts = np.bincount(reads.group_key) if reads.n else np.zeros(0, dtype=int)
    keep = counts[reads.group_key] >= 2 if reads.n else np.zeros(0, dtype=bool)
    return reads.take(keep)


def even_subset(n_rows: int, max_rows: int) -> np.ndarray:
    """Indices of at most ``max_rows`` rows spread evenly over ``n_rows`` (rows stay in group order)."""
    if n_rows <= max_rows:
        return np.arange(n_rows)
    return np.unique(np.linspace(0, n_rows - 1, max_rows).round().astype(int))


def _coarse_likelihood(
    reads: TagReads, max_rows: int, max_elements: int
) -> Callable[[np.ndarray], np.ndarray]:
    """(H3) from at most ``max_rows`` merged rows of ``reads``, in single precision: for coarse levels."""
    starts, xyz, k, phasor, count = aggregate_reads(
        reads.group_key, reads.antenna_xyz_m, reads.frequency_hz, reads.phase_rad, reads.multiplier
    )
    row_group = np.repeat(np.arange(starts.shape[0]), np.diff(np.r_[starts, xyz.shape[0]]))
    sub = even_subset(xyz.shape[0], max_rows)
    sub_starts = group_starts(row_group[sub])
    total = int(count[sub].sum())
    return lambda points_m: hologram_likelihood(
        points_m, xyz[sub], k[sub], phasor[sub], sub_starts, total, max_elements, single_precision=True
    )


def locate_tag(
    epc: str,
    groups: Sequence[ReadGroup],
    params: HologramParams,
    sweeps: Sequence[Sweep] = (),
    clock: Callable[[], float] = time.monotonic,
    multiplier: int = 1,
    calibration: PassCalibration | None = None,
    shelf_backs: Sequence[Surface] = (),
) -> TagEstimate | NotLocated:
    """Locate one tag by a coarse-to-fine search of the hologram likelihood (``likelihood`` H3).

    ``sweeps`` (the pass's straight runs, from the core) speed up the coarse level of a 3D search
    (``segments``); without them each antenna's reads count as one run if they lie on a line.
    ``multiplier`` 2 sums doubled phases, for a reader with the pi ambiguity (``plugin``);
    ``calibration`` makes the calibrated reads coherent across channels (``gather_reads``);
    the depth search stops at the nearest of ``shelf_backs`` it looks through
    (``search_region.clip_behind_planes``).
    """
    started = clock()
    reads = gather_reads(groups, multiplier, calibration, params.calibrated_block_s)
    if reads.n < params.min_reads:
        return NotLocated(epc, f"only {reads.n} reads; the hologram needs at least {params.min_reads}")
    usable = drop_single_read_groups(reads)
    if usable.n < params.min_reads:
        return NotLocated(
            epc,
            f"{reads.n} reads but only {usable.n} share an antenna and channel with another read: the unknown "
            f"per-channel phase offset cancels only between reads of one channel (need {params.min_reads})",
        )
    aperture = antenna_aperture(usable.antenna_xyz_m, usable.antenna)
    if aperture.extent_m[0] < params.min_aperture_m:
        return NotLocated(
            epc,
            f"the antenna moved only {aperture.extent_m[0]:.3f} m while reading this tag; phase-based localization "
            f"needs a moving antenna (min_aperture_m = {params.min_aperture_m} m)",
        )
    if params.dims == "auto":
        dims = 3 if aperture.extent_m[1] >= params.min_3d_aperture_m else 2
    else:
        dims = 3 if params.dims == "3d" else 2
    region = search_region(
        usable.antenna_xyz_m,
        usable.boresight,
        antenna=usable.antenna,
        aperture=aperture,
        dims=dims,
        min_range_m=params.min_range_m,
        max_range_m=params.max_range_m,
        along_margin_m=params.along_margin_m,
        cross_margin_m=params.cross_margin_m,
    )
    if shelf_backs:
        region = clip_behind_planes(region, shelf_backs, margin_m=params.back_margin_m)
    coarse_step_m = params.coarse_step_3d_m if dims == 3 else params.coarse_step_m
    # the peak is narrowest along the track, far wider across it (depth resolution is poor)
    grid_step_m = np.full(dims, coarse_step_m * params.cross_step_factor)
    grid_step_m[0] = coarse_step_m
    starts, xyz, k, phasor, count = aggregate_reads(
        usable.group_key, usable.antenna_xyz_m, usable.frequency_hz, usable.phase_rad, usable.multiplier
    )
    n_reads = int(count.sum())
    n_groups = int(starts.shape[0])

    def objective(coords: np.ndarray, single_precision: bool = True) -> np.ndarray:
        # single precision moves the peak by micrometres (likelihood docstring); the Hessian's
        # small differences need double
        return hologram_likelihood(
            region.to_map(coords),
            xyz,
            k,
            phasor,
            starts,
            n_reads,
            params.max_chunk_elements,
            single_precision=single_precision,
        )

    def objective_double(coords: np.ndarray) -> np.ndarray:
        return objective(coords, single_precision=False)

    all_rows = _coarse_likelihood(usable, params.coarse_max_reads, params.max_chunk_elements)

    def coarse_objective(coords: np.ndarray) -> np.ndarray:
        return all_rows(region.to_map(coords))

    if dims == 3:
        segments = segments_from_sweeps(usable.t_s, usable.antenna_key, usable.antenna, sweeps)
        covered = np.any([seg.reads for seg in segments], axis=0) if segments else np.zeros(usable.n, bool)
        if covered.mean() < MIN_SEGMENT_COVERAGE:
            segments = segments_from_lines(usable.antenna_xyz_m, usable.antenna, params.line_tolerance_m)
        if segments:
            per_segment = [
                _coarse_likelihood(
                    usable.take(seg.reads),
                    max(64, params.coarse_max_reads // len(segments)),
                    params.max_chunk_elements,
                )
                for seg in segments
            ]
            shares = np.array([seg.reads.sum() for seg in segments], dtype=float)
            coarse_objective = tabulated_objective(
                region,
                coarse_step_m,
                segments,
                shares / shares.sum(),
                lambda i, points_m: per_segment[i](points_m),
            )

    result = coarse_to_fine(
        objective,
        region.lower_m,
        region.upper_m,
        coarse_step_m=grid_step_m,
        fine_step_m=params.fine_step_m,
        refine_factor=params.refine_factor,
        n_peaks=params.peaks_refined,
        deadline_s=started + params.tag_time_budget_s,
        keep_ratio=params.rival_ratio,
        clock=clock,
        coarse_objective=coarse_objective,
    )
    best = result.peaks_m[0]
    peak_value = float(objective_double(best[None, :])[0])
    cov_local = peak_covariance_m2(
        stencil_hessian(objective_double, best, params.curvature_step_m), peak_value, n_reads, n_groups
    )
    proper_peak = cov_local is not None
    if cov_local is None:
        # no usable curvature: all we know is the box
        cov_local = np.diag(((region.upper_m - region.lower_m) ** 2) / 12.0)
    # the grid's own resolution, uniform over one cell
    cov_local = cov_local + np.diag(result.step_m**2 / 12.0)
    cov_map = region.axes.T @ cov_local @ region.axes
    if region.unresolved_axis is not None:
        cov_map = cov_map + params.unresolved_sigma_m**2 * np.outer(
            region.unresolved_axis, region.unresolved_axis
        )
    sigma_m = sigma_of(cov_map)
    quality = _quality(
        region,
        result.peaks_m,
        result.values,
        best,
        peak_value,
        cov_local,
        proper_peak,
        result.budget_hit,
        grid_step_m,
    )
    return TagEstimate(
        epc=epc,
        position_m=region.to_map(best)[0],
        sigma_m=sigma_m,
        quality=quality,
        reads_used=n_reads,
        covariance_m2=cov_map,
    )


def _quality(
    region: SearchRegion,
    peaks: np.ndarray,
    values: np.ndarray,
    best: np.ndarray,
    peak_value: float,
    cov_local: np.ndarray,
    proper_peak: bool,
    budget_hit: bool,
    coarse_step_m: np.ndarray,
) -> Quality:
    """good / fair / poor from the peak's coherence, sharpness, place in the box, and rivals."""
    on_edge = bool(np.any((best - region.lower_m < coarse_step_m) | (region.upper_m - best < coarse_step_m)))
    # a rival peak: another refined maximum well outside the best one's lobe
    far = np.linalg.norm(peaks - best, axis=1) > 3 * coarse_step_m.max()
    rival = float(values[far].max() / peak_value) if far.any() and peak_value > 0 else 0.0
    worst_sigma_m = float(np.sqrt(np.max(np.diag(cov_local))))
    if not proper_peak or on_edge or peak_value < 0.3 or rival >= 0.95:
        return "poor"
    if peak_value >= 0.7 and worst_sigma_m <= 0.05 and rival < 0.8 and not budget_hit:
        return "good"
    return "fair"
