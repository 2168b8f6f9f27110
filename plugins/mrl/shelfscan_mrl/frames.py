"""Sweep-line geometry: which side of a sweep the tag is on, and how two sweep lines sit.

The paper's frame has the (lower) antenna moving along +X from the origin, the tag on the +Y
side and Z up (Sec. 1.1). Here every sweep brings its own line (``Sweep.start_m``,
``Sweep.direction``), so those axes are built per sweep from the core's ``Sweep`` fields.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)


def side_unit(direction: np.ndarray, normal: np.ndarray, *hints: np.ndarray) -> np.ndarray:
    """Unit vector perpendicular to ``direction`` and ``normal``, on the antenna's boresight side.

    The tag lies in front of the antenna, so the first hint (the boresight) picks the side its
    dot product with is positive. A hint that is unknown (NaN, e.g. CSV passes without
    ``antenna_b*``) or nearly perpendicular to the side (cosine below 0.1: two antennas side by
    side looking past each other cannot tell above from below) is skipped for the next one; with
    none usable the side is ``normal x direction``, the convention of ``Sweep.up`` (for a
    horizontal sweep along +x with up +z that is +y, the paper's tag side).
    """
    side = _unit(np.cross(normal, direction))
    for hint in hints:
        if not np.all(np.isfinite(hint)) or np.linalg.norm(hint) == 0:
            continue
        cosine = float(side @ hint) / float(np.linalg.norm(hint))
        if abs(cosine) >= 0.1:
            return side if cosine > 0 else -side
    return side


def mean_boresight(sweep_boresight: np.ndarray, read_boresight_xyz: np.ndarray) -> np.ndarray:
    """The sweep's boresight, else the mean of the reads' boresights, else NaN."""
    if np.all(np.isfinite(sweep_boresight)):
        return np.asarray(sweep_boresight, dtype=float)
    finite = np.all(np.isfinite(read_boresight_xyz), axis=1)
    if finite.any():
        return read_boresight_xyz[finite].mean(axis=0)
    return np.full(3, np.nan)


class LinePair(NamedTuple):
    """Line B seen from line A (both straight sweeps)."""

    parallel: bool  # directions agree within the tolerance (either sense)
    sense: float  # +1 if B runs the same way as A, -1 if opposite
    along_offset_m: float  # B's start, as a coordinate along A
    separation_m: np.ndarray  # (3,) from A's line to B's line, perpendicular to A's direction


def line_pair(
    start_a_m: np.ndarray,
    direction_a: np.ndarray,
    start_b_m: np.ndarray,
    direction_b: np.ndarray,
    parallel_tolerance_rad: float,
) -> LinePair:
    """How sweep line B sits relative to sweep line A (Sec. 3.2's ``h``, generalised).

    The paper's two antennas are stacked exactly vertically, ``h`` apart. Here the separation is
    the component of ``start_b - start_a`` perpendicular to A's direction, in whatever direction
    it points.
    """
    cos_angle = float(direction_a @ direction_b)
    parallel = abs(cos_angle) >= np.cos(parallel_tolerance_rad)
    offset_m = np.asarray(start_b_m, dtype=float) - start_a_m
    along_offset_m = float(offset_m @ direction_a)
    separation_m = offset_m - along_offset_m * direction_a
    return LinePair(parallel, 1.0 if cos_angle >= 0 else -1.0, along_offset_m, separation_m)
