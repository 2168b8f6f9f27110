"""The console's pure parts: rack faces and their projection, the SVG drawn from them, plot ticks,
and where the sign-in may send a browser back to."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shelfscan.api.routers.console import safe_next
from shelfscan.console import charts, elevation
from shelfscan.reports.render import to_csv


def two_faced_aisle(n_bays: int = 3, levels: int = 2) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Bays 1 m wide along +x; a face 0.9-1.4 m on +y and one mirrored on -y."""
    lo, hi, ids = [], [], []
    for side, (y0, y1) in ((+1, (0.9, 1.4)), (-1, (-1.4, -0.9))):
        for bay in range(n_bays):
            for level in range(levels):
                lo.append([bay, y0, 0.15 + 0.45 * level])
                hi.append([bay + 1.0, y1, 0.6 + 0.45 * level])
                ids.append(f"{'L' if side > 0 else 'R'}-B{bay + 1}-L{level + 1}")
    return np.array(lo), np.array(hi), ids


def test_an_aisle_splits_into_its_two_faces_each_seen_from_the_aisle():
    lo, hi, ids = two_faced_aisle()
    faces = elevation.rack_faces(lo, hi)
    assert len(faces) == 2
    plus, minus = faces
    assert {ids[i][0] for i in plus.rows} == {"L"} and {ids[i][0] for i in minus.rows} == {"R"}
    assert plus.right_xy == pytest.approx([1, 0]) and minus.right_xy == pytest.approx([-1, 0])
    # seen from the aisle the -y face runs right to left in map x: bay 1 is on the viewer's right
    b1, b3 = ids.index("R-B1-L1"), ids.index("R-B3-L1")
    assert minus.project(lo[[b1]])[0, 0] > minus.project(lo[[b3]])[0, 0]
    assert plus.project(np.array([[2.0, 1.0, 0.7]]))[0] == pytest.approx([2.0, 0.7])


def test_one_face_alone_is_seen_looking_along_plus_n():
    lo, hi, _ = two_faced_aisle()
    (face,) = elevation.rack_faces(lo[:6], hi[:6])
    assert face.right_xy == pytest.approx([1, 0]) and len(face.rows) == 6


@settings(max_examples=30, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-50, 50), st.floats(-50, 50))
def test_turning_and_moving_the_aisle_moves_its_drawing_rigidly(angle, dx, dy):
    lo, hi, _ = two_faced_aisle()
    c, s = np.cos(angle), np.sin(angle)
    turn = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    shift = np.array([dx, dy, 0.0])
    centres = (lo + hi) / 2
    before = elevation.rack_faces(lo, hi)
    moved_lo, moved_hi = lo @ turn.T + shift, hi @ turn.T + shift
    after = elevation.rack_faces(moved_lo, moved_hi)
    assert sorted(len(f.rows) for f in after) == sorted(len(f.rows) for f in before)
    for face in after:
        h = face.project((centres @ turn.T + shift)[face.rows])
        # within a face, distances between the drawn slots are those of the real ones
        ref = next(f for f in before if set(f.rows) == set(face.rows)).project(centres[face.rows])
        d_after = np.linalg.norm(h[:, None] - h[None], axis=-1)
        d_before = np.linalg.norm(ref[:, None] - ref[None], axis=-1)
        assert d_after == pytest.approx(d_before, abs=1e-6)


def _numbers(tag: str, *names: str) -> list[float]:
    return [float(re.search(rf'{n}="([-0-9.]+)"', tag).group(1)) for n in names]


