"""Flip state, array roles and the target array from the tags' heights (3DLoc Sec. III-C-1, IV-C-1, Eq. 7).

Any orientation of a box is ``R = Rz(alpha) F_up``: a flip ``F_up`` that turns the item axis
``up_axis`` to map ``+z`` followed by a rotation ``alpha`` about map ``z``. A tag's height
``z_o + (R o_i)_z = z_o + (F_up o_i)_z`` does not depend on ``alpha``, so the vertical sweep's
heights alone tell the flip state apart: this is the paper's comparison of the arrays' height
patterns (the top/bottom array level at the extreme height, one array level in the middle, one
spread out), generalised to any layout by scoring all six flip states against the heights the
layout predicts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

UP_AXES: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")

_FLIPS: dict[str, np.ndarray] = {
    "+z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "+x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "-x": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
    "+y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
}

Role = str  # "side", "top", "bottom", "vertical" or "other"


def flip_matrix(up_axis: str) -> np.ndarray:
    """The rotation ``F_up`` that turns item axis ``up_axis`` to map ``+z`` (the smallest such turn)."""
    return _FLIPS[up_axis].copy()


def relative_heights(offsets_m: np.ndarray) -> np.ndarray:
    """Height of each tag above the centroid under each flip state, ``(F_up o_i)_z``.

    Parameters
    ----------
    offsets_m : (n, 3) array
        Tag offsets in the item frame (``layout.json`` ``offset_m``).

    Returns
    -------
    (6, n) array, rows in :data:`UP_AXES` order.
    """
    o = np.asarray(offsets_m, dtype=float).reshape(-1, 3)
    return np.stack([_FLIPS[u][2] @ o.T for u in UP_AXES])


@dataclass(frozen=True)
class FlipFit:
    """The flip state that best explains the tags' heights, and how clearly it wins."""

    up_axis: str
    centroid_z_m: float
    cost_m2: np.ndarray
    ambiguous: bool
    residual_m: np.ndarray

    @property
    def margin(self) -> float:
        """Second-best cost over the best: how many times worse the runner-up explains the heights."""
        c = np.sort(self.cost_m2)
        return float(c[1] / max(c[0], 1e-300))


def fit_flip_state(
    z_hat_m: np.ndarray,
    offsets_m: np.ndarray,
    outlier_m: float = 0.1,
    noise_floor_m: float = 0.01,
    min_cost_ratio: float = 1.25,
) -> FlipFit:
    """Score the six flip states against the measured tag heights (Sec. IV-C-1, Algorithm 2 l. 2-4).

    For flip state ``u`` the heights should be ``z_hat_i = z_o + h_ui``; ``z_o`` is the median of
    ``z_hat_i - h_ui`` and the cost is a truncated sum of squares ``sum min(r_i^2, outlier^2)``, so one
    tag ruined by multipath costs at most ``outlier^2`` instead of deciding the flip.

    Parameters
    ----------
    z_hat_m : (n,) array
        Heights of the tags from the vertical sweep (foot points of Eq. 4).
    offsets_m : (n, 3) array
        The same tags' layout offsets.
    outlier_m : float
        Residual beyond which a tag is treated as an outlier.
    noise_floor_m : float
        Height noise below which costs are not told apart.
    min_cost_ratio : float
        The runner-up must cost at least this many times the winner (with the winner's cost floored
        at ``n * noise_floor^2``), else the flip state is ambiguous.

    Returns
    -------
    FlipFit
    """
    z = np.asarray(z_hat_m, dtype=float)
    h = relative_heights(offsets_m)
    z_o = np.median(z[None, :] - h, axis=1)
    r = z[None, :] - h - z_o[:, None]
    cost = np.minimum(r * r, outlier_m**2).sum(axis=1)
    best, second = np.argsort(cost)[:2]
    floor = z.shape[0] * noise_floor_m**2
    ambiguous = bool(cost[second] < min_cost_ratio * max(cost[best], floor))
    return FlipFit(UP_AXES[best], float(z_o[best]), cost, ambiguous, r[best])


def array_roles(
    offsets_by_array: Mapping[str, np.ndarray], up_axis: str, level_tolerance_m: float = 0.01
) -> dict[str, Role]:
    """The role each array plays under a flip state (Sec. III-C-1).

    ``side``: all tags at one height on a vertical face, spread horizontally - the paper's target
    array; ``top``/``bottom``: level and at the highest/lowest tag height of the item; ``vertical``:
    spread in height and not horizontally (its projection on the X-Y plane is one point, useless for
    the rotation angle); ``other``: anything else a free layout produces.
    """
    heights = {a: relative_heights(o)[UP_AXES.index(up_axis)] for a, o in offsets_by_array.items()}
    all_h = np.concatenate(list(heights.values()))
    hi, lo = all_h.max(), all_h.min()
    f = flip_matrix(up_axis)
    roles: dict[str, Role] = {}
    for a, o in offsets_by_array.items():
        h = heights[a]
        xy = (np.asarray(o, dtype=float) @ f.T)[:, :2]
        h_spread = float(np.ptp(h))
        xy_spread = float(np.max(np.linalg.norm(xy - xy.mean(axis=0), axis=1))) if len(xy) else 0.0
        if h_spread <= level_tolerance_m and xy_spread > level_tolerance_m:
            if hi - lo > level_tolerance_m and h.mean() >= hi - level_tolerance_m:
                roles[a] = "top"
            elif hi - lo > level_tolerance_m and h.mean() <= lo + level_tolerance_m:
                roles[a] = "bottom"
            else:
                roles[a] = "side"
        elif xy_spread <= level_tolerance_m:
            roles[a] = "vertical"
        else:
            roles[a] = "other"
    return roles


_ROLE_PREFERENCE = {"side": 0, "top": 1, "bottom": 1, "other": 2, "vertical": 3}


def choose_target_array(roles: Mapping[str, Role], usable_tags: Mapping[str, int]) -> str | None:
    """The target array (Sec. IV-C-1): a ``side`` array, the paper's choice.

    Falls back, in order, to a ``top``/``bottom`` array (the paper notes either level array fixes the
    rotation angle) and to a free-layout array with horizontal extent; ``vertical`` arrays are never
    chosen. Only arrays with at least two usable tags (read on the horizontal sweep) qualify; among
    equals the one with more usable tags wins, then the name.
    """
    ranked = sorted(
        (a for a, r in roles.items() if r != "vertical" and usable_tags.get(a, 0) >= 2),
        key=lambda a: (_ROLE_PREFERENCE[roles[a]], -usable_tags.get(a, 0), a),
    )
    return ranked[0] if ranked else None


def array_center_height(z_hat_m: np.ndarray, rel_heights_m: np.ndarray) -> float:
    """Height of the target array's centre, Eq. 7: ``z_c = sum z_hat_i / n``.

    ``rel_heights_m`` are the tags' heights relative to the array centre under the chosen flip; they
    are zero for a level array, where this is exactly Eq. 7, and let the same mean serve any array.
    """
    return float(np.mean(np.asarray(z_hat_m, dtype=float) - np.asarray(rel_heights_m, dtype=float)))
