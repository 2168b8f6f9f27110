"""One item with tag arrays: Algorithm 2 of 3DLoc, from its tags' AoA lines to a centroid and an orientation.

The vertical sweep's heights score the flip states (lines 2-4, ``arrays.fit_flip_state``); each
flip state worth trying gets its Eq. 8 pose (:func:`~.flip_pose.pose_for_flip`); one is chosen
(:mod:`.pose_choice`); Eq. 9 gives the centroid. With the rigid refinement the estimate carries the
posterior over the flip states (:mod:`.orientation_posterior`), and below
``orientation_min_probability`` no orientation, only those candidates: the box keeps its position.
Every failure is an item-level "not located" with the reason.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from shelfscan.localize.api import (
    ItemEstimate,
    ItemLayout,
    NotLocated,
    Orientation,
    OrientationCandidate,
    PassCalibration,
    ReadGroup,
    Sweep,
    TagLayout,
)

from .arrays import UP_AXES, fit_flip_state
from .centroid import object_centroid, quaternion_xyzw, up_axis_of, yaw_of
from .flip_pose import FlipPose, pose_for_flip, tags_by_array
from .params import MIN_SIGMA_M, ThreeDLocParams
from .pose_choice import choose_by_horizontal, refine_poses
from .sweeps import TagLine

#: an item whose worst axis has a larger sigma than this is "poor"
POOR_SIGMA_M = 0.1


@dataclass(frozen=True)
class ItemPose:
    """A located item: its estimate (with orientation) and the rotation that places its tags."""

    estimate: ItemEstimate
    rotation: np.ndarray  # (3, 3) item to map


@dataclass(frozen=True)
class FlipCandidates:
    """What the vertical sweep's heights say about the flip state."""

    heard: list[TagLayout]  # array tags located on the vertical sweep
    z_hat: np.ndarray  # their heights
    decided: list[str]  # the flip states the heights allow (best first)
    tried: list[str]  # the flip states to carry through Eq. 8


def _unusable(item: ItemLayout, tags: list[TagLayout], vertical, horizontal) -> str | None:
    if not tags:
        return (
            "the item has no tag arrays in layout.json (tags[].array/index); 3dloc needs them, mrl does not"
        )
    if not vertical:
        return "the pass has no vertical sweep, which 3dloc needs for the tags' heights (Sec. III-C-1)"
    if not horizontal:
        return "the pass has no horizontal sweep, which 3dloc needs for the X-Y position (Sec. IV-C-2)"
    return None


def flip_candidates(
    tags: Sequence[TagLayout], v_lines: Mapping[str, TagLine], p: ThreeDLocParams
) -> FlipCandidates | str:
    """Algorithm 2, lines 2-4: the flip states the tags' heights allow, or why they allow none."""
    heard = [t for t in tags if t.epc in v_lines]
    n_arrays_heard = len({t.array for t in heard})
    if len(heard) < 3 or n_arrays_heard < 2:
        return (
            f"only {len(heard)} tags in {n_arrays_heard} arrays were located on the vertical sweep; "
            "the flip state needs at least 3 tags in 2 arrays"
        )
    z_hat = np.array([v_lines[t.epc].foot_xyz_m()[2] for t in heard])
    offsets = np.array([t.offset_m for t in heard])
    flip = fit_flip_state(z_hat, offsets, p.height_outlier_m, min_cost_ratio=p.flip_min_cost_ratio)
    order = np.argsort(flip.cost_m2)
    floor = len(heard) * 0.01**2
    decided = [
        UP_AXES[k]
        for k in order
        if flip.cost_m2[k] <= p.flip_candidate_ratio * max(flip.cost_m2[order[0]], floor)
    ]
    if not p.verify_flip_on_horizontal:
        if flip.ambiguous:
            return (
                f"the tags' heights do not decide the flip state: up {UP_AXES[order[0]]} and "
                f"{UP_AXES[order[1]]} fit about equally (costs {flip.cost_m2[order[0]]:.2e} and "
                f"{flip.cost_m2[order[1]]:.2e} m^2)"
            )
        decided = [flip.up_axis]
    tried = decided
    if p.refine == "rigid_phase" and p.verify_flip_on_horizontal and p.refine_all_flips:
        # Multipath bends the vertical profiles enough that the true flip state can fall outside
        # flip_candidate_ratio; the rigid likelihood tells all six apart (a wrong one puts tags on
        # the wrong faces).
        tried = [UP_AXES[k] for k in order]
    return FlipCandidates(heard, z_hat, decided, tried)


