"""Poses over time for a pass's scene, from what the service stores: each read's antenna pose.

Ingestion composes ``map -> ... -> rfid_ant_<p>`` at every read and keeps the antenna's position
and boresight (formats.md, section 1); the robot's own ``base_link`` is not kept. So the scene's
frames are rebuilt from the reads:

- each antenna's pose on a regular clock (``rate_hz``), interpolated linearly between that
  antenna's own reads and only inside their time span: position, and an orientation whose ``+x``
  is the boresight (the antenna frame's convention) with ``+z`` as near map up as the boresight
  allows;
- the robot's pose, *derived*: the centroid of the antennas present at that tick, on the floor
  (``z = 0``), heading along the direction the centroid travels (held while it stands still).

Pure functions on numpy arrays; :mod:`shelfscan.reports.foxglove_scene` writes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

#: Below this speed the derived robot heading is held (m/s): a standing robot has no direction.
MIN_HEADING_SPEED_M_S = 0.01
#: Ticks farther than this from an antenna's nearest read are left out for that antenna (s).
MAX_GAP_S = 1.0


@dataclass(frozen=True)
class FrameTrack:
    """One frame's pose in ``map`` at times ``t_s`` (n,): ``xyz_m`` (n, 3), ``quat_xyzw`` (n, 4)."""

    frame_id: str
    t_s: np.ndarray
    xyz_m: np.ndarray
    quat_xyzw: np.ndarray


def clock_ticks(t_min_s: float, t_max_s: float, rate_hz: float) -> np.ndarray:
    """``t_min + k / rate`` for ``k = 0 .. floor((t_max - t_min) * rate)``, and ``t_max`` last."""
    n = int(np.floor((t_max_s - t_min_s) * rate_hz + 1e-9))
    ticks = t_min_s + np.arange(n + 1) / rate_hz
    return ticks if ticks[-1] >= t_max_s - 1e-9 else np.append(ticks, t_max_s)


def boresight_quaternions(boresight: np.ndarray) -> np.ndarray:
    """Quaternions (xyzw, (n, 4)) of frames whose ``+x`` is ``boresight`` (n, 3) and ``+z`` is as
    near map ``+z`` as it can be.

    Columns of the rotation matrix: ``x = b / |b|``, ``y = (z_map x x) / |z_map x x|``,
    ``z = x x y`` (Gram-Schmidt against map up).
    An unknown boresight (NaN, e.g. a CSV pass without ``antenna_b*``) gives the identity.
    Where ``b`` is within 1e-6 rad of vertical, ``y`` is map ``+y`` made orthogonal to ``x``.
    """
    b = np.asarray(boresight, dtype=float).reshape(-1, 3)
    known = np.all(np.isfinite(b), axis=1) & (np.linalg.norm(np.nan_to_num(b), axis=1) > 1e-9)
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (b.shape[0], 1))
    if not known.any():
        return quat
    x = b[known] / np.linalg.norm(b[known], axis=1, keepdims=True)
    y = np.cross(np.array([0.0, 0.0, 1.0]), x)
    norm_y = np.linalg.norm(y, axis=1, keepdims=True)
    vertical = norm_y[:, 0] < 1e-6
    # a (near-)vertical boresight: map +y, made orthogonal to x, instead of an ill-defined cross product
    fallback = np.array([0.0, 1.0, 0.0]) - x[vertical] * x[vertical, 1:2]
    y[vertical] = fallback
    norm_y[vertical] = np.linalg.norm(fallback, axis=1, keepdims=True)
    y = y / norm_y
    z = np.cross(x, y)
    quat[known] = Rotation.from_matrix(np.stack([x, y, z], axis=2)).as_quat()
    return quat


def antenna_track(
    frame_id: str, t_s: np.ndarray, xyz_m: np.ndarray, boresight: np.ndarray, ticks_s: np.ndarray
) -> FrameTrack:
    """One antenna's pose at the ``ticks_s`` inside its reads' span and within ``MAX_GAP_S`` of one.

    ``t_s`` (n,), ``xyz_m`` (n, 3) and ``boresight`` (n, 3) are that antenna's reads in any
    order; position and boresight are interpolated linearly in time (``np.interp`` per axis),
    the boresight renormalised before it becomes an orientation.
    """
    order = np.argsort(t_s, kind="stable")
    t, p, b = np.asarray(t_s)[order], np.asarray(xyz_m)[order], np.asarray(boresight)[order]
    inside = (ticks_s >= t[0]) & (ticks_s <= t[-1])
    nearest = np.clip(np.searchsorted(t, ticks_s), 1, max(len(t) - 1, 1))
    gap = np.minimum(np.abs(ticks_s - t[nearest - 1]), np.abs(ticks_s - t[np.minimum(nearest, len(t) - 1)]))
    keep = inside & (gap <= MAX_GAP_S)
    tk = ticks_s[keep]
    xyz = np.stack([np.interp(tk, t, p[:, k]) for k in range(3)], axis=1)
    bore = np.stack([np.interp(tk, t, b[:, k]) for k in range(3)], axis=1)
    return FrameTrack(frame_id, tk, xyz, boresight_quaternions(bore))


def robot_track(antennas: list[FrameTrack], ticks_s: np.ndarray, frame_id: str = "robot") -> FrameTrack:
    """The derived robot pose: the centroid of the antennas present at each tick, at ``z = 0``,
    yawed along the centroid's travel ``atan2(dy, dx)`` (central differences, held where the
    speed is below ``MIN_HEADING_SPEED_M_S`` and before the robot first moves)."""
    total = np.zeros((ticks_s.size, 3))
    count = np.zeros(ticks_s.size)
    for track in antennas:
        at = np.searchsorted(ticks_s, track.t_s)
        np.add.at(total, at, track.xyz_m)
        np.add.at(count, at, 1.0)
    present = count > 0
    t = ticks_s[present]
    xyz = total[present] / count[present, None]
    xyz[:, 2] = 0.0
    yaw = np.zeros(t.size)
    if t.size >= 2:
        v = np.gradient(xyz[:, :2], t, axis=0)
        moving = np.hypot(v[:, 0], v[:, 1]) >= MIN_HEADING_SPEED_M_S
        raw = np.arctan2(v[:, 1], v[:, 0])
        # hold the last heading through stops: index of the latest moving tick at or before each tick
        last = np.maximum.accumulate(np.where(moving, np.arange(t.size), -1))
        first = int(np.argmax(moving)) if moving.any() else -1
        yaw = np.where(last >= 0, raw[np.maximum(last, 0)], raw[first] if first >= 0 else 0.0)
    quat = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    return FrameTrack(frame_id, t, xyz, quat)


def ellipsoid_size_m(sigma_m: np.ndarray, k: float = 1.0) -> np.ndarray:
    """Axis lengths (diameters) of the ``k``-sigma ellipsoid of per-axis one-sigma ``sigma_m``: ``2 k sigma``."""
    return 2.0 * k * np.asarray(sigma_m, dtype=float)
