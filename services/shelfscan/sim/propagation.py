"""The one-way radio channel between a reader antenna and a tag: direct path, images, scatterers.

The channel is a sum of complex path terms (Friis free-space amplitude times antenna and tag
amplitude patterns, times a reflection or scattering coefficient), evaluated row-wise for ``n``
antenna-tag pairs. The backscatter round trip is its square (reciprocity), so a reflection changes
phase and RSSI together: ``h_rt = h**2``.

Planar reflectors use image sources: the antenna mirrored in the plane,

.. math:: \\mathbf{a}' = \\mathbf{a} - 2\\,((\\mathbf{a} - \\mathbf{p}_0)\\cdot\\hat n)\\,\\hat n,

with path length :math:`|\\mathbf{t} - \\mathbf{a}'|` (planes are unbounded; a path counts only
when antenna and tag are both on the plane's front side). Racking uprights are vertical line
scatterers, reduced to the stationary (equal-angle) point on the line,
:math:`z_s = z_a + (z_t - z_a)\\,r_a / (r_a + r_t)` with horizontal distances :math:`r_a, r_t`,
whose bistatic amplitude is :math:`\\lambda\\rho / (4\\pi L_1 L_2)` for an effective length
:math:`\\rho = \\sqrt{\\sigma / 4\\pi}` (radar equation), with each leg at least one wavelength
(the far-field law does not hold closer).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shelfscan.sim.patterns import antenna_gain_db, dipole_gain, polarization_angle_rad

#: amplitude factor of a linear tag under a circularly polarised antenna: 3 dB each way
CP_TO_LINEAR_AMPLITUDE = 1.0 / np.sqrt(2.0)


@dataclass(frozen=True)
class Rig:
    """Per-row antenna pose: phase-centre position, boresight and up axis (unit vectors)."""

    xyz_m: np.ndarray
    boresight: np.ndarray
    up: np.ndarray


@dataclass(frozen=True)
class TagRows:
    """Per-row tag geometry, gathered from the scene for the rows' tags.

    ``face_normal`` is the outward normal of the item face the tag is on (NaN: bare tag, no box
    loss). ``back_point``/``back_normal`` describe a metal panel behind the tag that blocks antennas
    behind it (NaN: none). ``plane_*`` hold ``P`` reflecting planes per row (NaN rows are unused);
    ``line_*`` hold ``S`` vertical line scatterers as ``(x, y)``, ``(z_min, z_max)`` and ``rho_m``.
    """

    xyz_m: np.ndarray
    dipole: np.ndarray
    face_normal: np.ndarray
    back_point: np.ndarray
    back_normal: np.ndarray
    plane_point: np.ndarray
    plane_normal: np.ndarray
    plane_gamma: np.ndarray
    line_xy_m: np.ndarray
    line_z_m: np.ndarray
    line_rho_m: np.ndarray


@dataclass(frozen=True)
class PatternSwitches:
    antenna_pattern: bool
    tag_pattern: bool
    polarization: bool
    box_loss: bool
    peak_gain_dbi: float
    beamwidth_deg: float
    front_to_back_db: float
    box_loss_db: float


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    length = np.maximum(np.linalg.norm(v, axis=1), 1e-9)  # a zero-length path only occurs on invalid rows
    return v / length[:, None], length


def image_source(
    antenna_xyz_m: np.ndarray, plane_point_m: np.ndarray, plane_normal: np.ndarray
) -> np.ndarray:
    """Mirror image of each antenna in its plane: :math:`a - 2((a - p_0)\\cdot n)n`."""
    return antenna_xyz_m - 2.0 * _rowdot(antenna_xyz_m - plane_point_m, plane_normal)[:, None] * plane_normal


def line_stationary_point(
    antenna_xyz_m: np.ndarray, tag_xyz_m: np.ndarray, line_xy_m: np.ndarray, line_z_m: np.ndarray
) -> np.ndarray:
    """The point on a vertical line where the path antenna -> line -> tag is stationary (equal angles)."""
    r_a = np.linalg.norm(antenna_xyz_m[:, :2] - line_xy_m, axis=1)
    r_t = np.linalg.norm(tag_xyz_m[:, :2] - line_xy_m, axis=1)
    frac = r_a / np.maximum(r_a + r_t, 1e-12)
    z = antenna_xyz_m[:, 2] + (tag_xyz_m[:, 2] - antenna_xyz_m[:, 2]) * frac
    z = np.clip(z, line_z_m[:, 0], line_z_m[:, 1])
    return np.column_stack([line_xy_m, z])


def _path_term(
    rig_boresight: np.ndarray,
    reference_up: np.ndarray,
    departure: np.ndarray,
    arrival: np.ndarray,
    tags: TagRows,
    amplitude: np.ndarray,
    length_m: np.ndarray,
    wavelength_m: np.ndarray,
    pol_sign: float,
    sw: PatternSwitches,
) -> np.ndarray:
    """One path's complex one-way gain: patterns x amplitude x exp(-j(2 pi L / lambda + psi))."""
    if sw.antenna_pattern:
        g_a = antenna_gain_db(
            rig_boresight, departure, sw.peak_gain_dbi, sw.beamwidth_deg, sw.front_to_back_db
        )
    else:
        g_a = np.full(departure.shape[0], sw.peak_gain_dbi)
    g_t = dipole_gain(tags.dipole, arrival) if sw.tag_pattern else np.full(departure.shape[0], 1.643)
    amp = amplitude * 10.0 ** (g_a / 20.0) * np.sqrt(g_t) * CP_TO_LINEAR_AMPLITUDE
    if sw.box_loss:
        # the wave reaches the tag from behind its face: it went through the box
        through = _rowdot(np.nan_to_num(tags.face_normal), arrival) > 0.0
        amp = np.where(through, amp * 10.0 ** (-sw.box_loss_db / 20.0), amp)
    phase = 2.0 * np.pi * length_m / wavelength_m
    if sw.polarization:
        phase = phase + pol_sign * polarization_angle_rad(reference_up, tags.dipole, arrival)
    return amp * np.exp(-1j * phase)


