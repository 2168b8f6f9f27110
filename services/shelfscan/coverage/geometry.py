"""Which slots a pass's antennas looked at: pure functions on numpy arrays.

A pass keeps its antennas' trajectory in its reads (formats.md section 1): every read carries the
antenna's position and boresight in ``map`` at that instant. A slot is **geometrically covered**
by a pass when some antenna pose ``(a, b)`` (position, unit boresight) has the slot's centre
``c`` within range and within the beam, and no opaque surface (a metal shelf back, a wall) lies
on the line of sight:

    |c - a| <= R                                            (range)
    angle(b, c - a) = arccos(b . (c - a) / |c - a|) <= theta  (beam half-width)
    no plane n . (x - p) = 0 within its bounds crosses the segment a -> c   (line of sight)

``R`` and ``theta`` are settings (``coverage_range_m``, ``coverage_beam_half_width_deg``; their
physical defaults are argued in docs/service.md). A pose without a boresight (a CSV pass
without ``antenna_b*``) is tested for range and line of sight only.

The pose x slot test is vectorized: a k-d tree (``scipy.spatial.cKDTree``) gives the pose/slot
pairs within range, the beam and line-of-sight tests run on those pairs at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# scipy.spatial (cKDTree) is imported in the functions that use it: it takes about 0.5 s, and CLI
# commands that never build a tree import this module too.

#: Antenna positions are merged onto this grid before testing (m): the robot moves about 1 mm
#: between reads, and 2 cm changes no slot's range or angle by more than 1.3 degrees at 0.9 m.
POSE_GRID_M = 0.02
#: Boresight components are merged onto this step (about 0.6 degrees).
BORESIGHT_STEP = 0.01
_HALF = np.int64(1 << 20)  # grid keys are offset by it, so they are never negative
#: Pairs tested against the opaque planes at once, and targets whose pairs are found at once
#: (both bound the memory of one step).
_PAIR_CHUNK = 200_000
_TARGET_CHUNK = 1_024


@dataclass(frozen=True)
class Occluders:
    """Opaque planes: ``point_m`` and unit ``normal`` (m, 3); extents ``min_m``/``max_m`` (m, 3),
    NaN on an axis where the plane is unbounded."""

    point_m: np.ndarray
    normal: np.ndarray
    min_m: np.ndarray
    max_m: np.ndarray

    @classmethod
    def none(cls) -> Occluders:
        empty = np.zeros((0, 3))
        return cls(empty, empty, empty, empty)

    def __len__(self) -> int:
        return int(self.point_m.shape[0])


@dataclass(frozen=True)
class SlotGeometry:
    """Per slot (S,): ``covered``; ``poses`` the number of (merged) poses that saw it;
    ``range_m`` and ``off_axis_rad`` of the nearest of those (NaN when none saw it;
    ``off_axis_rad`` NaN also when that pose had no boresight)."""

    covered: np.ndarray
    poses: np.ndarray
    range_m: np.ndarray
    off_axis_rad: np.ndarray


def thin_poses(xyz_m: np.ndarray, boresight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct poses of ``xyz_m`` (n, 3) and ``boresight`` (n, 3, NaN = unknown), merged onto
    a ``POSE_GRID_M`` grid and a ``BORESIGHT_STEP`` step: a pass's 10^5..10^7 reads become the
    places its antennas actually were. Returns the merged grid values, unit boresights (NaN rows
    where unknown), in the order of their keys (:func:`pose_keys`).
    """
    return poses_of_keys(*pose_keys(xyz_m, boresight))


