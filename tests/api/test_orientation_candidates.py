"""The fetch answer's orientation: given with its candidates when sure, only candidates when ambiguous,
and no approach face that the candidates do not agree on (a real server, both backends)."""

from __future__ import annotations

import numpy as np
import pytest
from orientation_seed import ON_SIDE, TURNED, UPRIGHT, seed


@pytest.fixture(scope="module")
def ids(server):  # type: ignore[no-untyped-def]
    return seed(server.db_url)


def _record(o, p):  # type: ignore[no-untyped-def]
    return {
        "quaternion_xyzw": list(o.quaternion_xyzw),
        "yaw_rad": o.yaw_rad,
        "up_axis": o.up_axis,
        "probability": p,
    }


def test_a_sure_orientation_comes_with_its_candidates(server, ids):
    with server.client("read") as c:
        body = c.get(f"/v1/locations/{ids['SURE']}").json()
    assert body["orientation"]["up_axis"] == "+z"
    assert body["orientation"]["quaternion_xyzw"] == pytest.approx([0.0, 0.0, 0.0, 1.0])
    got = body["orientation_candidates"]
    assert [c["up_axis"] for c in got] == ["+z", "-y"]
    assert [c["probability"] for c in got] == [0.99, 0.01]
    assert got[1]["quaternion_xyzw"] == pytest.approx(list(ON_SIDE.quaternion_xyzw))
    assert body["approach_normal"] == pytest.approx([0.0, -1.0, 0.0])


def test_an_ambiguous_orientation_has_no_record_and_no_face_the_candidates_disagree_on(server, ids):
    with server.client("read") as c:
        body = c.get(f"/v1/locations/{ids['AMBIG']}").json()
    assert "orientation" not in body
    assert body["position_m"] == [1.0, 0.5, 0.5]  # the box keeps its position
    got = body["orientation_candidates"]
    expected = [_record(UPRIGHT, 0.6), _record(TURNED, 0.4)]
    for g, e in zip(got, expected, strict=True):
        assert g["up_axis"] == e["up_axis"] and g["probability"] == e["probability"]
        assert np.allclose(g["quaternion_xyzw"], e["quaternion_xyzw"])
    # upright, the face toward the aisle is -y; turned 35 degrees it is another one
    assert "approach_normal" not in body or body["approach_normal"] is None


def test_ambiguous_candidates_that_agree_on_the_face_keep_the_approach_normal(server, ids):
    with server.client("read") as c:
        body = c.get(f"/v1/locations/{ids['SIDE']}").json()
    assert "orientation" not in body
    assert [c["up_axis"] for c in body["orientation_candidates"]] == ["+z", "-y"]
    assert body["approach_normal"] == pytest.approx([0.0, -1.0, 0.0])


def test_batch_and_single_answers_agree(server, ids):
    with server.client("read") as c:
        batch = c.post("/v1/locations/batch", json={"ids": list(ids.values())}).json()
        single = [c.get(f"/v1/locations/{i}").json() for i in ids.values()]
    assert batch["not_found"] == []
    for b, s in zip(batch["locations"], single, strict=True):
        assert b.get("orientation_candidates") == s.get("orientation_candidates")
        assert b.get("orientation") == s.get("orientation")