def one_way_channel(
    rig: Rig, tags: TagRows, wavelength_m: np.ndarray, sw: PatternSwitches, multipath: bool
) -> np.ndarray:
    """Complex one-way channel (amplitude: square root of power gain) for each row.

    Direct path
    :math:`h_0 = \\sqrt{G_a G_t / 2}\\,\\frac{\\lambda}{4\\pi d} e^{-j(2\\pi d/\\lambda + \\psi)}`,
    plus, with ``multipath``, one term per valid image source (times the plane's reflection
    coefficient, with the CP handedness reversed so :math:`\\psi` changes sign) and per line
    scatterer. Rows whose antenna is behind the tag's metal back panel get 0.
    """
    los, d = _unit(tags.xyz_m - rig.xyz_m)
    h = _path_term(
        rig.boresight, rig.up, los, los, tags, wavelength_m / (4.0 * np.pi * d), d, wavelength_m, 1.0, sw
    )
    if multipath:
        for k in range(tags.plane_point.shape[1]):
            p0, n = tags.plane_point[:, k], tags.plane_normal[:, k]
            gamma = tags.plane_gamma[:, k]
            valid = np.isfinite(gamma)
            if not valid.any():
                continue
            p0, n = np.nan_to_num(p0), np.nan_to_num(n)
            valid &= (_rowdot(rig.xyz_m - p0, n) > 0) & (_rowdot(tags.xyz_m - p0, n) > 0)
            image = image_source(rig.xyz_m, p0, n)
            arrival, length = _unit(tags.xyz_m - image)
            departure = arrival - 2.0 * _rowdot(arrival, n)[:, None] * n
            up_image = rig.up - 2.0 * _rowdot(rig.up, n)[:, None] * n
            term = _path_term(
                rig.boresight,
                up_image,
                departure,
                arrival,
                tags,
                wavelength_m / (4.0 * np.pi * length),
                length,
                wavelength_m,
                -1.0,
                sw,
            )
            h = h + np.where(valid, np.nan_to_num(gamma) * term, 0.0)
        for k in range(tags.line_xy_m.shape[1]):
            rho = tags.line_rho_m[:, k]
            valid = np.isfinite(rho)
            if not valid.any():
                continue
            s = line_stationary_point(
                rig.xyz_m, tags.xyz_m, np.nan_to_num(tags.line_xy_m[:, k]), np.nan_to_num(tags.line_z_m[:, k])
            )
            departure, l1 = _unit(s - rig.xyz_m)
            arrival, l2 = _unit(tags.xyz_m - s)
            # the point-scatterer law is a far-field one: within a wavelength of the upright it would
            # blow up, so each leg counts as at least one wavelength long
            amplitude = (
                wavelength_m
                * np.nan_to_num(rho)
                / (4.0 * np.pi * np.maximum(l1, wavelength_m) * np.maximum(l2, wavelength_m))
            )
            term = _path_term(
                rig.boresight, rig.up, departure, arrival, tags, amplitude, l1 + l2, wavelength_m, 1.0, sw
            )
            h = h + np.where(valid, term, 0.0)
    has_back = np.isfinite(tags.back_normal[:, 0])
    behind = has_back & (
        _rowdot(rig.xyz_m - np.nan_to_num(tags.back_point), np.nan_to_num(tags.back_normal)) < 0
    )
    return np.where(behind, 0.0, h)
