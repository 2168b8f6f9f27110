"""Items against slots: containment, distance to a box, approach face."""

from __future__ import annotations

import numpy as np

# scipy.spatial (cKDTree) is imported in the functions that use it: it takes about 0.5 s, and CLI
# commands that never build a tree import this module too.


def containing_box(position_m: np.ndarray, box_min_m: np.ndarray, box_max_m: np.ndarray) -> int | None:
    """Index of the smallest box (rows of ``(n, 3)`` arrays) that contains the point, or None."""
    if box_min_m.shape[0] == 0:
        return None
    inside = np.all((box_min_m <= position_m) & (position_m <= box_max_m), axis=1)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return None
    volume = np.prod(box_max_m[idx] - box_min_m[idx], axis=1)
    return int(idx[np.argmin(volume)])


class BoxIndex:
    """Axis-aligned boxes (rows of ``(n, 3)`` corner arrays) with a k-d tree on their centres.

    A box that contains a point has its centre within its own half-diagonal of the point, so
    only the centres within the largest half-diagonal need testing: which box contains a point
    costs a tree query, not a scan of every box (a warehouse has tens of thousands).
    """

    def __init__(self, box_min_m: np.ndarray, box_max_m: np.ndarray) -> None:
        self.min_m = np.asarray(box_min_m, dtype=float).reshape(-1, 3)
        self.max_m = np.asarray(box_max_m, dtype=float).reshape(-1, 3)
        from scipy.spatial import cKDTree

        self.tree = cKDTree(0.5 * (self.min_m + self.max_m))
        half = 0.5 * np.linalg.norm(self.max_m - self.min_m, axis=1)
        #: the largest half-diagonal: a box reaches this far from its centre
        self.reach_m = float(half.max()) if half.size else 0.0

    def __len__(self) -> int:
        return int(self.min_m.shape[0])

    def containing(self, position_m: np.ndarray) -> int | None:
        """:func:`containing_box` over the boxes near the point: the same answer."""
        if len(self) == 0:
            return None
        point = np.asarray(position_m, dtype=float)
        near = np.asarray(
            sorted(self.tree.query_ball_point(point, self.reach_m * (1 + 1e-9))), dtype=np.int64
        )
        if near.size == 0:
            return None
        i = containing_box(point, self.min_m[near], self.max_m[near])
        return None if i is None else int(near[i])


def distance_to_box(
    position_m: np.ndarray, box_min_m: np.ndarray, box_max_m: np.ndarray
) -> tuple[float, np.ndarray]:
    """Euclidean distance from a point to an axis-aligned box (0 inside), and the offset vector
    from the nearest box point to the point."""
    nearest = np.clip(position_m, box_min_m, box_max_m)
    offset = np.asarray(position_m, dtype=float) - nearest
    return float(np.linalg.norm(offset)), offset


def quaternion_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``[x, y, z, w]`` (item frame -> map)."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def approach_normal(toward_m: np.ndarray, rotation: np.ndarray | None = None) -> np.ndarray:
    """The outward face normal (map frame) of a box that points most nearly along ``toward_m``.

    ``toward_m`` is the horizontal direction from the box to where it was read from (the aisle side);
    the faces' normals are the item axes ``+-R e_i``. An arm approaches along the negative of it.
    """
    r = np.eye(3) if rotation is None else rotation
    normals = np.concatenate([r.T, -r.T])  # rows: R e_x, R e_y, R e_z, then their negatives
    toward = np.asarray(toward_m, dtype=float)
    return normals[int(np.argmax(normals @ toward))]


#: candidate orientations whose approach normals are within this angle name one face direction
APPROACH_AGREEMENT_RAD = np.radians(10.0)


def agreed_approach_normal(toward_m: np.ndarray, rotations: list[np.ndarray]) -> np.ndarray | None:
    """The approach normal every candidate orientation gives, or None where they disagree.

    For an item whose orientation is ambiguous: a face toward the aisle is claimed only when
    every candidate's face toward the aisle has (within ``APPROACH_AGREEMENT_RAD``) the same
    outward normal; otherwise the arm cannot be told where to come from.
    """
    if not rotations:
        return None
    normals = np.array([approach_normal(toward_m, r) for r in rotations])
    if np.all(normals @ normals[0] >= np.cos(APPROACH_AGREEMENT_RAD)):
        return normals[0]
    return None
