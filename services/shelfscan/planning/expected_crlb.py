"""The Cramér-Rao bound a rig can expect on a tag's position, before any pass is driven.

:mod:`shelfscan.sim.crlb` bounds a tag's position from the reads a pass *did* give. Here the reads
are not known yet, only the rig: so each read is replaced by its expected number. The pass is cut,
as the reader cuts it (``shelfscan.sim.reader``), into inventory rounds of ``T`` = ``antenna_dwell_s``
on one antenna after the other, each on the channel the frequency plan dwells on; each round is
sampled at ``S`` instants :math:`t_i` (the antenna at :math:`\\mathbf{a}_i`). A tag at
:math:`\\mathbf{p}` is powered at :math:`t_i` when the direct path's forward power reaches the tag's
sensitivity and its backscatter the reader's; a round's ``R T`` singulations are shared by its
:math:`m_r` powered tags, so the tag's expected reads at that instant are

.. math:: \\mu_i = \\frac{R\\,T}{S\\,\\max(m_r, 1)}\\,[\\text{powered}_i].

With the phase noise :math:`\\sigma_i = \\sigma_0\\sqrt{1 + 10^{(P_{knee} - P_{rx,i})/10}}`
(the simulator's, from the direct path's RSSI) the weights are :math:`w_i = \\mu_i / \\sigma_i^2`,
:math:`\\mathbf{h}_i = \\frac{4\\pi f_i}{c}\\mathbf{u}_i` as in :mod:`shelfscan.sim.crlb`, and the
expected information of group :math:`g` (one antenna on one channel, one unknown offset) is that
module's Schur complement

.. math:: J_g = c_g\\left(\\sum_{i\\in g} w_i\\mathbf{h}_i\\mathbf{h}_i^T
          - \\frac{\\mathbf{s}_g\\mathbf{s}_g^T}{\\sum_{i\\in g} w_i}\\right),\\qquad
          c_g = \\frac{M_g - 1 + e^{-M_g}}{M_g},\\quad M_g = \\sum_{i \\in g}\\mu_i .

The factor :math:`c_g` is the expectation over a Poisson number :math:`n` of reads (mean
:math:`M_g`) of :math:`(n - 1)^+ / M_g`: :math:`n` reads at independent instants leave
:math:`n - 1` of them to measure the phase's change once the group's offset is taken out (the
Schur complement of :math:`n` equal-weight reads is :math:`n - 1` times their covariance), so a
group expected to get one read adds almost nothing. The bound is :math:`J = \\sum_g J_g`,
:math:`\\sigma_k = \\sqrt{(J^{-1})_{kk}}` (Kay, *Fundamentals of Statistical Signal Processing I*,
Eq. 3.20, 3.9 on nuisance parameters). Random hop orders (FCC) are averaged over a few seeded hop
sequences, the information (not the bound) being averaged.

Link budget (``shelfscan.sim.propagation``, direct path): :math:`|h|^2 = \\frac{G_a G_t}{2}
(\\frac{\\lambda}{4\\pi d})^2` with the antenna's parabolic pattern and the tag's half-wave dipole
(:mod:`shelfscan.sim.patterns`); forward power :math:`P_{tx} - L_c + 10\\log_{10}|h|^2`, RSSI
:math:`P_{tx} - 2L_c - L_{bs} + 20\\log_{10}|h|^2`. Multipath is left out: it is part of what the
efficiency factor measures.

Every function is a pure function of numpy arrays; ``(P, D, N)`` arrays are points x tag dipole
orientations x antenna instants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shelfscan.sim.frequency import default_dwell_s, hop_sequence
from shelfscan.sim.patterns import antenna_gain_db, dipole_gain

C_M_S = 299_792_458.0


@dataclass(frozen=True)
class Radio:
    """The link budget and the reader's timing, as numbers (``shelfscan.planning.rig`` fills them)."""

    read_rate_hz: float
    antenna_dwell_s: float
    tx_power_dbm: float
    cable_loss_db: float
    backscatter_loss_db: float
    reader_sensitivity_dbm: float
    tag_sensitivity_dbm: float
    noise_rad: float
    noise_knee_dbm: float


@dataclass(frozen=True)
class Mount:
    """One antenna in ``base_link``: offset, unit boresight, pattern."""

    port: int
    offset_m: tuple[float, float, float]
    boresight: tuple[float, float, float]
    gain_dbi: float
    beamwidth_deg: float
    front_to_back_db: float


@dataclass(frozen=True)
class Instants:
    """The antenna instants of one straight leg: ``(N,)`` or ``(N, 3)`` rows, sorted by ``group``."""

    xyz_m: np.ndarray
    boresight: np.ndarray
    mount: np.ndarray  #: index into the mounts
    round_index: np.ndarray
    frequency_hz: np.ndarray
    group: np.ndarray  #: 0-based (mount, channel) group


