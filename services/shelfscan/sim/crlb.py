"""Cramér-Rao lower bound on a tag's position from phase reads, with the reader's offsets unknown or known.

Model (free space, formats.md section 1): read :math:`i` of group :math:`g(i)` (one antenna on one
channel, whose offset is unknown) reports

.. math:: \\theta_i = \\frac{4\\pi f_i}{c}\\,\\lVert \\mathbf{p} - \\mathbf{a}_i \\rVert + \\phi_{g(i)} + n_i,
          \\qquad n_i \\sim N(0, \\sigma_i^2).

With :math:`\\mathbf{h}_i = \\frac{4\\pi f_i}{c}\\,\\mathbf{u}_i`, :math:`\\mathbf{u}_i` the unit vector
from :math:`\\mathbf{a}_i` to :math:`\\mathbf{p}`,
and weights :math:`w_i = \\sigma_i^{-2}`, the Fisher information of :math:`(\\mathbf{p}, \\phi)` is
:math:`\\sum_i w_i [\\mathbf{h}_i; \\mathbf{e}_{g(i)}][\\mathbf{h}_i; \\mathbf{e}_{g(i)}]^T`, and
eliminating the nuisance offsets (Schur complement) leaves

.. math:: J = \\sum_g \\left( \\sum_{i \\in g} w_i \\mathbf{h}_i \\mathbf{h}_i^T
          - \\frac{\\mathbf{s}_g \\mathbf{s}_g^T}{\\sum_{i\\in g} w_i} \\right),
          \\qquad \\mathbf{s}_g = \\sum_{i\\in g} w_i \\mathbf{h}_i.

The bound is :math:`\\mathrm{Cov}(\\hat{\\mathbf p}) \\succeq J^{-1}` (Kay, *Fundamentals of
Statistical Signal Processing I*, Eq. 3.20 and Sec. 3.9 on nuisance parameters). Directions in
which :math:`J` is singular cannot be estimated at all (a single straight sweep cannot tell where
around the sweep line the tag is); an axis with any component along them gets ``inf``.

*Calibrated* bound: when the reader's offset of every (antenna, channel) is known (a pass
calibration), what stays unknown is the tag's own phase, one per antenna (its small per-channel
wobble neglected): the same formula with one group per antenna instead of one per (antenna,
channel). Coherence across channels is what turns the channels' spread in frequency into range
information, so this bound is far below the uncalibrated one on a hopping pass.
"""

from __future__ import annotations

import numpy as np

C_M_S = 299_792_458.0


def fisher_information(
    tag_xyz_m: np.ndarray,
    antenna_xyz_m: np.ndarray,
    frequency_hz: np.ndarray,
    group_ids: np.ndarray,
    noise_rad: float | np.ndarray,
) -> np.ndarray:
    """The 3x3 Fisher information :math:`J` of the tag position, offsets eliminated (module docstring)."""
    a = np.asarray(antenna_xyz_m, dtype=float).reshape(-1, 3)
    diff = np.asarray(tag_xyz_m, dtype=float).reshape(1, 3) - a
    distance_m = np.linalg.norm(diff, axis=1)
    h = (4.0 * np.pi * np.asarray(frequency_hz, dtype=float) / C_M_S)[:, None] * diff / distance_m[:, None]
    w = np.broadcast_to(1.0 / np.asarray(noise_rad, dtype=float) ** 2, distance_m.shape)
    _, group = np.unique(np.asarray(group_ids), return_inverse=True)
    n_groups = int(group.max()) + 1 if group.size else 0
    j = (h * w[:, None]).T @ h
    sum_w = np.bincount(group, weights=w, minlength=n_groups)
    sum_wh = np.stack([np.bincount(group, weights=w * h[:, k], minlength=n_groups) for k in range(3)], axis=1)
    j -= (sum_wh / sum_w[:, None]).T @ sum_wh
    return 0.5 * (j + j.T)


def position_crlb_m(
    tag_xyz_m: np.ndarray,
    antenna_xyz_m: np.ndarray,
    frequency_hz: np.ndarray,
    group_ids: np.ndarray,
    noise_rad: float | np.ndarray,
    rtol: float = 1e-9,
) -> np.ndarray:
    """Per-axis one-sigma lower bound (m) on the position error of an unbiased estimator.

    Parameters
    ----------
    tag_xyz_m : (3,) true tag position.
    antenna_xyz_m : (n, 3) antenna phase-centre position of each read.
    frequency_hz : (n,) carrier of each read.
    group_ids : (n,) reads sharing an unknown phase offset share an id (antenna and channel).
    noise_rad : phase noise sigma, scalar or (n,).
    rtol : eigenvalues of :math:`J` below ``rtol * max`` count as unobservable.

    Returns
    -------
    (3,) :math:`\\sqrt{\\mathrm{diag}(J^{-1})}`, ``inf`` on axes the reads cannot resolve.
    """
    if np.asarray(frequency_hz).size == 0:
        return np.full(3, np.inf)
    j = fisher_information(tag_xyz_m, antenna_xyz_m, frequency_hz, group_ids, noise_rad)
    return axis_sigma_m(j, rtol)


def axis_sigma_m(information: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """:math:`\\sqrt{\\mathrm{diag}(J^{-1})}` of one or many 3x3 Fisher informations ``(..., 3, 3)``.

    Eigenvalues below ``rtol`` times the largest count as unobservable: an axis with any component
    along their eigenvectors gets ``inf`` (so does every axis of a zero information).
    """
    j = np.asarray(information, dtype=float)
    eigval, eigvec = np.linalg.eigh(j)
    top = eigval.max(axis=-1, keepdims=True)
    ok = (eigval > rtol * top) & (top > 0.0)
    inverse = np.where(ok, 1.0 / np.where(ok, eigval, 1.0), 0.0)
    # diag(V diag(1/lambda) V^T) over the observable eigenvectors
    sigma = np.sqrt(np.einsum("...ik,...k->...i", eigvec**2, inverse))
    unresolved = np.any((np.abs(eigvec) > 1e-6) & ~ok[..., None, :], axis=-1)
    return np.where(unresolved, np.inf, sigma)


def tag_crlb_m(  # type: ignore[no-untyped-def]
    sim, epc: str, noise_rad: float | None = None, per_read_noise: bool = True, *, offsets_known: bool = False
) -> np.ndarray:
    """:func:`position_crlb_m` for one tag of a :class:`~shelfscan.sim.SimulatedPass`.

    Uses the antenna positions the robot reports, groups by (port, channel) (by port alone with
    ``offsets_known``: the calibrated bound of the module docstring), and, with
    ``per_read_noise``, each read's sigma from its RSSI as the simulator draws it
    (:mod:`shelfscan.sim.reader`); else ``noise_rad`` (default: the pass's ``noise_rad``) for all.
    """
    r = sim.reads
    rows = r["epc"] == epc.upper()
    sigma0 = sim.config.noise_rad if noise_rad is None else noise_rad
    if per_read_noise:
        sigma = sigma0 * np.sqrt(1.0 + 10.0 ** ((sim.config.noise_knee_dbm - r["rssi_dbm"][rows]) / 10.0))
    else:
        sigma = np.full(int(rows.sum()), sigma0)
    xyz = np.column_stack([r["antenna_x_m"][rows], r["antenna_y_m"][rows], r["antenna_z_m"][rows]])
    groups = r["antenna_port"][rows] * 10_000 + (0 if offsets_known else r["channel_index"][rows])
    return position_crlb_m(
        np.asarray(sim.truth["tags"][epc.upper()]), xyz, r["frequency_hz"][rows], groups, sigma
    )
