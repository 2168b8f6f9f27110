"""The front elevation of an aisle's rack faces: slots as boxes, items where they were found.

Pure geometry on numpy arrays, then SVG text. Map ``z`` is up; an aisle's direction ``u`` is a
principal axis of its slots' centres in the floor plane (an eigenvector of their 2x2 covariance),
``n = z x u`` its normal. Slots split into rack faces where their boxes' extents along ``n``
leave a gap wider than ``face_gap_m`` (an aisle is wider than that; the boxes of one face touch
across it). A face is drawn as seen from the aisle: the face on the ``+n`` side looking ``+n`` (the
viewer's right is ``+u``, since ``n x z = u``), the other looking ``-n`` (right is ``-u``).
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import quote

import numpy as np

#: pixels per metre of the drawing
SCALE_PX_M = 90.0
MARGIN_PX = 24.0
#: the slot decision's statuses, then coverage's (an item unread by the passes that covered its slot,
#: missing after enough of them, in a slot no pass covered, read but never located), then no slot
STATUSES = (
    "in_place",
    "misplaced",
    "uncertain",
    "unread",
    "missing",
    "not_covered",
    "not_located",
    "unassigned",
)


@dataclass(frozen=True)
class Face:
    """One rack face: the rows of its slots, and how map points project onto its drawing."""

    name: str
    rows: np.ndarray
    #: unit vector (map x, y) toward the viewer's right
    right_xy: np.ndarray
    #: the face's mean offset along the aisle normal, to assign items to the nearest face
    offset_m: float
    normal_xy: np.ndarray

    def project(self, points_m: np.ndarray) -> np.ndarray:
        """``(n, 3)`` map points -> ``(n, 2)`` drawing coordinates (metres right, metres up)."""
        p = np.atleast_2d(np.asarray(points_m, dtype=float))
        return np.column_stack([p[:, :2] @ self.right_xy, p[:, 2]])

    def sigma(self, sigma_m: np.ndarray) -> np.ndarray:
        """Per-axis sigmas ``(n, 3)`` -> ``(n, 2)`` sigmas along the drawing's axes (independent
        axes: ``var_right = (r_x s_x)^2 + (r_y s_y)^2``)."""
        s = np.atleast_2d(np.asarray(sigma_m, dtype=float))
        return np.column_stack([np.hypot(self.right_xy[0] * s[:, 0], self.right_xy[1] * s[:, 1]), s[:, 2]])


def principal_axes(centres_xy: np.ndarray) -> list[np.ndarray]:
    """The unit axes of the slot centres' 2x2 covariance, the larger spread first, each signed
    toward ``+x`` (else ``+y``); ``[+x, +y]`` when the centres do not spread."""
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    if len(centres_xy) >= 2:
        evals, evecs = np.linalg.eigh(np.cov(np.asarray(centres_xy, dtype=float).T))
        if evals[-1] > 1e-12:
            axes = [evecs[:, 1], evecs[:, 0]]
    return [-u if u[0] < -1e-9 or (abs(u[0]) <= 1e-9 and u[1] < 0) else u for u in axes]


def _split_across(lo_n: np.ndarray, hi_n: np.ndarray, gap_m: float) -> list[np.ndarray]:
    """Rows grouped into runs of boxes whose extents across the aisle (``[lo_n, hi_n]``) overlap or
    lie within ``gap_m`` of each other; one run is one face."""
    order = np.argsort(lo_n, kind="stable")
    groups, current, reach = [], [order[0]], hi_n[order[0]]
    for i in order[1:]:
        if lo_n[i] > reach + gap_m:
            groups.append(np.array(current))
            current, reach = [], -np.inf
        current.append(i)
        reach = max(reach, hi_n[i])
    groups.append(np.array(current))
    return groups


def rack_faces(min_m: np.ndarray, max_m: np.ndarray, face_gap_m: float = 0.6) -> list[Face]:
    """The faces of one aisle's slots (``(n, 3)`` box corners), ``+n`` side first.

    The aisle's direction ``u`` is the first principal axis of the slot centres along whose normal
    the boxes fall into two or more faces (boxes of one face touch across; faces stand an aisle
    apart): the major axis for a long aisle, the minor one for an aisle shorter than it is wide;
    the major axis when neither splits (an aisle with one face).
    """
    lo, hi = np.asarray(min_m, dtype=float), np.asarray(max_m, dtype=float)
    if len(lo) == 0:
        return []
    centres = 0.5 * (lo + hi)
    candidates = []
    for u in principal_axes(centres[:, :2]):
        n = np.array([-u[1], u[0]])
        # a box's extent along n: its four footprint corners projected
        corners = np.stack(
            [
                lo[:, :2],
                np.column_stack([lo[:, 0], hi[:, 1]]),
                hi[:, :2],
                np.column_stack([hi[:, 0], lo[:, 1]]),
            ]
        )
        along_n = corners @ n
        candidates.append((u, n, _split_across(along_n.min(axis=0), along_n.max(axis=0), face_gap_m)))
    u, n, groups = next((c for c in candidates if len(c[2]) >= 2), candidates[0])
    offsets = centres[:, :2] @ n
    means = np.array([offsets[g].mean() for g in groups])
    middle = 0.5 * (means.min() + means.max())
    faces = []
    for g, mean in sorted(zip(groups, means, strict=True), key=lambda gm: -gm[1]):
        looks_plus = len(groups) == 1 or mean > middle
        faces.append(
            Face(
                name=f"face {len(faces) + 1} ({'+' if looks_plus else '-'}n side)",
                rows=np.sort(g),
                right_xy=u if looks_plus else -u,
                offset_m=float(mean),
                normal_xy=n,
            )
        )
    return faces


def nearest_face(faces: Sequence[Face], position_m: Sequence[float]) -> int:
    """The index of the face nearest ``position_m`` across the aisle."""
    offset = float(np.asarray(position_m[:2], dtype=float) @ faces[0].normal_xy)
    return int(np.argmin([abs(offset - f.offset_m) for f in faces]))


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def face_svg(
    face: Face,
    slot_ids: Sequence[str],
    min_m: np.ndarray,
    max_m: np.ndarray,
    markers: Sequence[dict[str, Any]],
    *,
    item_href: str,
) -> str:
    """One face as an SVG element.

    ``markers``: ``{"item_id", "status", "position_m" | None, "sigma_m" | None, "slot_index" | None
    (the assigned slot's row in this face's slots, for the link and for items without a
    position), "note"}``. An item with a position is a dot inside its one-sigma ellipse; a
    misplaced one is joined to its assigned slot's centre by a dashed line; an item without a
    position is a hollow square in its assigned slot. ``item_href`` is formatted with ``item_id``.
    """
    lo, hi = np.asarray(min_m, dtype=float)[face.rows], np.asarray(max_m, dtype=float)[face.rows]
    corners = np.concatenate([face.project(lo), face.project(hi)])
    points = [m["position_m"] for m in markers if m["position_m"] is not None]
    drawn = np.concatenate([corners, face.project(np.array(points))]) if points else corners
    h0, z0 = drawn.min(axis=0)
    h1, z1 = drawn.max(axis=0)
    width = (h1 - h0) * SCALE_PX_M + 2 * MARGIN_PX
    height = (z1 - z0) * SCALE_PX_M + 2 * MARGIN_PX

    def px(hz: np.ndarray) -> np.ndarray:
        hz = np.atleast_2d(hz)
        return np.column_stack(
            [(hz[:, 0] - h0) * SCALE_PX_M + MARGIN_PX, (z1 - hz[:, 1]) * SCALE_PX_M + MARGIN_PX]
        )

    a, b = px(face.project(lo)), px(face.project(hi))
    left, right = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    top, bottom = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" class="elevation" viewBox="0 0 {width:.0f} {height:.0f}" '
        f'width="{width:.0f}" height="{height:.0f}" role="img" aria-label="{_esc(face.name)}">'
    ]
    boxes = np.column_stack([left, top, right - left, bottom - top, left + 3, top + 11]).tolist()
    for row, (x, y, w, h, label_x, label_y) in zip(face.rows.tolist(), boxes, strict=True):
        slot = _esc(slot_ids[row])
        out.append(
            f'<rect class="slot" data-slot-id="{slot}" x="{x:.1f}" y="{y:.1f}" '
            f'width="{w:.1f}" height="{h:.1f}"><title>{slot}</title></rect>'
            f'<text class="slot-label" x="{label_x:.1f}" y="{label_y:.1f}">{slot}</text>'
        )
    # every number of every mark at once; per marker only its text is put together
    marks = _mark_geometry(face, markers, px, (left, top, right, bottom))
    for m, (x, y, sx, sz, cx, cy), linked in zip(
        markers, marks.numbers.tolist(), marks.linked.tolist(), strict=True
    ):
        status, item = m["status"], _esc(m["item_id"])
        title = f"{item}: {status.replace('_', ' ')}" + (f"; {_esc(m['note'])}" if m.get("note") else "")
        head = (
            f'<a href="{_esc(item_href.format(item_id=quote(m["item_id"], safe="")))}" '
            f'class="item status-{status}" data-item-id="{item}" data-status="{status}">'
        )
        if m["position_m"] is None:
            out.append(
                f'{head}<rect class="mark" x="{x:.1f}" y="{y:.1f}" width="8" height="8">'
                f"<title>{title}</title></rect></a>"
            )
            continue
        link = (
            f'<line class="assigned-link" x1="{cx:.1f}" y1="{cy:.1f}" x2="{x:.1f}" y2="{y:.1f}"/>'
            f'<rect class="assigned" x="{cx - 3:.1f}" y="{cy - 3:.1f}" width="6" height="6"/>'
            if linked
            else ""
        )
        out.append(
            f'{head}{link}<ellipse class="sigma" cx="{x:.1f}" cy="{y:.1f}" rx="{sx:.1f}" ry="{sz:.1f}"/>'
            f'<circle class="mark" cx="{x:.1f}" cy="{y:.1f}" r="3.5"><title>{title}</title></circle></a>'
        )
    out.append("</svg>")
    return "\n".join(out)


@dataclass(frozen=True)
class _Marks:
    #: per marker, in pixels: the mark's x, y (a found position, or the corner of the square in
    #: its assigned slot), the ellipse's rx, ry, and the assigned slot's centre (NaN when unused)
    numbers: np.ndarray
    #: per marker: a misplaced item found on this face, joined to its assigned slot's centre
    linked: np.ndarray


def _mark_geometry(
    face: Face,
    markers: Sequence[dict[str, Any]],
    px: Any,
    box_px: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> _Marks:
    """Where each marker is drawn, all markers at once.

    ``box_px``: the face's slots' left, top, right, bottom in pixels. A found item: its position
    projected (``Face.project``) and its sigma along the face and in height (``Face.sigma``, at
    least 1 px). An item without a position: the ``k``-th such square in its assigned slot (``k`` in
    marker order) at ``x = left + 8 + 12 (k mod per_row)``, ``y = bottom - 12``, with
    ``per_row = max(1, floor((right - left - 12) / 12))``.
    """
    left, top, right, bottom = box_px
    n = len(markers)
    numbers = np.full((n, 6), np.nan)
    found = np.array([m["position_m"] is not None for m in markers], dtype=bool).reshape(n)
    slot = np.array(
        [-1 if m["slot_index"] is None else m["slot_index"] for m in markers], dtype=np.int64
    ).reshape(n)
    if found.any():
        rows = np.flatnonzero(found)
        numbers[rows, :2] = px(face.project(np.array([markers[k]["position_m"] for k in rows])))
        numbers[rows, 2:4] = np.maximum(
            face.sigma(np.array([markers[k]["sigma_m"] for k in rows])) * SCALE_PX_M, 1.0
        )
    empty = np.flatnonzero(~found)
    if len(empty):
        in_slot = slot[empty]
        order = np.argsort(in_slot, kind="stable")
        sorted_slots = in_slot[order]
        # rank within its slot: the place in the sorted run minus where that run starts
        starts = np.flatnonzero(np.r_[True, sorted_slots[1:] != sorted_slots[:-1]])
        rank = np.empty(len(empty), dtype=np.int64)
        rank[order] = np.arange(len(empty)) - np.repeat(starts, np.diff(np.r_[starts, len(empty)]))
        per_row = np.maximum(1, ((right[in_slot] - left[in_slot] - 12) // 12).astype(np.int64))
        numbers[empty, 0] = left[in_slot] + 8 + 12 * (rank % per_row)
        numbers[empty, 1] = bottom[in_slot] - 12
    misplaced = np.array([m["status"] == "misplaced" for m in markers], dtype=bool).reshape(n)
    linked = found & misplaced & (slot >= 0)
    if linked.any():
        numbers[linked, 4] = (left[slot[linked]] + right[slot[linked]]) / 2
        numbers[linked, 5] = (top[slot[linked]] + bottom[slot[linked]]) / 2
    return _Marks(numbers, linked)
