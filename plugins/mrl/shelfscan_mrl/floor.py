"""A joint 3D fit with the floor's reflection in the phase model (beyond the paper; opt-in).

The paper assumes line of sight only (Sec. 4.2). Every warehouse has a floor, and its reflection
reaches the tag as from the antenna's mirror image below the floor plane ``z = floor_z``. The
one-way channel is then the two-ray sum

    h = exp(-j k r_d) / r_d + gamma exp(-j k r_i) / r_i,     k = 2 pi / lambda,

with ``r_d`` the direct and ``r_i`` the image path, and the backscatter round trip is ``h^2``, so
the reported phase grows as ``theta = -2 arg(h) + Theta`` (``= 4 pi r_d / lambda + Theta`` when
``gamma = 0``, Eq. 1). ``gamma`` lumps the floor's reflection coefficient with the ratio of the
antenna gains towards the image and the tag; it is fitted, one real value per antenna line. The
ripple this adds along the sweep is what biases each line's distance, and through Sec. 3.2's
``z = (rho_1^2 - rho_2^2 + h^2) / 2 h`` the height, by several centimetres.

:func:`fit_two_ray` fits the tag position ``T`` and the ``gamma`` of each line to the unwrapped
phases of all lines at once (one free offset per unwrapped segment, profiled out), by
Gauss-Newton with a numerical Jacobian, starting from the paper's stacked estimate.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def two_ray_phase_rad(antenna_xyz_m: np.ndarray, tag_xyz_m: np.ndarray, wavelength_m: np.ndarray,
                      gamma: np.ndarray, floor_z_m: float, jacobian: bool = False):
    """Round-trip phase ``-2 arg(h)`` of the two-ray channel, per read (``gamma`` per read).

    With ``jacobian``, also its derivatives: ``(n, 3)`` by the tag position and ``(n,)`` by
    ``gamma``. Writing ``h = exp(-j k r_d) / r_d (1 + q)`` with
    ``q = gamma (r_d / r_i) exp(-j k (r_i - r_d))`` (relative to the direct path, so the angle stays
    small and needs no unwrapping), ``theta = 2 k r_d - 2 arg(1 + q)`` and, with the unit vectors
    ``u_d, u_i`` from the antenna and its image to the tag,

        d theta / dT     = 2 k u_d - 2 Im[q (u_d / r_d - u_i / r_i - j k (u_i - u_d)) / (1 + q)]
        d theta / dgamma = -2 Im[(r_d / r_i) exp(-j k (r_i - r_d)) / (1 + q)]
    """
    image_xyz_m = antenna_xyz_m.copy()
    image_xyz_m[:, 2] = 2.0 * floor_z_m - antenna_xyz_m[:, 2]
    to_tag_m = tag_xyz_m - antenna_xyz_m
    to_tag_image_m = tag_xyz_m - image_xyz_m
    direct_m = np.linalg.norm(to_tag_m, axis=1)
    image_m = np.linalg.norm(to_tag_image_m, axis=1)
    k_rad_per_m = 2.0 * np.pi / wavelength_m
    unit_gain = (direct_m / image_m) * np.exp(-1j * k_rad_per_m * (image_m - direct_m))
    q = gamma * unit_gain
    theta_rad = 2.0 * k_rad_per_m * direct_m - 2.0 * np.angle(1.0 + q)
    if not jacobian:
        return theta_rad
    u_d = to_tag_m / direct_m[:, None]
    u_i = to_tag_image_m / image_m[:, None]
    dq_over_q = u_d / direct_m[:, None] - u_i / image_m[:, None] - 1j * k_rad_per_m[:, None] * (u_i - u_d)
    d_position = 2.0 * k_rad_per_m[:, None] * u_d - 2.0 * np.imag(q[:, None] * dq_over_q / (1.0 + q)[:, None])
    d_gamma = -2.0 * np.imag(unit_gain / (1.0 + q))
    return theta_rad, d_position, d_gamma


class FloorFit(NamedTuple):
    position_m: np.ndarray
    covariance_m2: np.ndarray  # (3, 3), scaled by the reduced chi^2 when > 1
    gamma: np.ndarray  # per line
    converged: bool


def fit_two_ray(antenna_xyz_m: np.ndarray, theta_rad: np.ndarray, sigma_rad: np.ndarray,
                wavelength_m: np.ndarray, segment: np.ndarray, line: np.ndarray, start_m: np.ndarray,
                floor_z_m: float, scan_direction: np.ndarray | None = None,
                scan_offsets_m: np.ndarray | None = None, iterations: int = 10) -> FloorFit:
    """Fit ``T`` and one ``gamma`` per line to the reads of several lines.

    Parameters
    ----------
    antenna_xyz_m : (n, 3); theta_rad, sigma_rad, wavelength_m : (n,) per read.
    segment : (n,) int, non-decreasing, unwrapped segment of each read (unique across lines).
    line : (n,) int in ``[0, n_lines)``.
    start_m : (3,) starting position (the stacked estimate).
    scan_direction, scan_offsets_m : starting points tried, ``start_m + offset * direction``
        (default: map z, -0.06 to 0.06 m in 2 cm steps).
    """
    if scan_direction is None:
        scan_direction = np.array([0.0, 0.0, 1.0])
    if scan_offsets_m is None:
        scan_offsets_m = np.arange(-0.06, 0.061, 0.02)
    n_lines = int(line.max()) + 1
    first = np.flatnonzero(np.diff(segment, prepend=-1))
    length = np.diff(np.append(first, segment.size))
    weight = 1.0 / sigma_rad**2
    params = np.concatenate([np.asarray(start_m, dtype=float), np.zeros(n_lines)])

    def profiled(columns):
        # each segment's weighted mean removed: the fit of its free offset
        total = np.add.reduceat(weight, first)
        sums = np.add.reduceat(columns * weight[:, None], first, axis=0)
        return columns - np.repeat(sums / total[:, None], length, axis=0)

    # Where to start: the stacked estimate may be several cm off in height, enough to fall into a
    # neighbouring minimum. So the start is scanned along ``scan_direction`` (the direction that
    # separates the two lines), each point scored with every line's gamma at its best value to
    # first order (the ripple -2 arg(1 + q) ~ -2 gamma Im(q / gamma) is linear in gamma).
    best_cost, best_start, best_gamma = np.inf, params.copy(), params[3:].copy()
    for offset_m in scan_offsets_m:
        trial = np.asarray(start_m, dtype=float) + offset_m * np.asarray(scan_direction, dtype=float)
        free, _, d_gamma = two_ray_phase_rad(antenna_xyz_m, trial, wavelength_m, np.zeros(line.size), floor_z_m,
                                             jacobian=True)
        columns = profiled(np.column_stack([theta_rad - free, d_gamma]))
        res, slope = columns[:, 0], columns[:, 1]
        gamma = np.clip(np.bincount(line, weights=weight * res * slope, minlength=n_lines)
                        / np.bincount(line, weights=weight * slope**2, minlength=n_lines), -0.9, 0.9)
        trial_cost = float((weight * (res - gamma[line] * slope) ** 2).sum())
        if trial_cost < best_cost:
            best_cost, best_start, best_gamma = trial_cost, trial, gamma
    params = np.concatenate([best_start, best_gamma])

    converged, cost, normal = False, np.inf, None
    line_columns = np.arange(n_lines)[None, :] == line[:, None]  # (n, n_lines) which gamma a read has
    for _ in range(iterations):
        base, d_position, d_gamma = two_ray_phase_rad(antenna_xyz_m, params[:3], wavelength_m,
                                                      params[3:][line], floor_z_m, jacobian=True)
        jac = np.column_stack([d_position, line_columns * d_gamma[:, None]])
        columns = profiled(np.column_stack([theta_rad - base, jac]))
        res, des = columns[:, 0], columns[:, 1:]
        cost = float((weight * res**2).sum())
        normal = des.T @ (des * weight[:, None])
        try:
            step = np.linalg.solve(normal + 1e-9 * np.eye(params.size), des.T @ (weight * res))
        except np.linalg.LinAlgError:
            break
        # bounded steps; |gamma| stays below 1 (a reflection never beats the direct path here)
        step[:3] *= min(1.0, 0.1 / max(float(np.abs(step[:3]).max()), 1e-12))
        step[3:] = np.clip(step[3:], -0.2, 0.2)
        params = params + step
        params[3:] = np.clip(params[3:], -0.95, 0.95)
        if float(np.abs(step[:3]).max()) < 1e-4:
            converged = True
            break
    if normal is None:
        return FloorFit(np.asarray(start_m, float), np.full((3, 3), np.nan), np.zeros(n_lines), False)
    try:
        covariance = np.linalg.inv(normal)[:3, :3]
    except np.linalg.LinAlgError:
        return FloorFit(np.asarray(start_m, float), np.full((3, 3), np.nan), params[3:], False)
    dof = max(theta_rad.size - first.size - params.size, 1)
    return FloorFit(params[:3], covariance * max(1.0, cost / dof), params[3:], converged)