def test_an_item_is_drawn_inside_the_slot_that_holds_it_and_linked_to_its_assigned_slot():
    lo, hi, ids = two_faced_aisle()
    faces = elevation.rack_faces(lo, hi)
    plus = faces[0]
    found, assigned = ids.index("L-B3-L2"), ids.index("L-B1-L1")
    rows = plus.rows.tolist()
    markers = [
        {
            "item_id": "X<1>",
            "status": "misplaced",
            "position_m": ((lo[found] + hi[found]) / 2).tolist(),
            "sigma_m": [0.05, 0.3, 0.1],
            "slot_index": rows.index(assigned),
            "note": "",
        },
        {
            "item_id": "Y",
            "status": "missing",
            "position_m": None,
            "sigma_m": None,
            "slot_index": rows.index(assigned),
            "note": "",
        },
    ]
    svg = elevation.face_svg(plus, ids, lo, hi, markers, item_href="/console/items/{item_id}")
    assert (
        "X<1>" not in svg and 'data-item-id="X&lt;1&gt;"' in svg and 'href="/console/items/X%3C1%3E"' in svg
    )
    rects = {
        m.group(1): m.group(0) for m in re.finditer(r'<rect class="slot" data-slot-id="([^"]+)"[^>]*>', svg)
    }
    x, y, w, h = _numbers(rects["L-B3-L2"], "x", "y", "width", "height")
    cx, cy = _numbers(re.search(r'<circle class="mark"[^>]*>', svg).group(0), "cx", "cy")
    assert x < cx < x + w and y < cy < y + h
    ax, ay, aw, ah = _numbers(rects["L-B1-L1"], "x", "y", "width", "height")
    x1, y1 = _numbers(re.search(r'<line class="assigned-link"[^>]*>', svg).group(0), "x1", "y1")
    assert (x1, y1) == pytest.approx((ax + aw / 2, ay + ah / 2), abs=0.1)
    # the ellipse is one sigma along the face (x) and in height (z); the depth sigma does not show
    rx, ry = _numbers(re.search(r"<ellipse[^>]*>", svg).group(0), "rx", "ry")
    assert (rx, ry) == pytest.approx((0.05 * elevation.SCALE_PX_M, 0.1 * elevation.SCALE_PX_M), abs=0.1)
    mx, my = _numbers(re.search(r'data-status="missing"><rect class="mark"[^>]*>', svg).group(0), "x", "y")
    assert ax < mx < ax + aw and ay < my < ay + ah


@given(st.floats(-1e4, 1e4), st.floats(1e-3, 1e4))
def test_ticks_cover_the_range_with_round_steps(lo, span):
    ticks = charts.nice_ticks(lo, lo + span)
    tolerance = 1e-9 * (abs(lo) + span)  # rounding of lo / step
    assert ticks[0] <= lo + tolerance and ticks[-1] >= lo + span - tolerance
    step = ticks[1] - ticks[0]
    mantissa = step / 10 ** np.floor(np.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-6
    assert len(ticks) <= 12


@pytest.mark.parametrize(
    "target, expected",
    [
        ("/console/items/ITEM-1", "/console/items/ITEM-1"),
        ("/console/night?status=misplaced", "/console/night?status=misplaced"),
        ("//evil.example/console/", "/console/aisles"),
        ("/\\evil.example", "/console/aisles"),
        ("https://evil.example/console/x", "/console/aisles"),
        ("/console/..\\x", "/console/aisles"),
        ("/v1/locations/X", "/console/aisles"),
        (None, "/console/aisles"),
    ],
)
def test_the_sign_in_sends_back_only_to_a_console_page(target, expected):
    assert safe_next(target) == expected


def test_the_csv_can_lead_with_each_rows_status():
    row = {
        "item_id": "I",
        "assigned_slot_id": "A",
        "observed_slot_id": None,
        "position_m": [1, 2, 3],
        "distance_m": 0.5,
        "confidence": 0.9,
        "pass_id": "P",
        "status": "misplaced",
    }
    plain = to_csv([row])
    assert plain.splitlines()[0].startswith("item_id,")
    with_status = to_csv([row], status_column=True).splitlines()
    assert with_status[0] == "status," + plain.splitlines()[0]
    assert with_status[1] == "misplaced," + plain.splitlines()[1]


def test_boxes_under_a_plan_view_are_placed_on_its_axes_and_widen_its_extent():
    path = charts.Series("antenna 1", np.array([0.0, 4.0]), np.array([0.0, 0.0]))
    box = charts.Box(1.0, 0.9, 2.0, 1.4, "slot-covered", "A01-B02-L1, A01-B02-L2: covered (1 of 2)")
    svg = charts.plot_svg(
        [path], x_label="x", y_label="y", lines=True, equal_aspect=True, aria_label="p", boxes=[box]
    )
    rect = re.search(
        r'<rect class="box slot-covered" x="([\d.]+)" y="([\d.]+)" width="([\d.]+)" height="([\d.]+)">', svg
    )
    assert rect is not None and "covered (1 of 2)" in svg
    x, y, w, h = map(float, rect.groups())
    # equal aspect: the 1.0 m by 0.5 m slot is twice as wide as it is tall, and sits right of the path's start
    assert w == pytest.approx(2 * h, rel=0.02)
    line = re.search(r'points="([\d.]+),([\d.]+) ([\d.]+),', svg)
    x0, y0, x1 = map(float, line.groups())
    assert x == pytest.approx(x0 + (x1 - x0) / 4, abs=0.2)  # x = 1 m of a 4 m path
    assert y + h < y0  # above the track in the drawing: y grows upward in map, downward in SVG
    without = charts.plot_svg([path], x_label="x", y_label="y", lines=True, equal_aspect=True, aria_label="p")
    assert '<rect class="box' not in without
