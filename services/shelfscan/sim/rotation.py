"""Rotations as matrices and ``(x, y, z, w)`` quaternions, and the orientation record of formats.md 4."""

from __future__ import annotations

import math

import numpy as np

#: item axes by name, for ``up_axis``
_AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0), "+z": (2, 1.0), "-z": (2, -1.0)}


def yaw_matrix(yaw_rad: np.ndarray) -> np.ndarray:
    """Rotation(s) about map z, shape ``(..., 3, 3)``."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def yaw_quaternion(yaw_rad: np.ndarray) -> np.ndarray:
    """``(x, y, z, w)`` of a rotation about z by ``yaw_rad``; shape ``(..., 4)``."""
    half = 0.5 * np.asarray(yaw_rad, dtype=float)
    z = np.zeros_like(half)
    return np.stack([z, z, np.sin(half), np.cos(half)], -1)


def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """``(x, y, z, w)`` with ``w >= 0`` of one rotation matrix (Shepperd's method)."""
    r = np.asarray(r, dtype=float)
    trace = np.trace(r)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = np.array([(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = np.zeros(4)
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
        q[3] = (r[k, j] - r[j, k]) / s
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def quaternion_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def up_axis_matrix(up_axis: str) -> np.ndarray:
    """A rotation that makes item axis ``up_axis`` point along map +z."""
    index, sign = _AXES[up_axis]
    target = np.zeros(3)
    target[index] = sign
    # Rodrigues' rotation taking `target` onto +z
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(target, z)
    c = float(target @ z)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def orientation_record(r: np.ndarray) -> dict:
    """formats.md section 4 orientation of an item whose frame is rotated into map by ``r``."""
    r = np.asarray(r, dtype=float)
    up_index = int(np.argmax(np.abs(r[2])))  # item axis with the largest map-z component
    up_axis = ("+" if r[2, up_index] > 0 else "-") + "xyz"[up_index]
    # heading: the first item axis that is not (nearly) vertical, projected on the floor
    heading_axis = r[:, 0] if abs(r[2, 0]) < 0.9 else r[:, 1]
    yaw_rad = float(np.arctan2(heading_axis[1], heading_axis[0]))
    return {
        "quaternion_xyzw": [round(float(v), 9) for v in matrix_to_quaternion(r)],
        "yaw_rad": round(yaw_rad, 9),
        "up_axis": up_axis,
    }


def yaw_orientation_record(yaw_rad: float) -> dict:
    """:func:`orientation_record` of an upright item turned by ``yaw_rad`` about map z (fast path)."""
    yaw = math.atan2(math.sin(yaw_rad), math.cos(yaw_rad))
    return {
        "quaternion_xyzw": [0.0, 0.0, round(math.sin(0.5 * yaw), 9), round(math.cos(0.5 * yaw), 9)],
        "yaw_rad": round(yaw, 9),
        "up_axis": "+z",
    }


def random_rotation(rng: np.random.Generator, up_axes: tuple[str, ...]) -> np.ndarray:
    """An item rotation: one of ``up_axes`` pointing up, then a uniform yaw about map z."""
    up_axis = up_axes[int(rng.integers(len(up_axes)))]
    yaw_rad = rng.uniform(0.0, 2.0 * np.pi)
    return yaw_matrix(np.array(yaw_rad)) @ up_axis_matrix(up_axis)
