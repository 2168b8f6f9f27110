"""Phase physics every localizer shares: the speed of light, wavelengths, wrapping, channels, coherence.

A read's phase of a tag at distance ``d`` from the antenna on carrier ``f`` is
``theta = (4 pi f d / c + offsets) mod 2 pi`` (the round trip: MRL Eq. 1, 3DLoc Eq. 1).
"""

from __future__ import annotations

import numpy as np

#: m/s, exact (SI definition)
SPEED_OF_LIGHT_M_S = 299_792_458.0


def wavelength_m(frequency_hz: np.ndarray | float) -> np.ndarray:
    """``lambda = c / f``."""
    return SPEED_OF_LIGHT_M_S / np.asarray(frequency_hz, dtype=float)


def round_trip_k_rad_m(frequency_hz: np.ndarray | float) -> np.ndarray:
    """Phase per metre of antenna-tag distance, both ways: ``4 pi f / c`` (MRL Eq. 1)."""
    return 4.0 * np.pi * np.asarray(frequency_hz, dtype=float) / SPEED_OF_LIGHT_M_S


def wrap_rad(angle_rad: np.ndarray | float) -> np.ndarray:
    """Angles wrapped into ``[-pi, pi)``."""
    return np.mod(np.asarray(angle_rad, dtype=float) + np.pi, 2.0 * np.pi) - np.pi


#: carriers closer than this are one channel (readers report whole kHz)
CHANNEL_RESOLUTION_HZ = 1_000.0


def channel_keys(frequency_hz: np.ndarray) -> np.ndarray:
    """Integer channel key of each read: its carrier rounded to :data:`CHANNEL_RESOLUTION_HZ`.

    Reads with one key share the reader's phase offset of that channel (``theta_R`` of
    :class:`~shelfscan.localize.api.PassCalibration`), so phase differences cancel it only
    within a key.
    """
    return np.rint(np.asarray(frequency_hz, dtype=float) / CHANNEL_RESOLUTION_HZ).astype(np.int64)


