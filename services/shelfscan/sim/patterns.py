"""Antenna and tag radiation patterns, and the polarisation phase of a linear tag under a CP antenna.

All functions take row-wise unit vectors of shape ``(n, 3)`` and return ``(n,)`` arrays.
"""

from __future__ import annotations

import numpy as np

#: peak gain of a half-wave dipole, 2.15 dBi (Balanis, Antenna Theory, 3rd ed., Eq. 4-91)
DIPOLE_PEAK_GAIN = 1.643


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def antenna_gain_db(
    boresight: np.ndarray,
    direction: np.ndarray,
    peak_gain_dbi: float,
    beamwidth_deg: float,
    front_to_back_db: float,
) -> np.ndarray:
    """Reader antenna gain toward ``direction``.

    .. math:: G(\\theta) = G_0 - \\min\\left(12 (\\theta / \\theta_{3dB})^2,\\ A_m\\right)

    the parabolic main-lobe model of 3GPP TR 38.901 Table 7.3-1, with :math:`\\theta` the angle off
    boresight, :math:`\\theta_{3dB}` the half-power beamwidth (-3 dB at :math:`\\theta_{3dB}/2`) and
    :math:`A_m` the front-to-back ratio.
    """
    cos_theta = np.clip(_rowdot(boresight, direction), -1.0, 1.0)
    theta_deg = np.degrees(np.arccos(cos_theta))
    return peak_gain_dbi - np.minimum(12.0 * (theta_deg / beamwidth_deg) ** 2, front_to_back_db)


def dipole_gain(dipole_axis: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Half-wave dipole power gain (linear) toward ``direction``.

    .. math:: G(\\alpha) = 1.643 \\left(\\frac{\\cos(\\tfrac{\\pi}{2}\\cos\\alpha)}{\\sin\\alpha}\\right)^2

    (Balanis Eq. 4-84 normalised to the 2.15 dBi peak), :math:`\\alpha` the angle between the dipole
    axis and the direction.
    """
    cos_alpha = np.clip(_rowdot(dipole_axis, direction), -1.0, 1.0)
    sin_alpha = np.sqrt(np.maximum(1.0 - cos_alpha**2, 1e-12))
    return DIPOLE_PEAK_GAIN * (np.cos(0.5 * np.pi * cos_alpha) / sin_alpha) ** 2


def polarization_angle_rad(
    reference_up: np.ndarray, dipole_axis: np.ndarray, direction: np.ndarray
) -> np.ndarray:
    """Angle :math:`\\psi` of the tag dipole around the line of sight, from the antenna's up axis.

    Both vectors are projected on the plane perpendicular to the propagation ``direction`` and
    :math:`\\psi = \\operatorname{atan2}((r_\\perp \\times d_\\perp)\\cdot u,\\ r_\\perp \\cdot d_\\perp)`.
    A circularly polarised wave seen by a linear dipole rotated by :math:`\\psi` carries a phase
    :math:`\\psi` each way, :math:`2\\psi` for the round trip; a dipole is symmetric, so only
    :math:`2\\psi \\bmod 2\\pi` is physical and the sign of ``dipole_axis`` does not matter.
    """
    r_perp = reference_up - _rowdot(reference_up, direction)[:, None] * direction
    d_perp = dipole_axis - _rowdot(dipole_axis, direction)[:, None] * direction
    return np.arctan2(_rowdot(np.cross(r_perp, d_perp), direction), _rowdot(r_perp, d_perp))
