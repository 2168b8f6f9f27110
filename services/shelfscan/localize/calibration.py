"""The reader's phase offsets of one pass, per (reader, antenna, channel), with their uncertainty.

A read ``i`` of tag ``s`` through antenna ``a`` (a reader and a port) on carrier ``f_i`` reports
(formats.md section 1; the simulator's model, docs/simulator.md "What a read reports")::

    phi_i = (k_i d_i + theta_R(a, c_i) + theta_T(s, a) + n_i + pi b_i) mod 2 pi,  k_i = 4 pi f_i / c   (1)

with ``b_i`` in {0, 1} the Impinj pi ambiguity. Multiplying by ``m = 2`` removes it at twice the
noise (``2 pi b = 0 mod 2 pi``), so everything here works on ``m phi`` for ``m`` in {1, 2}; with
``m = 2`` the offsets come out mod pi (``PassCalibration.modulus_rad``). ``theta_T`` is kept per
(tag, antenna): a tag's polarisation angle to each antenna adds its own constant. Removing the path
phase of a tag at a known (or estimated) position ``p_s`` leaves

    z_i = m phi_i - m k_i |p_s - a_i| = psi_{c_i} + beta_{s,a} + e_i  (mod 2 pi)                    (2)

with ``psi_c = m theta_R(c)`` per cell (reader, antenna, carrier) and ``beta = m theta_T`` a
nuisance per (tag, antenna). (2) fixes ``psi`` up to one constant per antenna (the gauge; harmless,
since every consumer keeps one unknown phase per tag and antenna). For von Mises errors its maximum
likelihood solution maximises ``sum_i w_i cos(z_i - psi_{c_i} - beta_{s,a})``, solved by alternating
weighted circular means (block coordinate ascent; ours)::

    psi_c    <- arg sum_{i in c} w_i exp(j (z_i - beta_{s_i}))                                      (3)
    beta_s   <- arg sum_{i in s} w_i exp(j (z_i - psi_{c_i}))                                       (4)

For reference tags the path phase ``m k_i |p_s - a_i|`` of (2) is the model (R1) of
:mod:`shelfscan.localize.reference_paths`: the direct path plus the image paths through the
layout's surveyed shelf backs, and the track's drift, fitted with the offsets
(:func:`fit_reference_paths`).

Sources of (2): the layout's reference tags at their surveyed positions (``reference_tags``), a
reference tag that moved since the survey being found by its leave-one-out residual and left out;
else the pass's own well-read tags at estimated positions (``self``: a bundle adjustment that
alternates (3)/(4) with the tags' positions, see :func:`self_calibration`). A reader's last good
calibration is the prior of the next pass (:func:`combine_with_prior`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shelfscan.localize.api import PassCalibration, PassData, ReadGroup, Surface, Sweep
from shelfscan.localize.phase import (
    grouped_likelihood,
    round_trip_k_rad_m,
    wrap_rad,
)
from shelfscan.localize.reference_paths import (
    DriftBasis,
    ReadsByTag,
    drift_basis,
    fit_drift,
    fit_reflections,
    image_gains,
    multipath_rad,
    surveyed_planes,
    tag_planes,
)
from shelfscan.localize.search_region import search_region
from shelfscan.localize.track_correction import (
    TRACK_SEARCH,
    TrackCorrection,
    calibration_track,
    corrected_groups,
    fit_track,
    robot_legs,
    sightings_of,
)

TWO_PI = 2.0 * np.pi


class CalibrationParams(BaseModel):
    """How the core calibrates a pass; the defaults are what the runner uses."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    pi_ambiguity: Literal["auto", "on", "off"] = Field(
        "auto", description="work on doubled phases: on, off, or when the pass shows pi jumps"
    )
    pi_jump_fraction: float = Field(
        0.05,
        gt=0,
        lt=1,
        description="share of same-cell consecutive reads jumping by more than 2 rad above which "
        "the pass is taken to have the pi ambiguity",
    )
    knee_dbm: float = Field(-70.0, description="RSSI at which the phase variance doubles (read weights)")
    iterations: int = Field(30, ge=1, le=500, description="rounds of the alternating means (3)/(4)")
    min_reference_reads: int = Field(
        10, ge=1, description="fewest reference-tag reads an antenna needs to be calibrated"
    )
    outlier_factor: float = Field(
        1.5,
        gt=1,
        description="a reference tag is an outlier when its leave-one-out RMS residual exceeds this "
        "multiple of the median one and the median by outlier_mads MADs",
    )
    outlier_mads: float = Field(5.0, gt=0)
    loo_max_groups: int = Field(
        40, ge=2, description="most leave-out fits (tags are left out in groups above this many)"
    )
    self_max_tags: int = Field(24, ge=2, description="most tags self-calibration uses")
    self_min_cells: int = Field(8, ge=2, description="fewest distinct cells a calibrating tag has read")
    self_min_tags_per_cell: int = Field(2, ge=1, description="fewest calibrating tags a cell needs")
    self_rounds: int = Field(3, ge=1, le=20, description="bundle-adjustment rounds")
    coarse_step_m: float = Field(0.04, gt=0, description="grid step of the coarse tag search")
    coarse_max_reads: int = Field(
        200, ge=10, description="reads per source the coarse search uses (evenly spread in time)"
    )
    refine_max_reads: int = Field(
        2000, ge=10, description="reads per source each refinement uses (evenly spread in time)"
    )
    refine_half_width_m: float = Field(0.2, gt=0, description="half width of each round's local search")
    refine_step_m: float = Field(0.01, gt=0)
    min_range_m: float = Field(0.2, ge=0, description="nearest tag distance from the trajectory searched")
    max_range_m: float = Field(2.5, gt=0, description="farthest tag distance from the trajectory searched")
    along_margin_m: float = Field(0.5, ge=0)
    cross_margin_m: float = Field(0.5, ge=0)
    smooth_over_frequency: bool = Field(
        True,
        description="shrink each antenna's offsets toward its cable line (smooth_over_frequency); with "
        "the shelf-back and drift model on the reference tags it lowers the aisle's P90 cell error "
        "(0.37 -> 0.29 rad on development seeds)",
    )
    smooth_min_channels: int = Field(
        8, ge=3, description="fewest calibrated carriers an antenna needs for it"
    )
    max_cable_delay_s: float = Field(1e-6, gt=0, description="cable delays searched: +- this")
    prior_drift_rad: float = Field(
        0.1, ge=0, description="one-sigma drift of an offset between passes (added to the prior's sigma)"
    )
    jump_min_rad: float = Field(
        0.5, gt=0, description="median gauge-free change of an antenna's offsets that is a jump"
    )
    jump_sigmas: float = Field(4.0, gt=0, description="... and how many combined sigmas it must exceed")
    model_surfaces: tuple[str, ...] = Field(
        ("shelf_back",),
        description="kinds of the layout's surveyed planes whose image paths the reference-tag fit "
        "models (R1); the shelf back behind the tags bends their phase most, and modelling the floor "
        "and the opposite rack as well was worse on the development passes (docs/accuracy.md)",
    )
    reflection_prior_sigma: float = Field(
        0.3, gt=0, description="prior sigma of each tag's fitted reflection around the surveyed one"
    )
    solve_drift: bool = Field(True, description="solve the track's drift u(t) with the offsets (R1)")
    drift_knot_s: float = Field(3.0, gt=0, description="spacing of the drift's knots in time")
    drift_size_sigma_m: float = Field(0.1, gt=0, description="prior sigma of the drift at a knot")
    drift_bend_sigma_m: float = Field(
        0.02, gt=0, description="prior sigma of the drift's second difference between knots"
    )
    path_rounds: int = Field(6, ge=1, le=50, description="rounds of offsets / reflections / drift")
    correct_track: bool = Field(
        True,
        description="measure metres of odometry drift on the reference tags and correct the track "
        "every localizer sees where that fits the reference tags better "
        "(shelfscan.localize.track_correction)",
    )
    track_min_gain: float = Field(
        0.1,
        ge=0,
        lt=1,
        description="share by which the corrected track's fit must lower the reference reads' median "
        "phase residual to be kept (the correction is measured on those reads, so a bare 'lower' "
        "favours it: on aisle seed 8 a 3 % gain came with offsets 0.5 rad off)",
    )
    track_knot_s: float = Field(60.0, gt=0, description="spacing of the heading error's knots in time")
    track_rate_sigma_rad_s: float = Field(
        1e-3, gt=0, description="prior sigma of the heading error's rate (a gyro's bias)"
    )