def coherence_groups(*keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One group per distinct combination of per-read keys, e.g. (antenna, channel) or (tag, antenna, channel).

    Within a group the unknown phase offset is one constant, which a coherent sum cancels.

    Parameters
    ----------
    *keys : (n,) int arrays
        One key per read each, e.g. the read's source antenna and :func:`channel_keys`.

    Returns
    -------
    group : (n,) int64
        Group of each read, ``0 .. G-1`` in lexicographic order of the keys.
    counts : (G,) int64
        Reads per group.
    """
    rows = np.column_stack([np.asarray(k, dtype=np.int64).reshape(-1) for k in keys])
    if rows.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    _, group, counts = np.unique(rows, axis=0, return_inverse=True, return_counts=True)
    return group.reshape(-1).astype(np.int64), counts.astype(np.int64)


def group_starts(sorted_group: np.ndarray) -> np.ndarray:
    """First index of each run of equal values in a sorted group array."""
    g = np.asarray(sorted_group).reshape(-1)
    if g.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.r_[True, g[1:] != g[:-1]])


#: up to this many groups the coherent sums are one matrix product (faster than reduceat)
_GEMM_MAX_GROUPS = 32


def grouped_coherence(
    predicted_rad: np.ndarray, conj_phasor: np.ndarray, starts: np.ndarray, *, single_precision: bool = False
) -> np.ndarray:
    """Sum over groups of each group's coherent sum, for many candidates at once.

    With ``z_i = exp(j phi_i)`` the measured phasor of read ``i`` and ``k_i d_i(p)`` the phase a
    candidate ``p`` predicts for it (``predicted_rad``), the offset ``theta_g`` shared by the
    reads of group ``g`` cancels in the modulus of their back-rotated sum:

        S(p) = sum_g | sum_{i in g} exp(j k_i d_i(p)) conj(z_i) |

    which is ``N`` times the hologram's (H3) (``plugins/hologram``, Tagoram's per-channel hologram
    combined incoherently) and of 3dloc's rigid likelihood (R3). ``|.|`` is unchanged by
    conjugation, so this is the same as back-rotating ``z_i`` by ``-k_i d_i``.

    Parameters
    ----------
    predicted_rad : (m, n) float
        Predicted phase of each of ``n`` reads (sorted by group) for each of ``m`` candidates;
        overwritten is never done, a new array is made.
    conj_phasor : (n,) complex
        ``conj(z_i)``, possibly times a known per-read phasor (e.g. a polarisation term).
    starts : (G,) int
        First read of each group; ``starts[0] == 0`` (:func:`group_starts`).
    single_precision : bool
        Evaluate the phasors in complex64: about twice as fast, phase errors below 1e-5 rad.

    Returns
    -------
    (m,) float (float32 with ``single_precision``)
        ``S(p)`` per candidate, in ``[0, n]``.
    """
    real, cplx = (np.float32, np.complex64) if single_precision else (np.float64, np.complex128)
    theta = np.asarray(predicted_rad).astype(real, copy=False)
    z = np.asarray(conj_phasor).astype(cplx, copy=False)
    starts = np.asarray(starts, dtype=np.int64)
    m, n = theta.shape
    if n == 0 or starts.size == 0:
        return np.zeros(m, dtype=real)
    e = np.empty(theta.shape, dtype=cplx)
    np.cos(theta, out=e.real)
    np.sin(theta, out=e.imag)
    if starts.size <= _GEMM_MAX_GROUPS:
        # an (n, G) matrix with z_i in its group's column: E @ Z sums each group
        group_of = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, n]))
        z_matrix = np.zeros((n, starts.size), dtype=cplx)
        z_matrix[np.arange(n), group_of] = z
        sums = e @ z_matrix
    else:
        e *= z[None, :]
        sums = np.add.reduceat(e, starts, axis=1)
    # float32 under single precision, as the sums were made (callers divide or accumulate in their own dtype)
    return np.abs(sums).sum(axis=1)


def grouped_likelihood(
    candidates_m: np.ndarray,
    xyz_m: np.ndarray,
    phase_rad: np.ndarray,
    k_rad_m: np.ndarray,
    w: np.ndarray,
    group: np.ndarray,
    *,
    chunk: int = 2048,
) -> np.ndarray:
    """``L(p) = sum_g |sum_{i in g} w_i exp(j (phase_i - k_i |p - a_i|))|`` for each candidate ``p``.

    One unknown phase per group ``g`` (the hologram's grouped coherent sum, 3DLoc Eq. 5 / MRL's
    per-channel profile): with groups = cells it needs no calibration, with groups = (tag,
    antenna) after removing calibrated offsets it is coherent across channels. ``phase_rad`` and
    ``k_rad_m`` are already multiplied by ``m``. The sums are the core's
    :func:`~shelfscan.localize.phase.grouped_coherence` over the reads sorted by group (its
    modulus is the same for the conjugated phasors ``w_i exp(-j phase_i)``).
    """
    order = np.argsort(group, kind="stable")
    starts = group_starts(np.asarray(group)[order])
    conj = np.asarray(w)[order] * np.exp(-1j * np.asarray(phase_rad)[order])
    k = np.asarray(k_rad_m)[order]
    xyz = np.asarray(xyz_m, dtype=np.float64)[order]
    out = np.empty(candidates_m.shape[0])
    centre = xyz.mean(axis=0)  # centred, so the expanded square loses no precision
    xyz_t = (xyz - centre).T
    a2 = np.sum((xyz - centre) ** 2, axis=1)
    candidates_m = candidates_m - centre
    p2 = np.sum(candidates_m**2, axis=1)
    for a in range(0, candidates_m.shape[0], chunk):
        p = candidates_m[a : a + chunk]
        # |p - a|^2 = |p|^2 + |a|^2 - 2 p.a: one matrix product instead of an (m, n, 3) temporary
        d = np.sqrt(np.maximum(p2[a : a + chunk, None] + a2[None, :] - 2.0 * (p @ xyz_t), 0.0))
        out[a : a + chunk] = grouped_coherence(k[None, :] * d, conj, starts)
    return out
