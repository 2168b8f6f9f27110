"""Where a slot's tags are expected, and which slots are its neighbours: geometry of the plan.

A slot's goods face the aisle its robot drives; their tags sit on their aisle-facing sides. The
plan stands for them with a small grid of points per slot: along the track at 1/6, 1/2 and 5/6 of
the slot's width, at 1/4 and 1/2 of its height (goods stand on the level's deck and are lower than
the level), a quarter of the slot's depth behind its front plane (goods are pushed anywhere
between the front and the back; their front faces spread over the front half). These fractions
are the plan's assumptions, not measured from any preset.
"""

from __future__ import annotations

import numpy as np

ALONG_FRACTIONS = np.array([1.0 / 6.0, 0.5, 5.0 / 6.0])
HEIGHT_FRACTIONS = np.array([0.25, 0.5])
DEPTH_FRACTION = 0.25
#: boxes closer than this on one axis, overlapping on the others, are neighbours
TOUCH_M = 0.01


def leg_frames(start_xy_m: np.ndarray, end_xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction ``(L, 3)`` and unit left normal ``(L, 3)`` (horizontal) of each leg."""
    d = np.asarray(end_xy_m, float) - np.asarray(start_xy_m, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    direction = np.column_stack([d, np.zeros(d.shape[0])])
    left = np.column_stack([-d[:, 1], d[:, 0], np.zeros(d.shape[0])])
    return direction, left


def _corners(box_min_m: np.ndarray, box_max_m: np.ndarray) -> np.ndarray:
    """``(S, 8, 3)`` corners of axis-aligned boxes."""
    pick = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=bool)
    return np.where(pick[None], box_max_m[:, None, :], box_min_m[:, None, :])


def slot_points(
    box_min_m: np.ndarray,
    box_max_m: np.ndarray,
    leg_start_m: np.ndarray,
    direction: np.ndarray,
    left: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Tag points ``(S, K, 3)`` of each slot as seen from its leg, and the along-track unit ``(S, 3)``.

    ``leg_start_m`` ``(S, 3)`` (z 0), ``direction``/``left`` ``(S, 3)``: the leg each slot is
    planned from. The front plane is the slot's face nearest the leg's line; depth runs away from
    it (module docstring).
    """
    lo, hi = np.asarray(box_min_m, float), np.asarray(box_max_m, float)
    corners = _corners(lo, hi) - leg_start_m[:, None, :]
    lateral = np.einsum("skj,sj->sk", corners, left)
    along = np.einsum("skj,sj->sk", corners, direction)
    lat_lo, lat_hi = lateral.min(axis=1), lateral.max(axis=1)
    on_left = np.abs(lat_lo) <= np.abs(lat_hi)
    front = np.where(on_left, lat_lo, lat_hi)
    depth = np.where(on_left, 1.0, -1.0) * (lat_hi - lat_lo)
    a_lo, a_hi = along.min(axis=1), along.max(axis=1)
    a = a_lo[:, None] + (a_hi - a_lo)[:, None] * ALONG_FRACTIONS[None, :]  # (S, 3)
    z = lo[:, 2:3] + (hi[:, 2] - lo[:, 2])[:, None] * HEIGHT_FRACTIONS[None, :]  # (S, 2)
    lat = front + DEPTH_FRACTION * depth  # (S,)
    pts = (
        leg_start_m[:, None, None, :]
        + a[:, :, None, None] * direction[:, None, None, :]
        + lat[:, None, None, None] * left[:, None, None, :]
    )
    pts = np.broadcast_to(pts, (lo.shape[0], a.shape[1], z.shape[1], 3)).copy()
    pts[..., 2] = z[:, None, :]
    return pts.reshape(lo.shape[0], -1, 3), direction


def neighbours(box_min_m: np.ndarray, box_max_m: np.ndarray, group: np.ndarray) -> list[np.ndarray]:
    """For each slot, the indices of the slots of its group (aisle) whose boxes touch it.

    Touching: within ``TOUCH_M`` on at least one axis and overlapping by more than ``TOUCH_M`` on
    the other two (a shared face: the bay beside, the level above or below).
    """
    lo, hi = np.asarray(box_min_m, float), np.asarray(box_max_m, float)
    group = np.asarray(group)
    out: list[np.ndarray] = [np.zeros(0, dtype=np.int64)] * lo.shape[0]
    for g in np.unique(group):
        idx = np.flatnonzero(group == g)
        gap = np.maximum(lo[idx, None, :] - hi[None, idx, :], lo[None, idx, :] - hi[idx, None, :])
        touching = np.all(gap <= TOUCH_M, axis=2) & ((gap < -TOUCH_M).sum(axis=2) >= 2)
        np.fill_diagonal(touching, False)
        for row, i in enumerate(idx):
            out[i] = idx[touching[row]]
    return out
