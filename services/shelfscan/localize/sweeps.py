"""Finding the straight sweeps of an antenna's trajectory from the positions of its reads.

Localizers reason about straight runs (MRL's track, 3DLoc's vertical and horizontal scans), but
robots report a trajectory: a sequence of timed antenna positions that turns corners, stops,
reverses on a lift. This module cuts it into straight, monotonic runs:

1. thin the trajectory to points ``resolution_m`` apart along the path (stops collapse to a point);
2. split it recursively where it leaves a straight line by more than ``tolerance_m``
   (Douglas-Peucker on the time-ordered points);
3. split each straight piece where the motion along it reverses by more than ``tolerance_m``;
4. keep pieces at least ``min_length_m`` long, each fitted with a least-squares line.
"""

from __future__ import annotations

import numpy as np

from shelfscan.localize.api import Sweep, SweepKind

_Z = np.array([0.0, 0.0, 1.0])
_KIND_TOLERANCE_RAD = np.deg2rad(20.0)


def thin_by_path(xyz_m: np.ndarray, resolution_m: float) -> np.ndarray:
    """Indices of points kept so that consecutive kept points are about ``resolution_m`` apart.

    A point is kept when the path has moved at least ``resolution_m`` from the last kept point
    (measured straight); the last point is always kept.
    """
    n = xyz_m.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    step = np.linalg.norm(np.diff(xyz_m, axis=0), axis=1)
    path_m = np.concatenate([[0.0], np.cumsum(step)])
    bins = np.floor(path_m / resolution_m).astype(np.int64)
    keep = np.flatnonzero(np.diff(bins, prepend=-1) != 0)
    if keep[-1] != n - 1:
        keep = np.append(keep, n - 1)
    return keep


