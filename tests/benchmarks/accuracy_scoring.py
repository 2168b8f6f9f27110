"""Scoring localizer output against ground truth: per-tag errors and object-level errors.

Pure functions on numpy arrays, shared by ``bench_accuracy.py``'s simulated and real-data runs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrackFrame:
    """A straight track: origin and unit direction. 2D scores are taken in this frame."""

    origin_m: np.ndarray
    direction: np.ndarray

    def along_depth_m(self, xyz_m: np.ndarray) -> np.ndarray:
        """``(n, 2)``: coordinate along the track and distance from the track line.

        A single straight sweep cannot tell where around its line a tag is, so a 2D method is
        scored on exactly the two coordinates it can resolve.
        """
        rel = np.asarray(xyz_m, dtype=float).reshape(-1, 3) - self.origin_m
        along = rel @ self.direction
        depth = np.linalg.norm(rel - np.outer(along, self.direction), axis=1)
        return np.column_stack([along, depth])


def track_frame(antenna_xyz_m: np.ndarray) -> TrackFrame:
    """The best-fit line (principal axis) through antenna positions."""
    xyz = np.asarray(antenna_xyz_m, dtype=float).reshape(-1, 3)
    mean = xyz.mean(axis=0)
    _, _, vt = np.linalg.svd(xyz - mean, full_matrices=False)
    return TrackFrame(mean, vt[0])


def tag_errors_m(
    estimates: Mapping[str, np.ndarray], truth: Mapping[str, Sequence[float]], frame: TrackFrame | None
) -> tuple[list[str], np.ndarray]:
    """Signed error per scored axis for every estimated EPC that has a true position.

    3D (``frame`` None): ``estimate - truth`` in map x, y, z. 2D: along-track and depth errors.
    Returns the EPCs and an ``(n, 3)`` or ``(n, 2)`` array.
    """
    epcs = sorted(e for e in estimates if e in truth)
    dims = 3 if frame is None else 2
    if not epcs:
        return [], np.zeros((0, dims))
    est = np.array([estimates[e] for e in epcs], dtype=float)
    tru = np.array([truth[e] for e in epcs], dtype=float)
    if frame is None:
        return epcs, est - tru
    return epcs, frame.along_depth_m(est) - frame.along_depth_m(tru)


def percentiles(values: np.ndarray, q: Sequence[float] = (50, 80, 90)) -> np.ndarray:
    """Percentiles along axis 0 (NaN rows when empty)."""
    v = np.asarray(values, dtype=float)
    if v.shape[0] == 0:
        return np.full((len(q),) + v.shape[1:], np.nan)
    return np.percentile(v, q, axis=0)


def share_within(abs_errors_m: np.ndarray, limits_m: Sequence[float]) -> float:
    """Fraction of rows whose every axis is below its limit (the papers' "x % of tags" claims)."""
    e = np.asarray(abs_errors_m, dtype=float)
    if e.shape[0] == 0:
        return float("nan")
    return float(np.mean(np.all(e < np.asarray(limits_m, dtype=float), axis=1)))


def wrap_rad(angle_rad: np.ndarray) -> np.ndarray:
    return (np.asarray(angle_rad, dtype=float) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class ObjectScore:
    item_id: str
    centroid_error_m: float  # NaN when the method gave no item position
    array_centre_error_m: float  # NaN when none of the target array's tags was located
    up_axis_correct: bool | None  # None when the method gives no orientation
    yaw_error_rad: float  # NaN without orientation
    #: P of the most probable orientation candidate (NaN: the method gives no posterior)
    orientation_confidence: float = float("nan")
    #: whether the most probable candidate's up axis is the true one (None: no candidates)
    best_candidate_up_correct: bool | None = None
    #: candidates given but no orientation: the method said it does not know
    orientation_ambiguous: bool = False


def target_array(tags: Sequence[Mapping], reads_per_epc: Mapping[str, int]) -> list[str]:
    """EPCs of the item's array with the most reads in the pass: the one facing the antenna.

    3DLoc locates an object from its "target" tag array; the array the reader sees best is the
    natural common choice for every method, fixed by the pass and not by any method's output.
    """
    arrays: dict[str, list[str]] = {}
    for t in tags:
        if t.get("array") is not None:
            arrays.setdefault(str(t["array"]), []).append(str(t["epc"]).upper())
    if not arrays:
        return []
    best = max(sorted(arrays), key=lambda a: sum(reads_per_epc.get(e, 0) for e in arrays[a]))
    return arrays[best]


def score_object(
    item_id: str,
    target_epcs: Sequence[str],
    truth_tags: Mapping[str, Sequence[float]],
    truth_item: Mapping,
    tag_estimates: Mapping[str, np.ndarray],
    item_position_m: np.ndarray | None,
    item_orientation: object | None,
    orientation_candidates: Sequence = (),
) -> ObjectScore:
    """Centroid error, target-array-centre error, up axis and yaw for one object."""
    true_centroid = np.asarray(truth_item["position_m"], dtype=float)
    centroid_err = (
        float(np.linalg.norm(np.asarray(item_position_m) - true_centroid))
        if item_position_m is not None
        else float("nan")
    )
    located = [e for e in target_epcs if e in tag_estimates]
    if located:
        est_centre = np.mean([tag_estimates[e] for e in located], axis=0)
        true_centre = np.mean([truth_tags[e] for e in target_epcs], axis=0)
        array_err = float(np.linalg.norm(est_centre - true_centre))
    else:
        array_err = float("nan")
    up_ok: bool | None = None
    yaw_err = float("nan")
    truth_orientation = truth_item.get("orientation")
    if item_orientation is not None and truth_orientation is not None:
        up_ok = getattr(item_orientation, "up_axis", None) == truth_orientation["up_axis"]
        yaw_err = float(abs(wrap_rad(float(item_orientation.yaw_rad) - float(truth_orientation["yaw_rad"]))))
    confidence, best_ok = float("nan"), None
    if orientation_candidates and truth_orientation is not None:
        first = orientation_candidates[0]
        confidence = float(first.probability)
        best_ok = first.orientation.up_axis == truth_orientation["up_axis"]
    ambiguous = bool(orientation_candidates) and item_orientation is None
    return ObjectScore(item_id, centroid_err, array_err, up_ok, yaw_err, confidence, best_ok, ambiguous)