def leg_rounds(length_m: float, speed_m_s: float, antenna_dwell_s: float) -> int:
    """Inventory rounds in a straight drive of ``length_m`` at ``speed_m_s`` (at least one)."""
    return max(1, int(np.floor(length_m / speed_m_s / antenna_dwell_s)))


def round_channels(
    n_rounds: int, antenna_dwell_s: float, plan: str, channel_dwell_s: float | None, rng: np.random.Generator
) -> np.ndarray:
    """0-based hop-table channel of each round, as the reader picks it (``shelfscan.sim.reader``)."""
    dwell = channel_dwell_s or default_dwell_s(plan)
    if not np.isfinite(dwell):
        return np.zeros(n_rounds, dtype=np.int64)
    dwell_index = np.floor(np.arange(n_rounds) * antenna_dwell_s / dwell).astype(np.int64)
    return hop_sequence(plan, int(dwell_index.max(initial=0)) + 1, rng)[dwell_index]


def leg_instants(
    start_xy_m: np.ndarray,
    end_xy_m: np.ndarray,
    speed_m_s: float,
    mounts: tuple[Mount, ...],
    channel_of_round: np.ndarray,
    channels_hz: np.ndarray,
    antenna_dwell_s: float,
    substeps: int,
    pi_ambiguity: bool = False,
) -> Instants:
    """Antenna positions and boresights at ``substeps`` instants of every round of a straight leg.

    Round ``r`` uses mount ``r mod M`` (ports in turn) from :math:`t = rT` to :math:`(r+1)T`; its
    instants sit at the centres of ``substeps`` equal parts. The robot heads from ``start`` to
    ``end``: :math:`\\mathbf{a} = \\mathbf{b}(t) + R_z(\\psi)\\,\\mathbf{o}` (``shelfscan.sim.rig``).
    A group is one mount on one channel; with ``pi_ambiguity`` (the reader reports
    :math:`\\theta` or :math:`\\theta + \\pi`, drawn per round and tag) it is one round: two
    rounds on the same channel no longer share an offset a method can use.
    """
    start, end = np.asarray(start_xy_m, float), np.asarray(end_xy_m, float)
    direction = (end - start) / np.linalg.norm(end - start)
    n_rounds = channel_of_round.shape[0]
    round_index = np.repeat(np.arange(n_rounds), substeps)
    t_s = (round_index + (np.tile(np.arange(substeps), n_rounds) + 0.5) / substeps) * antenna_dwell_s
    base_xy = start[None, :] + (speed_m_s * t_s)[:, None] * direction[None, :]
    mount = round_index % len(mounts)
    offset = np.array([m.offset_m for m in mounts], dtype=float)[mount]
    bore = np.array([m.boresight for m in mounts], dtype=float)[mount]
    c, s = direction

    def rotate(v: np.ndarray) -> np.ndarray:
        return np.column_stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]])

    xyz = np.column_stack([base_xy, np.zeros(t_s.shape[0])]) + rotate(offset)
    channel = channel_of_round[round_index]
    group_key = mount * channels_hz.shape[0] + channel
    if pi_ambiguity:
        group_key = round_index
    _, group = np.unique(group_key, return_inverse=True)
    order = np.argsort(group, kind="stable")
    return Instants(
        xyz_m=xyz[order],
        boresight=rotate(bore)[order],
        mount=mount[order],
        round_index=round_index[order],
        frequency_hz=channels_hz[channel][order],
        group=group[order],
    )


