"""Choosing an item's flip state and pose among the :class:`~.flip_pose.FlipPose` candidates.

Either by the rigid phase likelihood (R3) of all array tags' reads (``refine = "rigid_phase"``,
ours: :func:`refine_poses`, with the nearest-lobe rule (R7) of :func:`nearest_depth_lobe`), or as
an extension of Sec. IV-C-1 by how well each pose explains every tag's horizontal point set
(:func:`choose_by_horizontal`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from shelfscan.localize.api import PassCalibration, ReadGroup, TagLayout

from .flip_pose import FlipPose
from .orientation_posterior import flip_posterior, likelihood_scale
from .params import ThreeDLocParams
from .rigid_refine import (
    RefinedPose,
    RigidReads,
    grid_peaks,
    item_rigid_reads,
    nearest_lobe,
    pose_frame,
    refine_item_pose,
    track_direction_xy,
)


def _search_box(p: ThreeDLocParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid half-widths, grid steps and local-search bounds per pose parameter of (R1, R2).

    Heights from the vertical sweep are good to a few cm (and tilts small): the grid spans the
    horizontal position and yaw only, the local searches all parameters within bounds.
    """
    yaw = np.radians(p.refine_yaw_range_deg)
    yaw_step = np.radians(p.refine_yaw_step_deg)
    if p.refine_yaw_range_deg >= 180.0:
        yaw = np.pi - yaw_step  # the full circle without counting +-pi twice
    half = [p.refine_radius_m, p.refine_radius_m, 0.0, yaw]
    step = [p.refine_step_m, p.refine_step_m, p.refine_step_m, yaw_step]
    bound = [p.refine_radius_m + 0.5 * p.refine_step_m] * 2 + [p.refine_height_m, np.pi]
    if p.refine_tilt:
        half += [0.0, 0.0]
        step += [np.radians(1.0)] * 2
        bound += [np.radians(p.refine_tilt_deg)] * 2
    return np.array(half), np.array(step), np.array(bound)


@dataclass(frozen=True)
class RefinedChoice:
    """The refined pose of every flip state compared, and the posterior over them (O2)."""

    poses: list[FlipPose]  # one per flip state, most probable first
    refined: list[RefinedPose]  # their refined poses; refined[0] after (R7)
    probability: np.ndarray  # (S,) P(flip state | reads), (O2)
    scale: float  # lambda of (O1)

    @property
    def best(self) -> tuple[FlipPose, RefinedPose]:
        return self.poses[0], self.refined[0]


def refine_poses(
    tags: Sequence[TagLayout],
    poses: Sequence[FlipPose],
    groups: Sequence[ReadGroup],
    p: ThreeDLocParams,
    calibration: PassCalibration | None = None,
) -> RefinedChoice | str:
    """Refine every flip state's Eq. 8 pose by the rigid phase likelihood (R3); the posterior over them.

    The flip states the heights leave open are told apart by the same likelihood: a wrong flip
    puts the tags on the wrong faces, and no yaw makes all of their phases agree. How strongly
    one is preferred is (O2) with the scale (O1) of the phase noise at the best pose. A reason
    string when the item's array tags have no phase reads. With the pass ``calibration`` a tag's
    calibrated reads through one antenna share one unknown phase across channels.
    """
    reads = item_rigid_reads(groups, [t.epc for t in tags], calibration)
    if reads.n == 0:
        return "no phase reads of the item's array tags"
    offsets = np.array([t.offset_m for t in tags])
    axes = np.array([np.zeros(3) if t.axis is None else np.asarray(t.axis, dtype=float) for t in tags])
    half, step, bound = _search_box(p)
    refined = []
    for pose in poses:
        frame = pose_frame(pose.centroid_m, pose.rotation, offsets, axes)
        pts, _ = grid_peaks(frame.pivot_m, frame.rel_m, reads, half, step, p.refine_coarse_read_step)
        refined.append(
            refine_item_pose(
                frame, reads, half, step, float(p.polarization_sign), starts=pts, bound_width=bound
            )
        )
    values = np.array([r.likelihood for r in refined])
    top = refined[int(np.argmax(values))].fit
    scale = likelihood_scale(top.n_effective, top.likelihood)
    probability = flip_posterior([r.fit.lobe_likelihoods for r in refined], scale)
    order = [int(k) for k in np.lexsort((-values, -probability))]
    best = refined[order[0]]
    if p.refine_depth_search_m > 0:
        best = nearest_depth_lobe(best, offsets, axes, reads, half, step, bound, p)
    return RefinedChoice(
        [poses[k] for k in order],
        [best, *(refined[k] for k in order[1:])],
        probability[order],
        scale,
    )


def nearest_depth_lobe(
    best: RefinedPose,
    offsets: np.ndarray,
    axes: np.ndarray,
    reads: RigidReads,
    half: np.ndarray,
    step: np.ndarray,
    bound: np.ndarray,
    p: ThreeDLocParams,
) -> RefinedPose:
    """(R7): grids nearer the track than ``best``, refined; the nearest lobe within the tolerance wins."""
    toward = track_direction_xy(best.centroid_m, reads.antenna_xyz_m)
    if not np.any(toward):
        return best
    # A wall's image keeps the box's orientation: these grids span yaw only two steps either way.
    half = half.copy()
    half[3] = min(half[3], 2.0 * step[3])
    lobes = [best]
    for shift_m in np.arange(p.refine_radius_m, p.refine_depth_search_m + 1e-9, p.refine_radius_m):
        frame = pose_frame(best.centroid_m + shift_m * toward, best.rotation, offsets, axes)
        # no starts given: refine_item_pose runs the grid itself
        lobes.append(
            refine_item_pose(
                frame,
                reads,
                half,
                step,
                float(p.polarization_sign),
                coarse_read_step=p.refine_coarse_read_step,
                bound_width=bound,
            )
        )
    depth_m = np.array([-float(r.centroid_m @ toward) for r in lobes])
    values = np.array([r.likelihood for r in lobes])
    return lobes[nearest_lobe(depth_m, values, p.refine_depth_lobe_tolerance)]


def choose_by_horizontal(poses: Sequence[FlipPose], p: ThreeDLocParams) -> FlipPose | str:
    """The flip state whose pose best explains every tag's horizontal point set (ours, after Sec. IV-C-1).

    A runner-up within ``flip_tie_ratio`` of the best cost leaves the flip state undecided.
    """
    costs = np.array([pose.all_cost for pose in poses])
    best = int(np.argmin(costs))
    if len(poses) > 1:
        runner_up = np.min(np.delete(costs, best))
        if runner_up < p.flip_tie_ratio * costs[best]:
            return (
                f"neither the heights nor the horizontal sweep decide the flip state: up {poses[best].up} "
                f"and {poses[int(np.argsort(costs)[1])].up} fit about equally"
            )
    return poses[best]
