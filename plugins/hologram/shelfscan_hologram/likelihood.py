"""The holographic likelihood of candidate tag positions (Tagoram-style).

A read ``i`` of a tag at ``p`` through an antenna at ``a_i`` on carrier ``f_i`` reports the phase

    phi_i = (4*pi*f_i*|p - a_i|/c + theta_g) mod 2*pi                                  (H1)

where ``theta_g`` is an unknown offset (reader, antenna cable and tag) that is the same for all
reads of one *group* ``g``: one reader antenna on one channel (or, with the reader's offsets
removed by the pass calibration, one antenna over a stretch of track: ``locate.gather_reads``). Back-rotating each read by the
phase the candidate point predicts and summing coherently within the group cancels ``theta_g``:

    L_g(p) = | sum_{i in g} exp(j*(phi_i - 4*pi*f_i*|p - a_i|/c)) | / n_g             (H2)

and the groups are combined incoherently, weighted by their share of the reads:

    L(p) = sum_g (n_g / N) * L_g(p) = (1/N) * sum_g | sum_{i in g} ... |               (H3)

``L`` lies in ``[0, 1]`` and is 1 exactly where every group's residuals agree. (H2) is the
coherent "hologram" of Tagoram (Yang et al., MobiCom 2014) with one offset per channel, which is
the baseline both 3DLoc (Sec. 6) and MRL (Sec. 6) compare against; (H3) is our combination.

Reads that share group, antenna position and carrier enter (H2) only through the sum of their
phasors ``exp(j*phi_i)``, so :func:`aggregate_reads` merges them first without changing ``L``.
The grouped coherent sum itself is the core's (``shelfscan.localize.phase.grouped_coherence``),
shared with 3dloc's rigid refinement.
"""

from __future__ import annotations

import numpy as np
from shelfscan.localize.phase import grouped_coherence, round_trip_k_rad_m


def aggregate_reads(
    group_key: np.ndarray,
    antenna_xyz_m: np.ndarray,
    frequency_hz: np.ndarray,
    phase_rad: np.ndarray,
    multiplier: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Merge reads with identical (group, antenna position, carrier) into one phasor each.

    Exact for (H2): ``sum_i exp(j*phi_i) * exp(-j*k*d)`` over reads with the same ``k`` and ``d``
    is ``(sum_i exp(j*phi_i)) * exp(-j*k*d)``. A robot that stops while reading (as in AdaRF's
    stop-and-go track) yields thousands of reads per stop, so this is often a 100-fold saving.

    Parameters
    ----------
    group_key : (n,) int
        Group of each read (one reader antenna on one channel).
    antenna_xyz_m : (n, 3) float
    frequency_hz : (n,) float
    phase_rad : (n,) float
    multiplier : int
        ``m`` in {1, 2}: with 2 the phasors are ``exp(j*2*phi_i)`` and the wavenumbers doubled, so a
        reader's pi ambiguity (``phi`` or ``phi + pi``, formats.md section 1) cancels from (H2) at twice
        the phase noise: ``2 (phi + pi) = 2 phi mod 2 pi``.

    Returns
    -------
    group_starts : (G,) int
        Index of the first row of each group in the outputs below (rows are sorted by group).
    antenna_xyz_m : (m, 3) float
    wavenumber_rad_m : (m,) float
        ``4*pi*f/c`` of each row.
    phasor : (m,) complex
        ``sum_i exp(j*phi_i)`` over the merged reads.
    count : (m,) int
        How many reads each row merges.
    """
    key = np.asarray(group_key, dtype=np.float64)
    xyz = np.asarray(antenna_xyz_m, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(frequency_hz, dtype=np.float64)
    rows = np.column_stack([key, xyz, f])
    # np.unique sorts lexicographically, group key first: the output is grouped.
    unique_rows, inverse = np.unique(rows, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    phasor = np.zeros(unique_rows.shape[0], dtype=np.complex128)
    np.add.at(phasor, inverse, np.exp(1j * multiplier * np.asarray(phase_rad, dtype=np.float64)))
    count = np.bincount(inverse, minlength=unique_rows.shape[0])
    group_starts = np.flatnonzero(np.r_[True, np.diff(unique_rows[:, 0]) != 0])
    k = multiplier * round_trip_k_rad_m(unique_rows[:, 4])
    return group_starts, unique_rows[:, 1:4], k, phasor, count


def hologram_likelihood(
    candidates_m: np.ndarray,
    antenna_xyz_m: np.ndarray,
    wavenumber_rad_m: np.ndarray,
    phasor: np.ndarray,
    group_starts: np.ndarray,
    total_reads: int,
    max_elements: int = 1_000_000,
    single_precision: bool = False,
) -> np.ndarray:
    """``L(p)`` of (H3) at every candidate point, in chunks of bounded memory.

    Parameters
    ----------
    candidates_m : (m, 3) float
        Candidate tag positions in ``map``.
    antenna_xyz_m, wavenumber_rad_m, phasor : (n, 3), (n,), (n,)
        Reads (or merged reads, see :func:`aggregate_reads`), sorted by group.
    group_starts : (G,) int
        First row of each group; ``group_starts[0] == 0``.
    total_reads : int
        ``N`` of (H3): the number of original reads the rows stand for.
    max_elements : int
        Upper bound on candidates x rows evaluated at once (each element costs ~30 bytes).
    single_precision : bool
        Evaluate the phasors in complex64: about twice as fast, with phase errors below 1e-5 rad
        (distances stay float64); meant for coarse levels.

    Returns
    -------
    (m,) float in ``[0, 1]``.
    """
    p = np.asarray(candidates_m, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(antenna_xyz_m, dtype=np.float64).reshape(-1, 3)
    k = np.asarray(wavenumber_rad_m, dtype=np.float64)
    n = a.shape[0]
    out = np.zeros(p.shape[0])
    if n == 0 or total_reads <= 0 or p.shape[0] == 0:
        return out
    real = np.float32 if single_precision else np.float64
    starts = np.asarray(group_starts, dtype=np.int64)
    # |S_g| is unchanged by conjugation, so sum exp(+j*k*d) * conj(z) instead of exp(-j*k*d) * z
    z = np.conj(np.asarray(phasor, dtype=np.complex128))
    # centring keeps |p|^2 + |a|^2 - 2 p.a free of cancellation far from the map origin
    origin = a.mean(axis=0)
    ac = a - origin
    a2 = (ac**2).sum(axis=1)
    chunk = max(1, int(max_elements) // n)
    for start in range(0, p.shape[0], chunk):
        pc = p[start : start + chunk] - origin
        d_m = pc @ ac.T
        d_m *= -2.0
        d_m += (pc**2).sum(axis=1)[:, None]
        d_m += a2[None, :]
        np.maximum(d_m, 0.0, out=d_m)
        np.sqrt(d_m, out=d_m)  # |p - a_i|, (H1)
        d_m *= k[None, :]
        theta = d_m.astype(real, copy=False)
        out[start : start + chunk] = (
            grouped_coherence(theta, z, starts, single_precision=single_precision) / total_reads
        )  # (H3)
    return out