def split_straight(xyz_m: np.ndarray, tolerance_m: float) -> list[tuple[int, int]]:
    """Douglas-Peucker breakpoints: index ranges ``[i, j]`` (inclusive) that are straight."""
    pieces: list[tuple[int, int]] = []
    stack = [(0, xyz_m.shape[0] - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            pieces.append((i, j))
            continue
        chord = xyz_m[j] - xyz_m[i]
        length = np.linalg.norm(chord)
        rel = xyz_m[i : j + 1] - xyz_m[i]
        if length < 1e-9:
            dist = np.linalg.norm(rel, axis=1)
        else:
            dist = np.linalg.norm(np.cross(rel, chord / length), axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tolerance_m and 0 < k < j - i:
            stack.append((i + k, j))
            stack.append((i, i + k))
        else:
            pieces.append((i, j))
    return sorted(pieces)


def split_reversals(along_m: np.ndarray, tolerance_m: float) -> list[tuple[int, int]]:
    """Index ranges over which ``along_m`` is monotonic, ignoring wiggles below ``tolerance_m``."""
    n = along_m.shape[0]
    pieces = []
    start, extreme, direction = 0, 0, 0
    for k in range(1, n):  # runs over thinned points only: one per centimetre of path
        if direction == 0:
            if abs(along_m[k] - along_m[start]) > tolerance_m:
                direction, extreme = (1 if along_m[k] > along_m[start] else -1), k
        elif direction * (along_m[k] - along_m[extreme]) >= 0:
            extreme = k
        elif direction * (along_m[extreme] - along_m[k]) > tolerance_m:
            pieces.append((start, extreme))
            start, extreme, direction = extreme, k, -direction
    pieces.append((start, n - 1))
    return pieces


def fit_line(xyz_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares line through points: (centroid, unit direction, RMS distance from the line)."""
    centroid = xyz_m.mean(axis=0)
    _, s, vt = np.linalg.svd(xyz_m - centroid, full_matrices=False)
    direction = vt[0]
    residual = np.sqrt(max(0.0, float(np.sum(s[1:] ** 2))) / max(1, xyz_m.shape[0]))
    return centroid, direction, residual


def sweep_kind(direction: np.ndarray) -> SweepKind:
    elevation = np.arcsin(np.clip(abs(direction @ _Z), 0.0, 1.0))
    if elevation > np.pi / 2 - _KIND_TOLERANCE_RAD:
        return "vertical"
    if elevation < _KIND_TOLERANCE_RAD:
        return "horizontal"
    return "oblique"


def sweep_up(direction: np.ndarray, boresight: np.ndarray) -> np.ndarray:
    """The sweep's ``up`` vector (see :class:`~shelfscan.localize.api.Sweep`)."""
    if sweep_kind(direction) != "vertical":
        up = _Z - (_Z @ direction) * direction
        return up / np.linalg.norm(up)
    if np.all(np.isfinite(boresight)):
        up = np.cross(direction, boresight)
        if np.linalg.norm(up) > 1e-6:
            return up / np.linalg.norm(up)
    # a vertical sweep with no boresight: any horizontal perpendicular, chosen deterministically
    up = np.cross(direction, np.array([1.0, 0.0, 0.0]))
    return up / np.linalg.norm(up)


def straight_runs(
    t_kept_s: np.ndarray, xyz_kept_m: np.ndarray, tolerance_m: float
) -> list[tuple[float, float]]:
    """Steps 2-3 on the thinned points (in time order): the ``(t0, t1)`` of each straight, monotonic run."""
    runs: list[tuple[float, float]] = []
    for i, j in split_straight(xyz_kept_m, tolerance_m):
        _, direction, _ = fit_line(xyz_kept_m[i : j + 1])
        along = xyz_kept_m[i : j + 1] @ direction
        for a, b in split_reversals(along, tolerance_m):
            if b <= a:  # thinned points are distinct reads in time order: an empty run
                continue
            runs.append((float(t_kept_s[i + a]), float(t_kept_s[i + b])))
    return runs


def sweep_of_run(
    t0: float,
    t1: float,
    points_m: np.ndarray,
    boresights: np.ndarray,
    *,
    antenna_port: int,
    reader_id: str | None,
    sweep_id: int,
    min_length_m: float,
) -> Sweep | None:
    """Step 4 for one run: the sweep fitted to every raw read in ``[t0, t1]`` (``points_m`` and
    ``boresights`` in time order), or None when it is shorter than ``min_length_m``."""
    centroid, d, rms = fit_line(points_m)
    if (points_m[-1] - points_m[0]) @ d < 0:
        d = -d
    s = (points_m - centroid) @ d
    length = float(s.max() - s.min())
    if length < min_length_m:
        return None
    start = centroid + s.min() * d
    finite = np.all(np.isfinite(boresights), axis=1)
    if finite.any():
        mean_b = boresights[finite].mean(axis=0)
        mean_b = mean_b / max(np.linalg.norm(mean_b), 1e-12)
    else:
        mean_b = np.full(3, np.nan)
    return Sweep(
        sweep_id=sweep_id,
        antenna_port=antenna_port,
        reader_id=reader_id,
        t_start_s=float(t0),
        t_end_s=float(t1),
        start_m=start,
        direction=d,
        length_m=length,
        up=sweep_up(d, mean_b),
        boresight=mean_b,
        kind=sweep_kind(d),
        rms_offset_m=float(rms),
    )


def find_sweeps(
    t_s: np.ndarray,
    antenna_xyz_m: np.ndarray,
    boresight_xyz: np.ndarray,
    *,
    antenna_port: int,
    reader_id: str | None,
    first_id: int = 0,
    resolution_m: float = 0.01,
    tolerance_m: float = 0.03,
    min_length_m: float = 0.10,
) -> list[Sweep]:
    """The straight sweeps of one antenna, from its reads' times and positions (any order).

    :mod:`shelfscan.localize.sweep_stream` computes the same from a pass streamed in time order.
    """
    order = np.argsort(t_s, kind="stable")
    t_s, xyz_m, bore = t_s[order], antenna_xyz_m[order], boresight_xyz[order]
    if t_s.shape[0] < 2:
        return []
    kept = thin_by_path(xyz_m, resolution_m)
    if kept.shape[0] < 2:
        return []
    sweeps: list[Sweep] = []
    for t0, t1 in straight_runs(t_s[kept], xyz_m[kept], tolerance_m):
        # widen to the raw reads up to the neighbouring thinned points, so no read is lost
        in_run = (t_s >= t0) & (t_s <= t1)
        sweep = sweep_of_run(
            t0,
            t1,
            xyz_m[in_run],
            bore[in_run],
            antenna_port=antenna_port,
            reader_id=reader_id,
            sweep_id=first_id + len(sweeps),
            min_length_m=min_length_m,
        )
        if sweep is not None:
            sweeps.append(sweep)
    return sweeps