def pose_keys(xyz_m: np.ndarray, boresight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct merged poses of :func:`thin_poses` as two integer keys each, sorted by
    ``(key_xyz, key_bore)``: the union of the keys of parts of a pass's reads (merged with
    :func:`merge_keys`) is the key set of the whole, so a pass can be thinned a chunk at a time.

    Each pose is packed into two integer keys, 21 bits per grid axis (+-21 km) and 8 bits per
    boresight component, and one lexsort finds the distinct ones: two int64 columns per read
    instead of the seven a row-wise ``np.unique`` would sort.
    """
    xyz = np.asarray(xyz_m, dtype=float).reshape(-1, 3)
    bore = np.asarray(boresight, dtype=float).reshape(-1, 3)
    if xyz.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    norm = np.linalg.norm(np.nan_to_num(bore), axis=1)
    known = np.all(np.isfinite(bore), axis=1) & (norm > 1e-9)
    grid = np.round(xyz / POSE_GRID_M).astype(np.int64)
    if np.abs(grid).max() >= _HALF:
        raise ValueError(f"antenna positions beyond +-{_HALF * POSE_GRID_M / 1000:.0f} km of the map origin")
    shifted = grid + _HALF
    key_xyz = (shifted[:, 0] << 42) | (shifted[:, 1] << 21) | shifted[:, 2]
    step = np.zeros((xyz.shape[0], 3), dtype=np.int64)
    step[known] = np.round(bore[known] / norm[known, None] / BORESIGHT_STEP).astype(np.int64) + 128
    # known components lie in 28..228, so an unknown boresight (all 0) is its own key, 0
    key_bore = (step[:, 0] << 16) | (step[:, 1] << 8) | step[:, 2]
    return merge_keys(key_xyz, key_bore)


def merge_keys(key_xyz: np.ndarray, key_bore: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct ``(key_xyz, key_bore)`` pairs, sorted by ``key_xyz`` then ``key_bore``."""
    order = np.lexsort((key_bore, key_xyz))
    a, b = key_xyz[order], key_bore[order]
    first = np.r_[True, (a[1:] != a[:-1]) | (b[1:] != b[:-1])] if a.size else np.zeros(0, bool)
    return a[first], b[first]