def _horizontal_sigma_m(pose: FlipPose, flips: FlipCandidates, p: ThreeDLocParams) -> np.ndarray:
    """Per-axis sigma of an Eq. 8 pose: the fit's x-y and angle (through the lever arm), z from the heights."""
    fit, rotation = pose.fit, pose.rotation
    position = pose.centroid_m
    lever = np.linalg.norm((rotation @ pose.array_offset)[:2])
    sigma_xy = np.sqrt(fit.sigma_xy_m**2 + (lever * fit.sigma_alpha_rad) ** 2)
    offsets = np.array([t.offset_m for t in flips.heard])
    r_z = flips.z_hat - position[2] - (offsets @ rotation.T)[:, 2]
    r_z = r_z[np.abs(r_z) < p.height_outlier_m]
    sigma_z = float(np.std(r_z) / np.sqrt(len(r_z))) if len(r_z) > 1 else np.nan
    sigma = np.array([*sigma_xy, sigma_z])
    return np.where(np.isfinite(sigma), np.maximum(sigma, MIN_SIGMA_M), 1.0)


def locate_item(
    item: ItemLayout,
    vertical: Sequence[Sweep],
    horizontal: Sequence[Sweep],
    v_lines: Mapping[str, TagLine],
    h_lines: Mapping[str, TagLine],
    p: ThreeDLocParams,
    groups: Sequence[ReadGroup] = (),
    calibration: PassCalibration | None = None,
) -> ItemPose | NotLocated:
    """Algorithm 2 for one item: its centroid, orientation, sigma and quality, or why not."""

    def fail(reason: str) -> NotLocated:
        return NotLocated(item.item_id, reason, kind="item")

    tags = [t for t in item.tags if t.array is not None]
    reason = _unusable(item, tags, vertical, horizontal)
    if reason is not None:
        return fail(reason)
    flips = flip_candidates(tags, v_lines, p)
    if isinstance(flips, str):
        return fail(flips)
    by_array = tags_by_array(tags)
    poses: list[FlipPose] = []
    reasons: list[str] = []
    for up in flips.tried:
        pose = pose_for_flip(item, by_array, up, flips.heard, flips.z_hat, vertical, v_lines, h_lines, p)
        (reasons if isinstance(pose, str) else poses).append(pose)
    if not poses:
        return fail(reasons[0])
    covariance_m2 = None
    candidates: tuple[OrientationCandidate, ...] = ()
    if p.refine == "rigid_phase":
        refined = refine_poses(tags, poses, groups, p, calibration if p.use_calibration else None)
        if isinstance(refined, str):
            return fail(refined)
        chosen, best = refined.best
        candidates = tuple(
            OrientationCandidate(_orientation(r.rotation), float(prob))
            for r, prob in zip(refined.refined, refined.probability)
            if prob >= p.orientation_candidate_min_probability
        )
        rotation, position, cov = best.rotation, best.centroid_m, best.centroid_cov_m2
        finite = bool(np.all(np.isfinite(cov)))
        sigma = np.sqrt(np.diag(cov)) if finite else np.full(3, np.nan)
        sigma = np.where(np.isfinite(sigma), np.maximum(sigma, p.refine_min_sigma_m), 1.0)
        if finite:
            # the floor raises the diagonal only: still a covariance, with sigma as its diagonal's root
            covariance_m2 = cov + np.diag(sigma**2 - np.diag(cov))
    else:
        chosen = choose_by_horizontal(poses, p)
        if isinstance(chosen, str):
            return fail(chosen)
        rotation = chosen.rotation
        position = object_centroid(chosen.fit.center_xyz_m, chosen.array_offset, rotation)
        sigma = _horizontal_sigma_m(chosen, flips, p)
    quality = "good"
    if chosen.n_used < chosen.n_target or len(flips.decided) > 1 or chosen.role != "side":
        quality = "fair"
    if np.max(sigma) > POOR_SIGMA_M:
        quality = "poor"
    orientation: Orientation | None = _orientation(rotation)
    if candidates and candidates[0].probability < p.orientation_min_probability:
        orientation = None  # ambiguous: the candidates say what it could be
    estimate = ItemEstimate(
        item.item_id,
        position,
        sigma,
        quality,
        orientation,
        covariance_m2=covariance_m2,
        orientation_candidates=candidates,
    )
    return ItemPose(estimate, rotation)


def _orientation(rotation: np.ndarray) -> Orientation:
    return Orientation(quaternion_xyzw(rotation), yaw_of(rotation), up_axis_of(rotation))
