"""Where to look for a tag: a box in a frame fitted to the antenna positions that read it.

The antenna positions' principal axes decide what the phases can resolve. Along a single
straight sweep the distances ``|p - a(s)|`` are unchanged by rotating ``p`` about the sweep line,
so only the along-track coordinate and the distance from the line are observable: the search is
2D, in the plane that holds the sweep and is perpendicular to the sweep's ``up`` axis (the
convention of ``shelfscan.localize.api.Sweep``, shared with the ``mrl`` plugin). When the antennas
span a plane (two antennas at different heights, or a vertical sweep beside a horizontal one) the
position is resolved in 3D up to the mirror image across that plane, and the boresight picks the
side. The depth range (``min_range_m`` .. ``max_range_m`` from the trajectory, on the boresight
side) stands for the read range of a UHF antenna.

Grid-search localizers (``hologram``, ``shelfml``) share it, so that every plugin searches the
same box for the same reads.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shelfscan.localize.api import Surface
from shelfscan.localize.sweeps import sweep_up

MAP_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SearchRegion:
    """An axis-aligned box in a local orthonormal frame ``map = origin + coords @ axes``.

    ``axes`` is ``(d, 3)`` with ``d`` = 2 (along track, depth) or 3 (along track, second in-plane
    axis, depth); ``unresolved_axis`` is the map direction the phases cannot resolve in 2D (the
    sweep's ``up``), None in 3D.
    """

    origin_m: np.ndarray
    axes: np.ndarray
    lower_m: np.ndarray
    upper_m: np.ndarray
    unresolved_axis: np.ndarray | None

    @property
    def dims(self) -> int:
        return int(self.axes.shape[0])

    def to_map(self, coords_m: np.ndarray) -> np.ndarray:
        """Local coordinates ``(m, d)`` to map positions ``(m, 3)``."""
        return self.origin_m + np.asarray(coords_m, dtype=np.float64).reshape(-1, self.dims) @ self.axes

    def to_local(self, xyz_m: np.ndarray) -> np.ndarray:
        return (np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3) - self.origin_m) @ self.axes.T


@dataclass(frozen=True)
class Aperture:
    """Principal axes of the antenna positions (rows of ``axes``, strongest first) and extents."""

    mean_m: np.ndarray
    axes: np.ndarray
    extent_m: np.ndarray


def antenna_aperture(antenna_xyz_m: np.ndarray, antenna: np.ndarray | None = None) -> Aperture:
    """Axes of the antenna positions: the direction of motion first, then the spread across it.

    The first axis is the principal axis (SVD) of the antenna that moved furthest, so that two
    stacked antennas 0.7 m apart on a 1 m track still get the track as their first axis (the
    principal axis of all positions together could be the vertical). The second and third axes
    are the principal axes of all positions with the first component removed.

    Parameters
    ----------
    antenna_xyz_m : (n, 3) float, n >= 1
    antenna : (n,) int, optional
        Which antenna each position belongs to (default: one antenna).
    """
    xyz = np.asarray(antenna_xyz_m, dtype=np.float64).reshape(-1, 3)
    which = np.zeros(xyz.shape[0], dtype=np.int64) if antenna is None else np.asarray(antenna)
    mean = xyz.mean(axis=0)
    best_extent, u1 = -1.0, np.array([1.0, 0.0, 0.0])
    for a in np.unique(which):
        own = xyz[which == a]
        own = own - own.mean(axis=0)
        _, _, vt = np.linalg.svd(own, full_matrices=False)
        extent = float(np.ptp(own @ vt[0]))
        if extent > best_extent:
            best_extent, u1 = extent, vt[0]
    if u1 @ np.array([1.0, 1e-3, 1e-6]) < 0:  # SVD's sign is arbitrary; the frame should not be
        u1 = -u1
    centred = xyz - mean
    across = centred - np.outer(centred @ u1, u1)
    _, _, vt = np.linalg.svd(across, full_matrices=False)
    u2 = vt[0] - (vt[0] @ u1) * u1
    if np.linalg.norm(u2) < 1e-9:  # all positions on the first axis: any perpendicular
        u2 = np.cross(u1, MAP_UP if abs(u1 @ MAP_UP) < 0.9 else np.array([1.0, 0.0, 0.0]))
    u2 /= np.linalg.norm(u2)
    axes = np.stack([u1, u2, np.cross(u1, u2)])
    proj = centred @ axes.T
    return Aperture(mean_m=mean, axes=axes, extent_m=proj.max(axis=0) - proj.min(axis=0))


def search_region(
    antenna_xyz_m: np.ndarray,
    boresight: np.ndarray | None,
    *,
    antenna: np.ndarray | None = None,
    aperture: Aperture | None = None,
    dims: int,
    min_range_m: float,
    max_range_m: float,
    along_margin_m: float,
    cross_margin_m: float,
) -> SearchRegion:
    """The box to search for a tag read from ``antenna_xyz_m``.

    Parameters
    ----------
    antenna_xyz_m : (n, 3) float
        Antenna positions of the tag's reads.
    antenna : (n,) int, optional
        Which antenna each position belongs to (see :func:`antenna_aperture`).
    aperture : Aperture, optional
        ``antenna_aperture(antenna_xyz_m, antenna)``, when the caller has it already (it decides
        ``dims`` from it), so the SVDs are not done twice.
    boresight : (3,) float or None
        Mean antenna boresight; picks the side of the trajectory. Unknown (None or NaN): the side
        ``up x direction`` (2D) or the plane normal closest to it (3D); in 2D both sides give the
        same likelihood, so the choice only names the answer.
    dims : 2 or 3
    min_range_m, max_range_m : float
        Depth range from the trajectory (line or plane).
    along_margin_m : float
        How far beyond the ends of the trajectory to look, along track.
    cross_margin_m : float
        3D only: how far beyond the antennas' span on the second in-plane axis (height) to look.
    """
    ap = aperture if aperture is not None else antenna_aperture(antenna_xyz_m, antenna)
    u1 = ap.axes[0]
    b = (
        None
        if boresight is None or not np.all(np.isfinite(boresight))
        else np.asarray(boresight, dtype=np.float64)
    )
    up = sweep_up(u1, np.full(3, np.nan) if b is None else b)
    default_side = np.cross(up, u1)
    if dims == 2:
        depth_axis = default_side
        if b is not None and depth_axis @ b < 0:
            depth_axis = -depth_axis
        axes = np.stack([u1, depth_axis])
        unresolved = up
    else:
        u2 = ap.axes[1] if ap.axes[1] @ up >= 0 else -ap.axes[1]
        normal = np.cross(u1, u2)
        ref = b if b is not None and abs(normal @ b) > 1e-6 else default_side
        if normal @ ref < 0:
            normal = -normal
        axes = np.stack([u1, u2, normal])
        unresolved = None
    local = (np.asarray(antenna_xyz_m, dtype=np.float64).reshape(-1, 3) - ap.mean_m) @ axes.T
    lower = np.empty(dims)
    upper = np.empty(dims)
    lower[0], upper[0] = local[:, 0].min() - along_margin_m, local[:, 0].max() + along_margin_m
    if dims == 3:
        lower[1], upper[1] = local[:, 1].min() - cross_margin_m, local[:, 1].max() + cross_margin_m
    depth = local[:, -1]
    lower[-1], upper[-1] = depth.max() + min_range_m, depth.min() + max_range_m
    if upper[-1] <= lower[-1]:
        upper[-1] = lower[-1] + (max_range_m - min_range_m)
    return SearchRegion(
        origin_m=ap.mean_m, axes=axes, lower_m=lower, upper_m=upper, unresolved_axis=unresolved
    )


def clip_behind_planes(
    region: SearchRegion,
    surfaces: Sequence[Surface],
    *,
    margin_m: float,
    max_tilt_deg: float = 30.0,
) -> SearchRegion:
    """``region`` with its far depth bound pulled in to the nearest of ``surfaces`` it looks
    through: no tag stands behind its shelf's metal back panel (the antenna reads nothing
    through it), so a peak there is an image of the tag, not the tag.

    A plane counts when it faces the search (its normal, toward the aisle, within
    ``max_tilt_deg`` of minus the depth axis), its extent (where given) spans the region's centre
    along the plane, and it lies beyond the region's near depth bound. With depth axis ``d`` and
    origin ``o``, the plane through ``q`` with normal ``n`` is reached at depth
    ``t = ((q - o) . n) / (d . n)``; the far bound becomes ``min(upper, t + margin_m)``.
    """
    d = region.axes[-1]
    centre = region.to_map(0.5 * (region.lower_m + region.upper_m))[0]
    upper = float(region.upper_m[-1])
    cos_min = float(np.cos(np.radians(max_tilt_deg)))
    for s in surfaces:
        n = np.asarray(s.normal_xyz, dtype=np.float64)
        facing = float(-(d @ n))
        if facing < cos_min:
            continue
        t = float(((np.asarray(s.point_m, dtype=np.float64) - region.origin_m) @ n) / (d @ n))
        if t <= region.lower_m[-1]:
            continue
        on_plane = centre - ((centre - s.point_m) @ n) * n
        lo, hi = np.asarray(s.min_m, dtype=np.float64), np.asarray(s.max_m, dtype=np.float64)
        inside = np.where(np.isfinite(lo), on_plane >= lo - margin_m, True) & np.where(
            np.isfinite(hi), on_plane <= hi + margin_m, True
        )
        if np.all(inside):
            upper = min(upper, t + margin_m)
    if upper >= region.upper_m[-1]:
        return region
    new_upper = region.upper_m.copy()
    new_upper[-1] = upper
    return SearchRegion(
        origin_m=region.origin_m,
        axes=region.axes,
        lower_m=region.lower_m,
        upper_m=new_upper,
        unresolved_axis=region.unresolved_axis,
    )