def poses_of_keys(key_xyz: np.ndarray, key_bore: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The merged positions and unit boresights (NaN rows where unknown) of :func:`pose_keys`' keys."""
    mask = np.int64((1 << 21) - 1)
    grid = np.column_stack([(key_xyz >> 42) & mask, (key_xyz >> 21) & mask, key_xyz & mask]) - _HALF
    out_xyz = grid.reshape(-1, 3) * POSE_GRID_M
    step = np.column_stack([(key_bore >> 16) & 255, (key_bore >> 8) & 255, key_bore & 255]).reshape(-1, 3)
    out_bore = np.full((key_bore.size, 3), np.nan)
    has = key_bore != 0
    direction = (step[has] - 128).astype(float)
    out_bore[has] = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    return out_xyz, out_bore


def off_axis_rad(boresight: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``arccos(b . d / |d|)`` per row for unit ``b`` (k, 3) and ``d`` (k, 3); NaN where ``b`` is
    unknown (NaN) or ``d`` is zero."""
    d = np.asarray(direction, dtype=float)
    norm = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("ij,ij->i", np.asarray(boresight, dtype=float), d) / norm
    return np.arccos(np.clip(cos, -1.0, 1.0))


def in_beam(
    antenna_xyz_m: np.ndarray,
    boresight: np.ndarray,
    target_xyz_m: np.ndarray,
    range_m: float,
    half_width_rad: float,
) -> np.ndarray:
    """(P, S) bool: pose ``p`` has target ``s`` within ``range_m`` and within ``half_width_rad`` of
    its boresight (poses without a boresight: range only). Dense, for small inputs and tests;
    :func:`slot_geometry` does the same through a k-d tree."""
    a = np.asarray(antenna_xyz_m, dtype=float).reshape(-1, 1, 3)
    b = np.asarray(boresight, dtype=float).reshape(-1, 1, 3)
    d = np.asarray(target_xyz_m, dtype=float).reshape(1, -1, 3) - a
    dist = np.linalg.norm(d, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(b * d, axis=2) / dist
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    known = np.all(np.isfinite(b), axis=2)
    return (dist <= range_m) & (~known | (angle <= half_width_rad) | (dist == 0.0))


def segments_blocked(
    start_m: np.ndarray, end_m: np.ndarray, occluders: Occluders, candidates: np.ndarray | None = None
) -> np.ndarray:
    """(k,) bool: the segment ``start -> end`` crosses one of the opaque planes within its bounds.

    With ``d0 = n . (start - p)`` and ``d1 = n . (end - p)``, the segment crosses the plane where
    ``d0 d1 < 0``, at ``x = start + t (end - start)``, ``t = d0 / (d0 - d1)``; it is blocked when
    ``x`` lies inside the plane's extent (1 mm tolerance; NaN bounds: unbounded). An end on the
    plane is not a crossing (a slot's back panel is its own boundary). ``candidates`` (k, K),
    plane indices per segment (-1: none), limits each segment to the planes near it.
    """
    a = np.asarray(start_m, dtype=float).reshape(-1, 3)
    e = np.asarray(end_m, dtype=float).reshape(-1, 3)
    k = a.shape[0]
    if len(occluders) == 0 or k == 0:
        return np.zeros(k, dtype=bool)
    if candidates is None:
        candidates = np.broadcast_to(np.arange(len(occluders)), (k, len(occluders)))
    valid = candidates >= 0
    idx = np.where(valid, candidates, 0)
    p, n = occluders.point_m[idx], occluders.normal[idx]  # (k, K, 3)
    d0 = np.einsum("kjc,kjc->kj", a[:, None, :] - p, n)
    d1 = np.einsum("kjc,kjc->kj", e[:, None, :] - p, n)
    crosses = valid & (d0 * d1 < 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(crosses, d0 / (d0 - d1), 0.0)
    x = a[:, None, :] + t[..., None] * (e - a)[:, None, :]
    lo, hi = occluders.min_m[idx], occluders.max_m[idx]
    inside = np.all((np.isnan(lo) | (x >= lo - 1e-3)) & (np.isnan(hi) | (x <= hi + 1e-3)), axis=2)
    return np.any(crosses & inside, axis=1)


def _near_planes(target_xyz_m: np.ndarray, occluders: Occluders, range_m: float) -> np.ndarray:
    """(S, K) indices of the planes whose extent comes within ``range_m`` of each target (-1 pads):
    only those can stand between the target and a pose in range."""
    if len(occluders) == 0:
        return np.full((target_xyz_m.shape[0], 0), -1, dtype=np.int64)
    lo = np.where(np.isnan(occluders.min_m), -np.inf, occluders.min_m)
    hi = np.where(np.isnan(occluders.max_m), np.inf, occluders.max_m)
    c = target_xyz_m[:, None, :]
    gap = np.maximum(0.0, np.maximum(lo[None] - c, c - hi[None]))  # (S, m, 3)
    box_near = np.linalg.norm(gap, axis=2) <= range_m
    plane_near = np.abs(np.einsum("smc,mc->sm", c - occluders.point_m[None], occluders.normal)) <= range_m
    near = box_near & plane_near
    width = int(near.sum(axis=1).max(initial=0))
    out = np.full((target_xyz_m.shape[0], width), -1, dtype=np.int64)
    rows, cols = np.nonzero(near)
    rank = np.arange(rows.size) - np.searchsorted(rows, rows)
    out[rows, rank] = cols
    return out


def slot_geometry(
    pose_xyz_m: np.ndarray,
    pose_boresight: np.ndarray,
    target_xyz_m: np.ndarray,
    range_m: float,
    half_width_rad: float,
    occluders: Occluders | None = None,
) -> SlotGeometry:
    """The coverage of each target (slot centre, (S, 3)) by the poses ((P, 3) positions, (P, 3)
    unit boresights, NaN unknown): the three tests of the module docstring on every pose/target
    pair within ``range_m``, ``_TARGET_CHUNK`` targets at a time (a warehouse's 10^4 slots and
    10^6 merged poses make 10^7 pairs: memory stays bounded)."""
    targets = np.asarray(target_xyz_m, dtype=float).reshape(-1, 3)
    poses = np.asarray(pose_xyz_m, dtype=float).reshape(-1, 3)
    bore = np.asarray(pose_boresight, dtype=float).reshape(-1, 3)
    s_count = targets.shape[0]
    count = np.zeros(s_count, dtype=np.int64)
    best_range = np.full(s_count, np.nan)
    best_angle = np.full(s_count, np.nan)
    if s_count == 0 or poses.shape[0] == 0:
        return SlotGeometry(count > 0, count, best_range, best_angle)
    occluders = occluders or Occluders.none()
    from scipy.spatial import cKDTree

    pose_tree = cKDTree(poses)
    for first in range(0, s_count, _TARGET_CHUNK):
        chunk = targets[first : first + _TARGET_CHUNK]
        near = _near_planes(chunk, occluders, range_m)
        pairs = cKDTree(chunk).sparse_distance_matrix(pose_tree, range_m, output_type="ndarray")
        slot, pose = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
        for start in range(0, slot.size, _PAIR_CHUNK):
            s, p = slot[start : start + _PAIR_CHUNK], pose[start : start + _PAIR_CHUNK]
            d = chunk[s] - poses[p]
            angle = off_axis_rad(bore[p], d)
            unknown = np.isnan(bore[p, 0])
            dist = np.linalg.norm(d, axis=1)
            ok = (dist <= range_m) & (unknown | (angle <= half_width_rad) | (dist == 0.0))
            s, p, angle, dist = s[ok], p[ok], angle[ok], dist[ok]
            if near.shape[1]:
                clear = ~segments_blocked(poses[p], chunk[s], occluders, near[s])
                s, angle, dist = s[clear], angle[clear], dist[clear]
            s = s + first
            np.add.at(count, s, 1)
            # the nearest seeing pose per target: sort by distance, keep the first of each target
            order = np.lexsort((dist, s))
            s, angle, dist = s[order], angle[order], dist[order]
            keep = np.r_[True, s[1:] != s[:-1]] if s.size else np.zeros(0, dtype=bool)
            s, angle, dist = s[keep], angle[keep], dist[keep]
            better = np.isnan(best_range[s]) | (dist < best_range[s])
            best_range[s[better]] = dist[better]
            best_angle[s[better]] = angle[better]
    return SlotGeometry(count > 0, count, best_range, best_angle)


def box_gaps_m(min_a: np.ndarray, max_a: np.ndarray, min_b: np.ndarray, max_b: np.ndarray) -> np.ndarray:
    """Euclidean gap between axis-aligned boxes row by row (0 where they touch or overlap):
    ``|max(0, lo_b - hi_a, lo_a - hi_b)|`` over the three axes."""
    gap = np.maximum(0.0, np.maximum(min_b - max_a, min_a - max_b))
    return np.linalg.norm(gap, axis=-1)


def neighbour_pairs(min_m: np.ndarray, max_m: np.ndarray, distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``(i, j)``, i != j, of the boxes (S, 3 corners) that lie within ``distance_m`` of each other:
    candidates from a k-d tree on the centres (radius ``distance_m`` plus the two largest
    half-diagonals), then the exact gap of :func:`box_gaps_m`."""
    lo, hi = np.asarray(min_m, dtype=float), np.asarray(max_m, dtype=float)
    if lo.shape[0] < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    centre = 0.5 * (lo + hi)
    reach = distance_m + np.linalg.norm(hi - lo, axis=1).max()
    from scipy.spatial import cKDTree

    candidates = cKDTree(centre).query_pairs(reach, output_type="ndarray")
    i, j = candidates[:, 0], candidates[:, 1]
    close = box_gaps_m(lo[i], hi[i], lo[j], hi[j]) <= distance_m
    i, j = i[close], j[close]
    return np.concatenate([i, j]), np.concatenate([j, i])


def points_near_boxes(
    points_m: np.ndarray, min_m: np.ndarray, max_m: np.ndarray, distance_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(box, point)`` index pairs of the points (n, 3) within ``distance_m`` of each box."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
    lo, hi = np.asarray(min_m, dtype=float), np.asarray(max_m, dtype=float)
    if pts.shape[0] == 0 or lo.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    centre = 0.5 * (lo + hi)
    reach = distance_m + 0.5 * np.linalg.norm(hi - lo, axis=1).max()
    from scipy.spatial import cKDTree

    near = cKDTree(centre).sparse_distance_matrix(cKDTree(pts), reach, output_type="ndarray")
    box, point = near["i"].astype(np.int64), near["j"].astype(np.int64)
    close = box_gaps_m(lo[box], hi[box], pts[point], pts[point]) <= distance_m
    return box[close], point[close]


def suspicious(
    covered: np.ndarray, own_read: np.ndarray, around_tags: np.ndarray, around_read: np.ndarray
) -> np.ndarray:
    """(S,) bool: geometrically covered, yet neither the slot's own tags nor any of the tags around
    it (its neighbour slots' and its reference tags, ``around_tags`` of them, ``around_read`` read)
    were read, though there were some to read: the reads do not confirm the geometry (a reader
    off, an antenna unplugged, a pose stream that lies)."""
    return (
        np.asarray(covered, dtype=bool)
        & (np.asarray(own_read) == 0)
        & (np.asarray(around_tags) > 0)
        & (np.asarray(around_read) == 0)
    )