# ---------------------------------------------------------------------------------------------
# reads as flat arrays


@dataclass(frozen=True)
class FlatReads:
    """Reads of many groups as flat arrays.

    ``antenna`` indexes ``antennas`` ((reader key, port) pairs), ``cell`` indexes ``cells``
    ((antenna index, carrier in kHz) rows), ``source`` indexes ``sources`` ((EPC, antenna index)).
    """

    epc: np.ndarray
    antenna: np.ndarray
    cell: np.ndarray
    source: np.ndarray
    xyz_m: np.ndarray
    phase_rad: np.ndarray
    k_rad_m: np.ndarray
    w: np.ndarray
    t_s: np.ndarray
    antennas: tuple[tuple[str, int], ...]
    cells: np.ndarray
    sources: tuple[tuple[str, int], ...]

    @property
    def n(self) -> int:
        return int(self.phase_rad.size)

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])


def read_weight(rssi_dbm: np.ndarray, knee_dbm: float) -> np.ndarray:
    """``w = 1 / (1 + 10^((P_knee - P_rx)/10))``: inverse relative phase variance.

    The phase variance of a read grows as 1/SNR, doubling at ``P_knee`` (docs/simulator.md,
    "Noise"); an unknown RSSI weighs 1.
    """
    r = np.asarray(rssi_dbm, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        w = 1.0 / (1.0 + 10.0 ** ((knee_dbm - r) / 10.0))
    return np.where(np.isfinite(w), w, 1.0)


def frequency_key_khz(frequency_hz: np.ndarray) -> np.ndarray:
    """Carriers told apart to 1 kHz (``channel_index`` may be absent)."""
    return np.rint(np.asarray(frequency_hz, dtype=np.float64) / 1e3).astype(np.int64)


def flatten_groups(groups: Sequence[ReadGroup], knee_dbm: float = -70.0) -> FlatReads:
    """Concatenate ``groups`` into :class:`FlatReads` with pass-wide antenna, cell and source indices."""
    parts = [g for g in groups if g.n > 0]
    antennas = tuple(sorted({(g.reader_id or "", g.antenna_port) for g in parts}))
    ant_of = {a: i for i, a in enumerate(antennas)}
    sources = tuple(sorted({(g.epc, ant_of[(g.reader_id or "", g.antenna_port)]) for g in parts}))
    src_of = {s: i for i, s in enumerate(sources)}
    if not parts:
        zi, zf = np.zeros(0, np.int64), np.zeros(0)
        return FlatReads(
            np.zeros(0, object),
            zi,
            zi,
            zi,
            np.zeros((0, 3)),
            zf,
            zf,
            zf,
            zf,
            (),
            np.zeros((0, 2), np.int64),
            (),
        )
    ant = np.concatenate([np.full(g.n, ant_of[(g.reader_id or "", g.antenna_port)]) for g in parts])
    src = np.concatenate(
        [np.full(g.n, src_of[(g.epc, ant_of[(g.reader_id or "", g.antenna_port)])]) for g in parts]
    )
    f_hz = np.concatenate([g.frequency_hz for g in parts]).astype(np.float64)
    pairs = np.column_stack([ant, frequency_key_khz(f_hz)])
    cells, cell = np.unique(pairs, axis=0, return_inverse=True)
    return FlatReads(
        epc=np.concatenate([np.full(g.n, g.epc, dtype=object) for g in parts]),
        antenna=ant.astype(np.int64),
        cell=cell.reshape(-1).astype(np.int64),
        source=src.astype(np.int64),
        xyz_m=np.vstack([g.antenna_xyz_m for g in parts]).astype(np.float64),
        phase_rad=np.concatenate([g.phase_rad for g in parts]).astype(np.float64),
        k_rad_m=round_trip_k_rad_m(f_hz),
        w=read_weight(np.concatenate([g.rssi_dbm for g in parts]), knee_dbm),
        t_s=np.concatenate([g.t_s for g in parts]).astype(np.float64),
        antennas=antennas,
        cells=cells.astype(np.int64),
        sources=sources,
    )


def pi_jump_fraction(reads: FlatReads, max_gap_s: float = 0.5) -> float:
    """Share of consecutive reads of one source in one cell (within ``max_gap_s``) whose phase jumps > 2 rad.

    Within one channel dwell the antenna moves millimetres between two reads of a tag, so a jump
    of more than 2 rad is a pi flip of (1) (ours).
    """
    if reads.n < 2:
        return 0.0
    order = np.lexsort((reads.t_s, reads.cell, reads.source))
    s, c, t, ph = reads.source[order], reads.cell[order], reads.t_s[order], reads.phase_rad[order]
    same = (np.diff(s) == 0) & (np.diff(c) == 0) & (np.diff(t) < max_gap_s)
    if not same.any():
        return 0.0
    return float(np.mean(np.abs(wrap_rad(np.diff(ph)))[same] > 2.0))


def path_corrected_rad(reads: FlatReads, position_m: np.ndarray, multiplier: int) -> np.ndarray:
    """``z_i`` of (2): ``m phi_i - m k_i |p_{s_i} - a_i|``, ``position_m`` one row per read."""
    d_m = np.linalg.norm(reads.xyz_m - position_m, axis=1)
    return multiplier * (reads.phase_rad - reads.k_rad_m * d_m)


# ---------------------------------------------------------------------------------------------
# the solver of (2)


@dataclass(frozen=True)
class CellFit:
    """The solution of (2) on ``m``-multiplied phases.

    ``psi_rad`` per cell (NaN where no read), ``sigma_rad`` its one-sigma, ``residual_rad`` the
    RMS wrapped residual of the cell's reads, ``n_sources`` how many sources saw it; ``beta_rad``
    per source; ``source_rms_rad`` the RMS residual of each source's reads.
    """

    psi_rad: np.ndarray
    sigma_rad: np.ndarray
    residual_rad: np.ndarray
    n_sources: np.ndarray
    beta_rad: np.ndarray
    source_rms_rad: np.ndarray


def _circular_sum(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(index, values.real, n) + 1j * np.bincount(index, values.imag, n)


def solve_cell_offsets(
    z_rad: np.ndarray,
    w: np.ndarray,
    cell: np.ndarray,
    source: np.ndarray,
    n_cells: int,
    n_sources: int,
    *,
    fixed_psi_rad: np.ndarray | None = None,
    iterations: int = 30,
) -> CellFit:
    """Solve (2) by the alternating circular means (3)/(4).

    Parameters
    ----------
    z_rad, w, cell, source : (n,) arrays
        Path-corrected phases, weights, cell index (< n_cells) and source index (< n_sources).
    fixed_psi_rad : (n_cells,) float, optional
        Finite entries are held (cells calibrated already), NaN entries are solved for.

    Notes
    -----
    The start is greedy (ours): sources in order of read count, each aligned (4) to the cells known
    so far and then setting (3) the cells it brings, so that sources sharing no cell with the first
    still start consistent with it through a chain of shared cells. The one-sigma of ``psi_c``
    (ours) adds the read noise and the scatter between sources (multipath bends each tag's phase
    its own way): ``sigma_c^2 = s_read^2 / n_c + s_src^2 / N_c``, with ``s_read^2`` the weighted
    mean square residual of the cell's antenna, ``s_src^2`` the antenna's mean square of the
    per-(cell, source) mean residuals beyond what read noise explains, ``n_c`` the reads and
    ``N_c`` the sources of cell ``c``.
    """
    z_rad, w = np.asarray(z_rad, float), np.asarray(w, float)
    cell, source = np.asarray(cell, np.int64), np.asarray(source, np.int64)
    fixed = np.full(n_cells, np.nan) if fixed_psi_rad is None else np.asarray(fixed_psi_rad, float)
    held = np.isfinite(fixed)
    e_z = w * np.exp(1j * z_rad)
    psi = np.where(held, fixed, 0.0)
    beta = np.zeros(n_sources)
    known = held.copy()
    counts = np.bincount(source, minlength=n_sources)
    order = np.argsort(source, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(counts)])
    for k in np.argsort(-counts, kind="stable"):
        if counts[k] == 0:
            continue
        mine = order[bounds[k] : bounds[k + 1]]
        overlap = mine[known[cell[mine]]]
        if overlap.size:
            beta[k] = np.angle(np.sum(e_z[overlap] * np.exp(-1j * psi[cell[overlap]])))
        new = mine[~known[cell[mine]]]
        if new.size:
            acc = _circular_sum(cell[new], e_z[new] * np.exp(-1j * beta[k]), n_cells)
            fresh = np.zeros(n_cells, bool)
            fresh[cell[new]] = True
            psi[fresh] = np.angle(acc[fresh])
            known |= fresh
    # the rotations are taken per cell and per source, then gathered: the same numbers as
    # rotating every read by its own exp, without a complex exp per read and iteration
    for _ in range(iterations):
        psi = np.where(held, fixed, np.angle(_circular_sum(cell, e_z * np.exp(-1j * beta)[source], n_cells)))
        beta = np.angle(_circular_sum(source, e_z * np.exp(-1j * psi)[cell], n_sources))
    e = wrap_rad(z_rad - psi[cell] - beta[source])
    n_reads = np.bincount(cell, minlength=n_cells)
    wsum = np.bincount(cell, w, n_cells)
    residual = np.sqrt(np.bincount(cell, w * e**2, n_cells) / np.maximum(wsum, 1e-300))
    src_w = np.bincount(source, w, n_sources)
    source_rms = np.sqrt(np.bincount(source, w * e**2, n_sources) / np.maximum(src_w, 1e-300))
    pairs, pair_index = np.unique(np.column_stack([cell, source]), axis=0, return_inverse=True)
    pair_index = pair_index.reshape(-1)
    n_src = np.bincount(pairs[:, 0], minlength=n_cells)
    # sigma of psi (see Notes); pooled over all reads given, which callers keep to one kind of source
    pair_w = np.bincount(pair_index, w, pairs.shape[0])
    pair_mean = np.bincount(pair_index, w * e, pairs.shape[0]) / np.maximum(pair_w, 1e-300)
    pair_n = np.bincount(pair_index, minlength=pairs.shape[0])
    s_read2 = float(np.sum(w * e**2) / max(float(np.sum(w)), 1e-300)) if e.size else 0.0
    multi = n_src[pairs[:, 0]] >= 2
    if multi.any():
        s_src2 = max(0.0, float(np.mean(pair_mean[multi] ** 2 - s_read2 / pair_n[multi])))
    else:
        s_src2 = 0.0
    sigma = np.sqrt(s_read2 / np.maximum(n_reads, 1) + s_src2 / np.maximum(n_src, 1))
    seen = n_reads > 0
    return CellFit(
        psi_rad=np.where(seen | held, psi, np.nan),
        sigma_rad=np.where(seen, sigma, np.nan),
        residual_rad=np.where(seen, residual, np.nan),
        n_sources=n_src,
        beta_rad=beta,
        source_rms_rad=source_rms,
    )


# ---------------------------------------------------------------------------------------------
# the result


def _empty(multiplier: int = 1, warnings: tuple[str, ...] = ()) -> PassCalibration:
    return PassCalibration(
        reader_id=np.zeros(0, dtype=object),
        antenna_port=np.zeros(0, dtype=np.int64),
        frequency_hz=np.zeros(0),
        offset_rad=np.zeros(0),
        sigma_rad=np.zeros(0),
        source="none",
        modulus_rad=TWO_PI / multiplier,
        residual_rad=np.zeros(0),
        row_source=np.zeros(0, dtype=object),
        warnings=warnings,
    )


def _as_calibration(
    reads: FlatReads,
    fit: CellFit,
    multiplier: int,
    source: Literal["reference_tags", "self"],
    usable: np.ndarray,
    outliers: tuple[str, ...] = (),
) -> PassCalibration:
    """Cells of ``fit`` where ``usable``, as contract rows in single-phase units mod ``2 pi / m``."""
    rows = np.flatnonzero(usable & np.isfinite(fit.psi_rad))
    if rows.size == 0:
        return replace(_empty(multiplier), outlier_reference_epcs=outliers)
    modulus = TWO_PI / multiplier
    ant = reads.cells[rows, 0]
    return PassCalibration(
        reader_id=np.array([reads.antennas[a][0] for a in ant], dtype=object),
        antenna_port=np.array([reads.antennas[a][1] for a in ant], dtype=np.int64),
        frequency_hz=reads.cells[rows, 1].astype(np.float64) * 1e3,
        offset_rad=np.mod(fit.psi_rad[rows] / multiplier, modulus),
        sigma_rad=fit.sigma_rad[rows] / multiplier,
        source=source,
        outlier_reference_epcs=outliers,
        modulus_rad=modulus,
        residual_rad=fit.residual_rad[rows] / multiplier,
        row_source=np.full(rows.size, source, dtype=object),
    )


def choose_multiplier(reads: FlatReads, params: CalibrationParams) -> int:
    """``m`` of (2): 2 when the pass shows the pi ambiguity (or the user says so), else 1."""
    if params.pi_ambiguity == "on":
        return 2
    if params.pi_ambiguity == "off":
        return 1
    return 2 if pi_jump_fraction(reads) > params.pi_jump_fraction else 1


# ---------------------------------------------------------------------------------------------
# the cable: offsets smooth in frequency


def fit_cable_line(
    offset_rad: np.ndarray,
    frequency_hz: np.ndarray,
    weight: np.ndarray,
    modulus_rad: float,
    max_delay_s: float,
    step_s: float = 0.25e-9,
) -> tuple[float, float]:
    """``theta(f) ~= alpha + 4 pi f tau`` (mod ``modulus``) fitted to one antenna's offsets.

    A cable of delay ``tau`` adds ``4 pi f tau`` to the round trip (docs/simulator.md "Reader
    offset"; any coax): maximise ``|sum_c w_c exp(j s (theta_c - 4 pi f_c tau))|`` over a grid of
    ``tau`` (a periodogram), ``s = 2 pi / modulus``. Returns ``(alpha_rad, tau_s)``.
    """
    scale = TWO_PI / modulus_rad
    f0 = float(np.mean(frequency_hz))
    tau = np.arange(-max_delay_s, max_delay_s + step_s / 2, step_s)
    phasor = (
        np.exp(1j * scale * (offset_rad[None, :] - 4 * np.pi * np.outer(tau, frequency_hz - f0))) @ weight
    )
    best = int(np.argmax(np.abs(phasor)))
    alpha = float(np.angle(phasor[best])) / scale - 4 * np.pi * f0 * tau[best]
    return alpha, float(tau[best])


def smooth_over_frequency(cal: PassCalibration, params: CalibrationParams) -> PassCalibration:
    """Each antenna's offsets shrunk toward its cable line, with the spread about it learnt from the pass.

    Per antenna with at least ``smooth_min_channels`` rows (ours, empirical Bayes): the line of
    :func:`fit_cable_line`; residuals ``r_c`` (mod the modulus); the per-channel spread about the
    line ``s_j^2 = max(mean(r_c^2 - sigma_c^2), (0.01 rad)^2)``; then the Gaussian posterior
    ``theta_c = line_c + r_c s_j^2 / (s_j^2 + sigma_c^2)``, ``sigma_c^-2 <- sigma_c^-2 + s_j^-2``.
    """
    if cal.offset_rad.size == 0:
        return cal
    off, sig = cal.offset_rad.copy(), cal.sigma_rad.copy()
    for _, rows in _antenna_rows(cal).items():
        if rows.size >= params.smooth_min_channels:
            off[rows], sig[rows] = _shrink_to_line(
                off[rows], sig[rows], cal.frequency_hz[rows], cal.modulus_rad, params.max_cable_delay_s
            )
    return replace(cal, offset_rad=off, sigma_rad=sig)


def _shrink_to_line(
    off: np.ndarray, sig: np.ndarray, frequency_hz: np.ndarray, modulus_rad: float, max_delay_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """One antenna's offsets and sigmas after the shrinkage of :func:`smooth_over_frequency`."""
    w = 1.0 / np.maximum(sig**2, 1e-6)
    alpha, tau = fit_cable_line(off, frequency_hz, w, modulus_rad, max_delay_s)
    line = alpha + 4 * np.pi * frequency_hz * tau
    r = _wrap_mod(off - line, modulus_rad)
    s_j2 = max(float(np.mean(r**2 - sig**2)), 1e-4)
    gain = s_j2 / (s_j2 + sig**2)
    return np.mod(line + r * gain, modulus_rad), 1.0 / np.sqrt(1.0 / np.maximum(sig**2, 1e-12) + 1.0 / s_j2)


# ---------------------------------------------------------------------------------------------
# from reference tags


def _fit_references(
    reads: FlatReads, path_rad: np.ndarray, keep: np.ndarray, multiplier: int, params: CalibrationParams
) -> CellFit:
    z = multiplier * (reads.phase_rad - path_rad)
    return solve_cell_offsets(
        z[keep],
        reads.w[keep],
        reads.cell[keep],
        reads.source[keep],
        reads.n_cells,
        len(reads.sources),
        iterations=params.iterations,
    )


def leave_one_out(
    reads: FlatReads,
    path_rad: np.ndarray,
    multiplier: int,
    params: CalibrationParams,
    keep: np.ndarray | None = None,
) -> tuple[dict[str, float], list[CellFit]]:
    """Each reference tag's RMS residual of (2) against the cells fitted to the other tags, and those fits.

    Its own ``beta`` per antenna is fitted (4); cells only it saw do not count. A tag that moved
    since the survey leaves a path error ``k (|p' - a_i| - |p - a_i|)`` that changes along the
    track, which no constant ``beta`` absorbs. Only the reads where ``keep`` take part. With more
    than ``loo_max_groups`` tags (a pass over a whole warehouse), tags are left out in that many
    groups (round robin in EPC order) instead of one at a time, so the cost stays bounded.
    """
    keep = np.ones(reads.n, bool) if keep is None else keep
    z = multiplier * (reads.phase_rad - path_rad)
    rms: dict[str, float] = {}
    fits: list[CellFit] = []
    epcs = sorted(set(reads.epc[keep].tolist()))
    n_groups = min(len(epcs), params.loo_max_groups)
    tag_names, tag_of = np.unique(reads.epc, return_inverse=True)
    by_tag = ReadsByTag(tag_of, tag_names.size)
    rows_of = {str(e): by_tag.reads_of(i) for i, e in enumerate(tag_names)}
    for k in range(n_groups):
        group = epcs[k::n_groups]
        out = np.zeros(reads.n, bool)
        for epc in group:
            out[rows_of[epc]] = True
        fit = _fit_references(reads, path_rad, keep & ~out, multiplier, params)
        fits.append(fit)
        psi = fit.psi_rad
        for epc in group:
            mine = rows_of[epc]
            covered = mine[np.isfinite(psi[reads.cell[mine]])]
            if covered.size < 3:
                continue
            q = reads.w[covered] * np.exp(1j * (z[covered] - psi[reads.cell[covered]]))
            beta = np.angle(_circular_sum(reads.source[covered], q, len(reads.sources)))
            e = wrap_rad(z[covered] - psi[reads.cell[covered]] - beta[reads.source[covered]])
            rms[epc] = float(np.sqrt(np.sum(reads.w[covered] * e**2) / np.sum(reads.w[covered])))
    return rms, fits


def jackknife_sigma_rad(
    full: CellFit,
    left_out: Sequence[CellFit],
    antenna_of_cell: np.ndarray,
) -> np.ndarray:
    """Leave-one-out jackknife one-sigma of ``psi`` per cell (Efron and Tibshirani, *An Introduction
    to the Bootstrap*, Eq. 11.5): ``var_c = (n - 1)/n sum_j (psi_c^(-j) - psi_c)^2`` over the
    ``n`` fits that each left one tag (or one group of tags: the delete-group jackknife) out.

    Each fit without tag ``j`` has its own gauge, so its differences are first turned by their
    circular mean per antenna (ours). Cells a fit without ``j`` cannot reach count no difference
    from it. NaN where fewer than two fits reach the cell.
    """
    n_cells = full.psi_rad.size
    sq = np.zeros(n_cells)
    reached = np.zeros(n_cells, np.int64)
    for fit in left_out:
        d = wrap_rad(fit.psi_rad - full.psi_rad)
        ok = np.isfinite(d)
        if not ok.any():
            continue
        g = _circular_sum(antenna_of_cell[ok], np.exp(1j * d[ok]), int(antenna_of_cell.max()) + 1)
        d = wrap_rad(d - np.angle(g)[antenna_of_cell])
        sq[ok] += d[ok] ** 2
        reached[ok] += 1
    n = float(len(left_out))
    return np.where(reached >= 2, np.sqrt((n - 1.0) / n * sq), np.nan)


def _with_jackknife(fit: CellFit, left_out: Sequence[CellFit], reads: FlatReads) -> CellFit:
    """``fit`` with each cell's sigma the larger of the model's (see solve_cell_offsets) and the jackknife's."""
    jack = jackknife_sigma_rad(fit, left_out, reads.cells[:, 0])
    sigma = np.where(np.isfinite(jack), np.fmax(fit.sigma_rad, jack), fit.sigma_rad)
    return replace(fit, sigma_rad=sigma)


def flag_outliers(rms_rad: dict[str, float], params: CalibrationParams) -> tuple[str, ...]:
    """Reference tags whose leave-one-out RMS stands out: above ``factor x median`` and ``median + k MAD``.

    Needs three tags at least (two cannot tell which one moved).
    """
    if len(rms_rad) < 3:
        return ()
    values = np.array(list(rms_rad.values()))
    med = float(np.median(values))
    mad = 1.4826 * float(np.median(np.abs(values - med)))
    limit = max(params.outlier_factor * med, med + params.outlier_mads * mad)
    return tuple(sorted(e for e, v in rms_rad.items() if v > limit))


def fit_coherence(fit: CellFit, z_rad: np.ndarray, reads: FlatReads, keep: np.ndarray) -> float:
    """Median over sources of their weighted mean ``cos(z_i - psi_c - beta_s)`` on cells two or more sources saw.

    The median, so that one bad source (a moved reference tag) does not decide.
    """
    shared = keep & (fit.n_sources[reads.cell] >= 2)
    if not shared.any():
        return float("nan")
    e = z_rad[shared] - fit.psi_rad[reads.cell[shared]] - fit.beta_rad[reads.source[shared]]
    n = len(reads.sources)
    w = np.bincount(reads.source[shared], reads.w[shared], n)
    c = np.bincount(reads.source[shared], reads.w[shared] * np.cos(e), n)
    return float(np.median(c[w > 0] / w[w > 0]))


def _reference_multiplier(
    reads: FlatReads, path_rad: np.ndarray, params: CalibrationParams, keep: np.ndarray
) -> int:
    """2 when the fit of (2) to the reference tags' reads where ``keep`` shows pi flips (:func:`flips_evident`).

    Under frequency hopping a flip rarely shows as a jump within one channel's dwell, so this
    decides where jumps cannot.
    """
    coherence = {}
    for m in (1, 2):
        fit = _fit_references(reads, path_rad, keep, m, params)
        coherence[m] = fit_coherence(fit, m * (reads.phase_rad - path_rad), reads, keep)
    if not np.all(np.isfinite(list(coherence.values()))):
        return 1
    return 2 if flips_evident(coherence[1], coherence[2]) else 1


def flips_evident(r1: float, r2: float) -> bool:
    """Whether fit coherences ``R_1`` (single phases) and ``R_2`` (doubled) show random pi flips.

    Doubling doubles the noise: without flips ``R_2 ~ R_1^4`` (Gaussian errors, ``R = exp(-s^2/2)``);
    flips of half the reads would drive ``R_1`` to 0 but leave ``R_2``. The fit of (2) absorbs
    much of the flips into ``psi`` and ``beta`` when cells have few reads, so ``R_1`` stays well above
    0; the test takes the midpoint of ``log R_2 = 4 log R_1`` (no flips) and ``log R_2 = 0``: flips
    when ``R_2 > R_1^2`` (ours). A tie (noiseless, no flips) is no evidence.
    """
    return bool(r2 > max(r1, 0.0) ** 2 + 1e-9)


@dataclass(frozen=True)
class ReferencePaths:
    """The fitted path model (R1) of the reference tags' reads (:mod:`shelfscan.localize.reference_paths`).

    ``path_rad`` per read (single-phase units), ``reflections`` per reference tag (a complex
    coefficient per surface id of the planes it sees), ``drift_m`` the knots of ``u(t)`` (map x,
    y; zeros when the drift is not solved).
    """

    path_rad: np.ndarray
    reflections: dict[str, dict[str, complex]]
    drift_m: np.ndarray


def fit_reference_paths(
    reads: FlatReads,
    positions: np.ndarray,
    surfaces: tuple[Surface, ...],
    multiplier: int,
    params: CalibrationParams,
    keep: np.ndarray,
) -> ReferencePaths:
    """Fit (R1) by block coordinate ascent: offsets (3)/(4), then each tag's reflections, then the drift.

    Only the reads where ``keep`` inform the fit; ``path_rad`` covers every read.
    """
    d_m = np.linalg.norm(positions - reads.xyz_m, axis=1)
    planes = surveyed_planes(surfaces, params.model_surfaces)
    epcs = sorted(set(reads.epc.tolist()))
    tag_of = np.searchsorted(np.array(epcs, dtype=object), reads.epc)
    # each tag's own planes: those no other surveyed surface hides from it
    tag_xyz = np.zeros((len(epcs), 3))
    tag_xyz[tag_of] = positions
    slots = tag_planes(tag_xyz, planes, surfaces)
    gains = image_gains(reads.xyz_m, positions, reads.k_rad_m, planes, slots[tag_of].T)
    surveyed = np.array([s.reflection for s in planes] + [0.0], dtype=complex)
    prior = surveyed[slots]  # -1, no plane, takes the 0 at the end
    coefficients = prior.copy()
    basis = drift_basis(reads.t_s, params.drift_knot_s)
    knots = np.zeros((basis.n_knots, 2))
    toward_tag = (positions - reads.xyz_m) / np.maximum(d_m, 1e-9)[:, None]
    slope = multiplier * reads.k_rad_m[:, None] * toward_tag[:, :2]

    def path(coefficients: np.ndarray, knots: np.ndarray) -> np.ndarray:
        # (R1) with (R2): the drift moves the antenna toward the tag by h . u
        drift = np.einsum("ij,ij->i", toward_tag[:, :2], basis.at(knots))
        return reads.k_rad_m * (d_m - drift) + multipath_rad(coefficients[tag_of], gains)

    solve_drift = params.solve_drift and keep.sum() > 2 * basis.n_knots
    if planes or solve_drift:
        for _ in range(params.path_rounds):
            current = path(coefficients, knots)
            fit = _fit_references(reads, current, keep, multiplier, params)
            offsets = fit.psi_rad[reads.cell] + fit.beta_rad[reads.source]
            bare = multiplier * (reads.phase_rad - (current - multipath_rad(coefficients[tag_of], gains)))
            if planes:
                rows = np.flatnonzero(keep & np.isfinite(offsets))
                coefficients = fit_reflections(
                    wrap_rad(bare[rows] - offsets[rows]),
                    reads.w[rows],
                    gains[:, rows],
                    tag_of[rows],
                    multiplier,
                    prior,
                    params.reflection_prior_sigma,
                    coefficients,
                )
            if solve_drift:
                current = path(coefficients, knots)
                ok = keep & np.isfinite(offsets)
                r = wrap_rad(multiplier * (reads.phase_rad - current) - offsets)
                sub = DriftBasis(basis.j[ok], basis.f[ok], basis.n_knots)
                knots = fit_drift(
                    r[ok],
                    reads.w[ok],
                    slope[ok],
                    sub,
                    knots,
                    params.drift_size_sigma_m,
                    params.drift_bend_sigma_m,
                )
    return ReferencePaths(
        path(coefficients, knots),
        {
            e: {
                planes[j].surface_id: complex(c)
                for j, c in zip(slots[t], coefficients[t], strict=True)
                if j >= 0
            }
            for t, e in enumerate(epcs)
        },
        knots,
    )


def reference_calibration(data: PassData, params: CalibrationParams | None = None) -> PassCalibration:
    """Offsets from the reference tags of the layout at their surveyed positions (2)-(4).

    The reads' path phase is modelled with the layout's surveyed planes and the track's drift
    (:func:`fit_reference_paths`, (R1)). Moved reference tags are flagged (:func:`flag_outliers`)
    and left out; antennas with fewer than ``min_reference_reads`` inlier reads are not calibrated.
    ``source`` is ``"none"`` when nothing is.

    With ``correct_track`` the track is also measured on the reference tags
    (:func:`measure_track`) and the offsets fitted again on the corrected track; the corrected
    fit is kept, with its correction, when its reference reads' median phase residual is lower
    by ``track_min_gain``: the reference tags, at their surveyed positions, say which track is
    right, and since the correction was measured on those same reads, it must win by a margin.
    """
    params = params or CalibrationParams()
    where = {r.epc: r.position_m for r in data.reference_tags}
    groups = [g for g in data.groups if g.epc in where and g.n > 0]
    reads = flatten_groups(groups, params.knee_dbm)
    if reads.n == 0:
        return _empty()
    cal = _reference_fit(reads, where, data.surfaces, params)
    track = measure_track(groups, where, data.sweeps, reads, params) if params.correct_track else None
    if track is not None:
        moved = _reference_fit(
            flatten_groups(corrected_groups(groups, track), params.knee_dbm), where, data.surfaces, params
        )
        if _median_residual(moved) < (1.0 - params.track_min_gain) * _median_residual(cal):
            cal = replace(moved, track_t_s=track.t_s, track_shift_m=track.shift_m)
    return smooth_over_frequency(cal, params) if params.smooth_over_frequency else cal


def _median_residual(cal: PassCalibration) -> float:
    res = cal.residual_rad[np.isfinite(cal.residual_rad)] if cal.residual_rad is not None else np.zeros(0)
    return float(np.median(res)) if res.size else np.inf


def _reference_fit(
    reads: FlatReads,
    where: Mapping[str, np.ndarray],
    surfaces: tuple[Surface, ...],
    params: CalibrationParams,
) -> PassCalibration:
    """(2)-(4) with (R1) on the reference tags' ``reads`` at their surveyed positions ``where``, unsmoothed."""
    positions = np.vstack([where[e] for e in reads.epc])
    direct = reads.k_rad_m * np.linalg.norm(reads.xyz_m - positions, axis=1)
    everything = np.ones(reads.n, bool)
    multiplier = choose_multiplier(reads, params)
    decide = params.pi_ambiguity == "auto" and multiplier == 1  # the jumps did not settle it
    if decide:
        multiplier = _reference_multiplier(reads, direct, params, everything)
    model = fit_reference_paths(reads, positions, surfaces, multiplier, params, everything)
    rms, left_out = leave_one_out(reads, model.path_rad, multiplier, params)
    outliers = flag_outliers(rms, params)
    keep = ~np.isin(reads.epc, list(outliers))
    if outliers:  # decide again, refit and jackknife over the inliers only
        if decide:
            multiplier = _reference_multiplier(reads, direct, params, keep)
        model = fit_reference_paths(reads, positions, surfaces, multiplier, params, keep)
        left_out = leave_one_out(reads, model.path_rad, multiplier, params, keep)[1]
    fit = _with_jackknife(_fit_references(reads, model.path_rad, keep, multiplier, params), left_out, reads)
    per_antenna = np.bincount(reads.antenna[keep], minlength=len(reads.antennas))
    usable = per_antenna[reads.cells[:, 0]] >= params.min_reference_reads
    cal = _as_calibration(reads, fit, multiplier, "reference_tags", usable, outliers)
    if params.solve_drift:
        cal = replace(cal, track_drift_m=float(np.max(np.linalg.norm(model.drift_m, axis=1))))
    return cal


def measure_track(
    groups: Sequence[ReadGroup],
    where: Mapping[str, np.ndarray],
    sweeps: Sequence[Sweep],
    reads: FlatReads,
    params: CalibrationParams,
) -> TrackCorrection | None:
    """The track correction of :mod:`shelfscan.localize.track_correction` from the reference tags'
    reads (``reads`` flattens ``groups``), or None when it cannot be measured (no straight run, no
    sighting)."""
    legs = robot_legs(sweeps, TRACK_SEARCH.min_leg_m)
    if not legs or reads.n == 0:
        return None
    m = choose_multiplier(reads, params)
    bore = np.vstack([g.boresight_xyz for g in groups if g.n > 0]).reshape(-1, 3)
    sightings = []
    for epc in sorted(where):
        mine = np.flatnonzero(reads.epc == epc)
        sightings += sightings_of(
            np.asarray(where[epc], dtype=np.float64),
            reads.t_s[mine],
            reads.xyz_m[mine],
            bore[mine],
            m * reads.phase_rad[mine],
            m * reads.k_rad_m[mine],
            reads.w[mine],
            reads.cell[mine],
            legs,
            TRACK_SEARCH.min_reads,
            TRACK_SEARCH.max_reads,
        )
    track = fit_track(
        sightings,
        legs,
        sweeps,
        TRACK_SEARCH,
        min_range_m=params.min_range_m,
        max_range_m=params.max_range_m,
        knot_s=params.track_knot_s,
        rate_sigma_rad_s=params.track_rate_sigma_rad_s,
    )
    return track if track.t_s.size else None


# ---------------------------------------------------------------------------------------------
# self-calibration


def _grid(lower: np.ndarray, upper: np.ndarray, step_m: float) -> np.ndarray:
    axes = [np.arange(lo, hi + 0.5 * step_m, step_m) for lo, hi in zip(lower, upper, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))


@dataclass(frozen=True)
class _TagSearch:
    region_origin: np.ndarray
    region_axes: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _source_region(xyz_m: np.ndarray, params: CalibrationParams) -> _TagSearch:
    """The 2D (along track, depth) box of one antenna's reads of a tag (``search_region``, dims 2).

    Distances to a straight track do not change when the point turns about the track line, so
    this plane holds a point at every distance the 3D position could have: enough for (2).
    """
    region = search_region(
        xyz_m,
        None,
        dims=2,
        min_range_m=params.min_range_m,
        max_range_m=params.max_range_m,
        along_margin_m=params.along_margin_m,
        cross_margin_m=params.cross_margin_m,
    )
    return _TagSearch(region.origin_m, region.axes, region.lower_m, region.upper_m)


def _best(
    region: _TagSearch,
    lower: np.ndarray,
    upper: np.ndarray,
    step_m: float,
    reads: FlatReads,
    mine: np.ndarray,
    phase: np.ndarray,
    group: np.ndarray,
    multiplier: int,
) -> np.ndarray:
    """The grid point of the box ``[lower, upper]`` (clipped to the region) that maximises the grouped likelihood."""
    local = _grid(np.maximum(lower, region.lower), np.minimum(upper, region.upper), step_m)
    if local.size == 0:
        local = ((region.lower + region.upper) / 2)[None, :]
    candidates = region.region_origin + local @ region.region_axes
    score = grouped_likelihood(
        candidates, reads.xyz_m[mine], phase, multiplier * reads.k_rad_m[mine], reads.w[mine], group
    )
    best = int(np.argmax(score))
    return local[best]


def choose_self_calibration_tags(
    cells_per_epc: Mapping[str, int], n_cells: int, params: CalibrationParams
) -> list[str]:
    """Step 1 of :func:`self_calibration`: at most ``self_max_tags`` of the tags that read the most
    distinct cells, each at least ``self_min_cells`` (or all ``n_cells`` the pass has, when it has
    fewer: a fixed-frequency pass), ties by EPC."""
    enough = min(params.self_min_cells, n_cells)
    ranked = sorted(cells_per_epc, key=lambda e: (-cells_per_epc[e], e))
    return [e for e in ranked if cells_per_epc[e] >= enough][: params.self_max_tags]


def self_calibration(data: PassData, params: CalibrationParams | None = None) -> PassCalibration:
    """Offsets from the pass's own well-read tags: a bundle adjustment of (2) with a gauge per antenna.

    1. The ``self_max_tags`` tags that read the most distinct cells (at least ``self_min_cells``).
    2. Coarse positions: per source (tag, antenna) a grid over its 2D search plane (:func:`_source_region`)
       of the grouped likelihood with one unknown phase per cell (no calibration needed).
    3. Rounds: (3)/(4) over all calibrating tags at their current positions give ``psi``; each tag
       is searched again around its position with the offsets removed, now coherently across
       channels (one unknown phase per tag and antenna).

    The search works on doubled phases (valid with or without pi flips) unless ``pi_ambiguity`` is
    off; under ``auto`` the offsets' multiplier is then chosen as for reference tags, by comparing
    the fit's coherence on single and doubled phases. Only cells at least
    ``self_min_tags_per_cell`` calibrating tags saw are returned, smoothed over frequency. The result's
    offsets also carry what is common to the tags' position errors (ours: a shift of every tag
    along its range adds ``m k_c delta`` to every cell, a slope in frequency the gauge does not
    remove), so they are less exact than from reference tags; plugins should weigh them by sigma.
    """
    params = params or CalibrationParams()
    ref = {r.epc for r in data.reference_tags}
    candidates = [g for g in data.groups if g.epc not in ref and g.n > 0]
    if not candidates:
        return _empty()
    cells_per_tag: dict[str, set[tuple[str, int, int]]] = {}
    for g in candidates:
        keys = np.unique(frequency_key_khz(g.frequency_hz))
        cells_per_tag.setdefault(g.epc, set()).update(
            (g.reader_id or "", g.antenna_port, int(k)) for k in keys
        )
    chosen = choose_self_calibration_tags(
        {e: len(c) for e, c in cells_per_tag.items()}, len(set().union(*cells_per_tag.values())), params
    )
    if len(chosen) < 2:
        return _empty()
    reads = flatten_groups([g for g in candidates if g.epc in set(chosen)], params.knee_dbm)
    if np.all(np.bincount(reads.cells[:, 0], minlength=len(reads.antennas)) == 1):
        return _single_carrier(reads)
    # doubled phases are valid with or without pi flips: search with them unless told otherwise,
    # and decide the offsets' multiplier at the end
    multiplier = 1 if params.pi_ambiguity == "off" else 2
    m_phase = multiplier * reads.phase_rad
    members = [np.flatnonzero(reads.source == k) for k in range(len(reads.sources))]
    regions = [_source_region(reads.xyz_m[mine], params) for mine in members]
    local = [
        _best(
            r,
            r.lower,
            r.upper,
            params.coarse_step_m,
            reads,
            mine,
            m_phase[mine],
            reads.cell[mine],
            multiplier,
        )
        for r, mine in zip(regions, (_spread(m, params.coarse_max_reads) for m in members), strict=True)
    ]
    fine = [_spread(mine, params.refine_max_reads) for mine in members]
    h = params.refine_half_width_m
    for _ in range(params.self_rounds):
        fit = _fit_sources(reads, regions, local, multiplier, params)
        psi = np.nan_to_num(fit.psi_rad[reads.cell])
        local = [
            _best(
                r,
                x - h,
                x + h,
                params.refine_step_m,
                reads,
                mine,
                m_phase[mine] - psi[mine],
                reads.source[mine],
                multiplier,
            )  # fmt: skip
            for r, x, mine in zip(regions, local, fine, strict=True)
        ]
    if params.pi_ambiguity == "auto" and choose_multiplier(reads, params) == 1:
        # as for reference tags (flips_evident)
        everything = np.ones(reads.n, bool)
        where = _positions(regions, local)[reads.source]
        coherence = {
            m: fit_coherence(
                _fit_sources(reads, regions, local, m, params),
                path_corrected_rad(reads, where, m),
                reads,
                everything,
            )
            for m in (1, 2)
        }
        multiplier = 2 if flips_evident(coherence[1], coherence[2]) else 1
    fit = _fit_sources(reads, regions, local, multiplier, params)
    z = path_corrected_rad(reads, _positions(regions, local)[reads.source], multiplier)
    left_out = [
        solve_cell_offsets(
            z[other],
            reads.w[other],
            reads.cell[other],
            reads.source[other],
            reads.n_cells,
            len(reads.sources),
            iterations=params.iterations,
        )  # fmt: skip
        for other in (reads.epc != epc for epc in chosen)
    ]
    fit = _with_jackknife(fit, left_out, reads)
    tag_index = np.unique(reads.epc, return_inverse=True)[1].reshape(-1)
    seen = np.unique(np.column_stack([reads.cell, tag_index]), axis=0)
    tags_per_cell = np.bincount(seen[:, 0], minlength=reads.n_cells)
    cal = _as_calibration(reads, fit, multiplier, "self", tags_per_cell >= params.self_min_tags_per_cell)
    return smooth_over_frequency(cal, params) if params.smooth_over_frequency else cal


def _spread(index: np.ndarray, most: int) -> np.ndarray:
    """At most ``most`` of ``index``, evenly spread (reads are in time order within a group)."""
    if index.size <= most:
        return index
    return index[np.linspace(0, index.size - 1, most).astype(np.int64)]


def _positions(regions: list[_TagSearch], local: list[np.ndarray]) -> np.ndarray:
    return np.vstack([r.region_origin + x @ r.region_axes for r, x in zip(regions, local, strict=True)])


def _single_carrier(reads: FlatReads) -> PassCalibration:
    """Every antenna on one carrier (a fixed-frequency reader): its offset is all gauge, exactly 0 +- 0."""
    fit = CellFit(
        psi_rad=np.zeros(reads.n_cells),
        sigma_rad=np.zeros(reads.n_cells),
        residual_rad=np.full(reads.n_cells, np.nan),
        n_sources=np.bincount(reads.cells[:, 0], minlength=reads.n_cells),
        beta_rad=np.zeros(len(reads.sources)),
        source_rms_rad=np.full(len(reads.sources), np.nan),
    )
    return _as_calibration(reads, fit, 1, "self", np.ones(reads.n_cells, bool))


def _fit_sources(
    reads: FlatReads,
    regions: list[_TagSearch],
    local: list[np.ndarray],
    multiplier: int,
    params: CalibrationParams,
) -> CellFit:
    """(3)/(4) with every source at its current position in its own plane."""
    z = path_corrected_rad(reads, _positions(regions, local)[reads.source], multiplier)
    return solve_cell_offsets(
        z, reads.w, reads.cell, reads.source, reads.n_cells, len(reads.sources), iterations=params.iterations
    )


# ---------------------------------------------------------------------------------------------
# the prior: a reader's last good calibration


def _antenna_rows(cal: PassCalibration) -> dict[tuple[str, int], np.ndarray]:
    keys = sorted({(str(r), int(p)) for r, p in zip(cal.reader_id, cal.antenna_port, strict=True)})
    return {k: np.flatnonzero((cal.reader_id == k[0]) & (cal.antenna_port == k[1])) for k in keys}


def _wrap_mod(x: np.ndarray, modulus: float) -> np.ndarray:
    """Into ``[-modulus/2, modulus/2)``."""
    return np.mod(np.asarray(x) + modulus / 2, modulus) - modulus / 2


def _antenna_label(key: tuple[str, int]) -> str:
    return f"reader {key[0]} antenna {key[1]}" if key[0] else f"antenna {key[1]}"


def combine_with_prior(
    current: PassCalibration,
    prior: PassCalibration,
    params: CalibrationParams | None = None,
) -> PassCalibration:
    """The pass's offsets combined with the reader's previous ones, or the prior alone.

    Per antenna, on the carriers both have (ours): the change ``delta_c = theta_c - theta'_c`` (mod
    the coarser modulus) has the gauge constant ``g = arg sum_c w_c exp(j delta_c)`` removed; when the
    median ``|delta_c - g|`` exceeds both ``jump_min_rad`` and ``jump_sigmas`` times the median
    combined sigma the antenna jumped (a cable or antenna swapped): the pass warns and its own
    offsets are kept alone. Otherwise the prior, moved by ``g`` into the pass's gauge and with
    sigma grown by ``prior_drift_rad``, is averaged in by inverse variance, and fills the carriers
    the pass did not calibrate. Antennas only the prior has are taken from it. The averaged
    offsets keep the pass's own sigma: the inverse-variance sigma ``(w_c + w_p)^(-1/2)`` assumes
    errors independent from pass to pass, and measured over a dozen passes of one reader along
    one aisle they are not (the error stayed where it was while that sigma fell fivefold).
    """
    params = params or CalibrationParams()
    if prior.source == "none" or prior.offset_rad.size == 0:
        return current
    since = f" since pass {prior.pass_id}" if prior.pass_id else ""
    prior_sigma = np.sqrt(prior.sigma_rad**2 + params.prior_drift_rad**2)
    if current.source == "none" or current.offset_rad.size == 0:
        return replace(
            prior,
            sigma_rad=prior_sigma,
            source="prior",
            outlier_reference_epcs=current.outlier_reference_epcs,
            row_source=np.full(prior.offset_rad.size, "prior", dtype=object),
            warnings=current.warnings,
            pass_id=None,
        )
    modulus = min(current.modulus_rad, prior.modulus_rad)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("reader", "port", "f", "off", "sig", "res", "src")}
    warnings = list(current.warnings)
    cur_rows, pri_rows = _antenna_rows(current), _antenna_rows(prior)

    def emit(reader: str, port: int, f, off, sig, res, src) -> None:  # type: ignore[no-untyped-def]
        n = np.size(f)
        rows["reader"].append(np.full(n, reader, dtype=object))
        rows["port"].append(np.full(n, port, dtype=np.int64))
        rows["f"].append(np.asarray(f, float))
        rows["off"].append(np.asarray(off, float))
        rows["sig"].append(np.asarray(sig, float))
        rows["res"].append(np.asarray(res, float))
        rows["src"].append(np.asarray(src, dtype=object))

    for key in sorted(set(cur_rows) | set(pri_rows)):
        c = cur_rows.get(key, np.zeros(0, np.int64))
        p = pri_rows.get(key, np.zeros(0, np.int64))
        c_res = current.residual_rad[c] if current.residual_rad is not None else np.full(c.size, np.nan)
        c_src = current.row_source[c] if current.row_source is not None else np.full(c.size, current.source)
        if c.size == 0:
            emit(*key, prior.frequency_hz[p], np.mod(prior.offset_rad[p], modulus), prior_sigma[p],
                 np.full(p.size, np.nan), np.full(p.size, "prior", dtype=object))  # fmt: skip
            continue
        fc = frequency_key_khz(current.frequency_hz[c])
        fp = frequency_key_khz(prior.frequency_hz[p])
        common, ic, ip = np.intersect1d(fc, fp, return_indices=True)
        delta = _wrap_mod(current.offset_rad[c[ic]] - prior.offset_rad[p[ip]], modulus)
        var = current.sigma_rad[c[ic]] ** 2 + prior_sigma[p[ip]] ** 2
        scale = TWO_PI / modulus
        g = float(np.angle(np.sum(np.exp(1j * scale * delta) / np.maximum(var, 1e-12)))) / scale
        off = np.mod(current.offset_rad[c], current.modulus_rad)
        sig = current.sigma_rad[c].copy()
        src = c_src.copy()
        jumped = False
        if common.size >= 3:
            dev = np.abs(_wrap_mod(delta - g, modulus))
            med, med_sigma = float(np.median(dev)), float(np.median(np.sqrt(var)))
            if med > params.jump_min_rad and med > params.jump_sigmas * med_sigma:
                jumped = True
                warnings.append(
                    f"{_antenna_label(key)} offsets jumped by {med:.1f} rad median{since}: "
                    "cable or antenna swapped? This pass's own calibration is used."
                )
        # a mod-pi prior cannot refine mod-2pi offsets (the jump test above still ran mod pi)
        usable_prior = not jumped and prior.modulus_rad <= current.modulus_rad + 1e-12
        if usable_prior and common.size:
            aligned = prior.offset_rad[p[ip]] + g
            wc = 1.0 / np.maximum(current.sigma_rad[c[ic]] ** 2, 1e-12)
            wp = 1.0 / np.maximum(prior_sigma[p[ip]] ** 2, 1e-12)
            step = _wrap_mod(aligned - off[ic], current.modulus_rad) * wp / (wc + wp)
            off[ic] = np.mod(off[ic] + step, current.modulus_rad)
            # sig stays the pass's own: successive passes over one aisle calibrate on the same
            # reference tags in the same reflections, so their errors are largely common and do
            # not average out (docs/accuracy.md, "One reader, night after night")
        emit(*key, current.frequency_hz[c], off, sig, c_res, src)
        if usable_prior and common.size:
            only = np.setdiff1d(np.arange(p.size), ip)
            emit(*key, prior.frequency_hz[p[only]], np.mod(prior.offset_rad[p[only]] + g, current.modulus_rad),
                 prior_sigma[p[only]], np.full(only.size, np.nan), np.full(only.size, "prior", dtype=object))  # fmt: skip
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in rows.items()}
    return replace(
        current,
        reader_id=cat["reader"].astype(object),
        antenna_port=cat["port"].astype(np.int64),
        frequency_hz=cat["f"],
        offset_rad=cat["off"],
        sigma_rad=cat["sig"],
        residual_rad=cat["res"],
        row_source=cat["src"].astype(object),
        warnings=tuple(warnings),
    )