def link_budget_dbm(
    point_xyz_m: np.ndarray,
    dipole: np.ndarray,
    instants: Instants,
    mounts: tuple[Mount, ...],
    radio: Radio,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward power and RSSI ``(P, D, N)``, and the unit vectors antenna -> point ``(P, N, 3)``.

    ``point_xyz_m`` ``(P, 3)``; ``dipole`` ``(P, D, 3)`` unit dipole axes per point.
    """
    diff = np.asarray(point_xyz_m, float)[:, None, :] - instants.xyz_m[None, :, :]
    d = np.maximum(np.linalg.norm(diff, axis=2), 1e-6)
    u = diff / d[..., None]
    n_p, n_n = d.shape
    gain_a_db = np.empty((n_p, n_n))
    for k, m in enumerate(mounts):
        rows = instants.mount == k
        if not rows.any():
            continue
        dirs = u[:, rows, :].reshape(-1, 3)
        bore = np.broadcast_to(instants.boresight[rows][None], (n_p, int(rows.sum()), 3)).reshape(-1, 3)
        gain_a_db[:, rows] = antenna_gain_db(
            bore, dirs, m.gain_dbi, m.beamwidth_deg, m.front_to_back_db
        ).reshape(n_p, -1)
    n_d = dipole.shape[1]
    g_t = dipole_gain(
        np.broadcast_to(dipole[:, :, None, :], (n_p, n_d, n_n, 3)).reshape(-1, 3),
        np.broadcast_to(u[:, None, :, :], (n_p, n_d, n_n, 3)).reshape(-1, 3),
    ).reshape(n_p, n_d, n_n)
    wavelength_m = C_M_S / instants.frequency_hz
    # 10 log10 |h|^2 = G_a + 10 log10(G_t / 2) + 20 log10(lambda / (4 pi d))
    h2_db = (
        gain_a_db[:, None, :]
        + 10.0 * np.log10(np.maximum(g_t, 1e-12) / 2.0)
        + 20.0 * np.log10(wavelength_m[None, None, :] / (4.0 * np.pi * d[:, None, :]))
    )
    forward = radio.tx_power_dbm - radio.cable_loss_db + h2_db
    rssi = radio.tx_power_dbm - 2.0 * radio.cable_loss_db - radio.backscatter_loss_db + 2.0 * h2_db
    return forward, rssi, u


def powered(forward_dbm: np.ndarray, rssi_dbm: np.ndarray, radio: Radio) -> np.ndarray:
    """The tag answers and the reader hears it."""
    return (forward_dbm >= radio.tag_sensitivity_dbm) & (rssi_dbm >= radio.reader_sensitivity_dbm)


def powered_per_round(
    on: np.ndarray, count: np.ndarray, round_index: np.ndarray, n_rounds: int, substeps: int
) -> np.ndarray:
    """:math:`m_r`: expected powered tags per round, ``count[p]`` tags standing at point ``p``.

    ``on`` ``(P, D, N)``: a point's tags take every dipole orientation alike, and a round's
    ``substeps`` instants share its powered set equally (a round's instants left out count as
    unpowered, so blocks of points with their own instants add up).
    """
    per_instant = np.einsum("p,pn->n", np.asarray(count, float), on.mean(axis=1))
    return np.bincount(round_index, weights=per_instant, minlength=n_rounds) / substeps


def expected_information(
    on: np.ndarray,
    rssi_dbm: np.ndarray,
    u: np.ndarray,
    instants: Instants,
    tags_per_round: np.ndarray,
    radio: Radio,
    substeps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Expected Fisher information ``(P, D, 3, 3)`` and expected reads ``(P, D)`` (module docstring)."""
    share = radio.read_rate_hz * radio.antenna_dwell_s / (substeps * np.maximum(tags_per_round, 1.0))
    mu = on * share[instants.round_index][None, None, :]
    sigma2 = radio.noise_rad**2 * (1.0 + 10.0 ** ((radio.noise_knee_dbm - rssi_dbm) / 10.0))
    w = mu / sigma2
    k = 4.0 * np.pi * instants.frequency_hz / C_M_S
    h = k[None, :, None] * u  # (P, N, 3)
    starts = np.flatnonzero(np.r_[True, np.diff(instants.group) != 0])
    # per group: sum w, sum mu, sum w h, sum w h h^T (instants are sorted by group)
    big_w = np.add.reduceat(w, starts, axis=2)
    big_m = np.add.reduceat(mu, starts, axis=2)
    s = np.add.reduceat(w[..., None] * h[:, None, :, :], starts, axis=2)
    hh = h[..., :, None] * h[..., None, :]  # (P, N, 3, 3)
    a = np.add.reduceat(w[..., None, None] * hh[:, None], starts, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        schur = a - np.einsum("pdgi,pdgj->pdgij", s, s) / np.where(big_w > 0, big_w, 1.0)[..., None, None]
        c = np.where(big_m > 0, (big_m - 1.0 + np.exp(-big_m)) / np.where(big_m > 0, big_m, 1.0), 0.0)
    j = np.einsum("pdg,pdgij->pdij", c, schur)
    return 0.5 * (j + np.swapaxes(j, -1, -2)), mu.sum(axis=2)


def dipole_axes(along: np.ndarray, n_orientations: int) -> np.ndarray:
    """``(P, D, 3)`` unit dipoles in the plane of a tag's face (spanned by ``along`` and up), at
    ``D`` angles evenly over half a turn: a tag's inlay may lie at any angle on its item's face."""
    angle = np.pi * np.arange(n_orientations) / n_orientations
    along = np.asarray(along, float)
    up = np.array([0.0, 0.0, 1.0])
    return np.cos(angle)[None, :, None] * along[:, None, :] + np.sin(angle)[None, :, None] * up[None, None, :]