def known_offsets(
    channels_hz: np.ndarray, offset_rad_by_port: dict[int, np.ndarray], reader_id: str = ""
) -> PassCalibration:
    """A calibration given from outside, exact: ``offset_rad_by_port[port][c]`` on carrier ``channels_hz[c]``.

    For offsets measured elsewhere (a bench measurement of the reader, or a simulator's truth.json
    ``reader.phase_offset_rad``): sigma 0, source ``prior``, modulus ``2 pi``.
    """
    f = np.asarray(channels_hz, dtype=float).reshape(-1)
    ports = sorted(offset_rad_by_port)
    n = f.size * len(ports)
    return PassCalibration(
        reader_id=np.full(n, reader_id, dtype=object),
        antenna_port=np.repeat(np.asarray(ports, dtype=np.int64), f.size),
        frequency_hz=np.tile(f, len(ports)),
        offset_rad=np.concatenate([np.asarray(offset_rad_by_port[p], dtype=float).reshape(-1) for p in ports])
        if ports
        else np.zeros(0),
        sigma_rad=np.zeros(n),
        source="prior",
    )


# ---------------------------------------------------------------------------------------------
# the one entry point


def calibrate(
    data: PassData, prior: PassCalibration | None = None, params: CalibrationParams | None = None
) -> PassCalibration:
    """The pass's calibration: from its reference tags, else self-calibration, combined with ``prior``.

    Pure (no database): the runner calls it with the reader's last good calibration as ``prior``;
    benchmarks call it on simulated passes.
    """
    params = params or CalibrationParams()
    estimate = reference_calibration(data, params)
    if estimate.source == "none":
        outliers = estimate.outlier_reference_epcs
        estimate = replace(self_calibration(data, params), outlier_reference_epcs=outliers)
    if prior is not None:
        estimate = combine_with_prior(estimate, prior, params)
    return estimate


def summary(cal: PassCalibration) -> dict[str, object]:
    """What a job result says about the calibration (source, cells, median residual, warnings)."""
    res = cal.residual_rad if cal.residual_rad is not None else np.zeros(0)
    finite = res[np.isfinite(res)]
    track = calibration_track(cal)
    return {
        "source": cal.source,
        "antennas": len({(str(r), int(p)) for r, p in zip(cal.reader_id, cal.antenna_port, strict=True)}),
        "channels_calibrated": int(cal.offset_rad.size),
        "modulus_rad": round(float(cal.modulus_rad), 6),
        "median_residual_rad": round(float(np.median(finite)), 4) if finite.size else None,
        "median_sigma_rad": round(float(np.median(cal.sigma_rad)), 4) if cal.sigma_rad.size else None,
        "outlier_reference_epcs": list(cal.outlier_reference_epcs),
        "track_drift_m": None if cal.track_drift_m is None else round(float(cal.track_drift_m), 4),
        "track_correction_m": None if track is None or track.t_s.size == 0 else round(track.largest_m, 4),
        "warnings": list(cal.warnings),
    }
