"""Fetch-location and inventory queries against a real server."""

from __future__ import annotations

import csv
import io
import math

import httpx
import pytest
from api_seed import seed


@pytest.fixture(scope="module")
def ids(server):  # type: ignore[no-untyped-def]
    return seed(server.db_url, prefix="LOC")


def test_fetch_by_item_id_gives_position_sigma_slot_pass_and_approach_face(server, ids):
    with server.client("read") as c:
        r = c.get(f"/v1/locations/{ids['IN']}")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["item_id"] == ids["IN"]
    assert body["position_m"] == [0.5, 0.5, 0.5] and body["sigma_m"] == [0.02, 0.02, 0.02]
    assert body["slot_id"] == ids["A"] and body["assigned_slot_id"] == ids["A"]
    assert (body["pass_id"], body["plugin"], body["observed_at"]) == (
        ids["pass"],
        "mrl",
        "2026-12-13T02:00:00Z",
    )
    assert body["misplaced"] is False and "orientation" not in body
    # Read from y = -1: the face an arm approaches is the box's -y face.
    assert body["approach_normal"] == pytest.approx([0.0, -1.0, 0.0])
    assert r.headers["x-request-id"]
    # fetch latency is what operators watch: its requests carry their route, not "unmatched"
    metrics = httpx.get(f"{server.base_url}/metrics").text
    assert (
        'shelfscan_http_request_duration_seconds_count{method="GET",route="/v1/locations/{key}"}' in metrics
    )


def test_fetch_by_epc_is_case_insensitive(server, ids):
    with server.client("read") as c:
        r = c.get("/v1/locations/locEout")
    assert r.status_code == 200, r.text
    assert r.json()["item_id"] == ids["OUT"] and r.json()["epc"] == "LOCEOUT"
    assert r.json()["slot_id"] == ids["B"] and r.json()["misplaced"] is True


def test_unknown_and_never_located_ids_are_404_with_the_reason(server, ids):
    with server.client("read") as c:
        unknown = c.get("/v1/locations/NO-SUCH-THING")
        never = c.get(f"/v1/locations/{ids['GONE']}")
    assert unknown.status_code == 404 and "no item with id 'NO-SUCH-THING'" in unknown.json()["detail"]
    assert never.status_code == 404 and "has not been located" in never.json()["detail"]


def test_batch_answers_in_order_and_lists_what_it_could_not_find(server, ids):
    with server.client("read") as c:
        r = c.post("/v1/locations/batch", json={"ids": [ids["OUT"], "nope", ids["IN"], ids["GONE"]]})
    assert r.status_code == 200, r.text
    body = r.json()
    assert [loc["item_id"] for loc in body["locations"]] == [ids["OUT"], ids["IN"]]
    assert [nf["id"] for nf in body["not_found"]] == ["nope", ids["GONE"]]
    assert all(nf["reason"] for nf in body["not_found"])


@pytest.mark.parametrize("payload, field", [({"ids": []}, "ids"), ({}, "ids"), ({"ids": "X"}, "ids")])
def test_bad_batch_is_422_naming_the_field(server, ids, payload, field):
    with server.client("read") as c:
        r = c.post("/v1/locations/batch", json=payload)
    assert r.status_code == 422 and field in r.json()["detail"]


def test_bare_epc_outside_the_layout_is_located_as_a_tag(server, ids):
    with server.client("read") as c:
        r = c.get(f"/v1/locations/{ids['unexpected']}")
    assert r.status_code == 200, r.text
    assert (
        r.json()["item_id"] is None
        and r.json()["position_m"] == [3.0, 0.5, 0.5]
        and r.json()["slot_id"] is None
    )


def test_misplaced_missing_unexpected_and_slot_contents(server, ids):
    with server.client("read") as c:
        misplaced = c.get("/v1/inventory/misplaced").json()
        missing = c.get("/v1/inventory/missing", params={"pass_id": ids["pass"]}).json()
        unexpected = c.get("/v1/inventory/unexpected", params={"pass_id": ids["pass"]}).json()
        slot = c.get(f"/v1/slots/{ids['A']}/items").json()
        no_slot = c.get("/v1/slots/NOPE/items")
    mine = [row for row in misplaced if row["item_id"].startswith("LOC-")]
    assert [row["item_id"] for row in mine] == [ids["OUT"]]  # EDGE is uncertain, not misplaced
    assert mine[0]["assigned_slot_id"] == ids["A"] and mine[0]["observed_slot_id"] == ids["B"]
    assert mine[0]["distance_m"] == pytest.approx(0.5) and mine[0]["confidence"] > 0.999
    # GONE's slot was covered and it went unread once: unread, missing only after a second such pass
    assert missing["missing"] == [] and missing["slots_scanned"] == 2 and missing["coverage_known"]
    assert missing["unread"] == [{"item_id": ids["GONE"], "assigned_slot_id": ids["B"], "unread_passes": 1}]
    assert [u["epc"] for u in unexpected["unexpected"]] == [ids["unexpected"]]
    assert sorted(slot["assigned_item_ids"]) == sorted([ids["IN"], ids["OUT"], ids["EDGE"]])
    assert [o["item_id"] for o in slot["observed"]] == [ids["IN"]]
    assert no_slot.status_code == 404 and "NOPE" in no_slot.json()["detail"]


def test_misplacement_report_in_json_csv_and_html(server, ids):
    with server.client("read") as c:
        as_json = c.get("/v1/reports/misplaced")
        as_csv = c.get("/v1/reports/misplaced", params={"format": "csv"})
        as_html = c.get("/v1/reports/misplaced", params={"format": "html"})
        bad = c.get("/v1/reports/misplaced", params={"format": "pdf"})
    rows = [r for r in as_json.json() if r["item_id"] == ids["OUT"]]
    assert set(rows[0]) == {
        "item_id",
        "assigned_slot_id",
        "observed_slot_id",
        "position_m",
        "distance_m",
        "confidence",
        "pass_id",
        "most_probable_slot_id",
        "slot_probabilities",
    }
    assert as_csv.headers["content-type"].startswith("text/csv")
    csv_rows = [r for r in csv.DictReader(io.StringIO(as_csv.text)) if r["item_id"] == ids["OUT"]]
    assert math.isclose(float(csv_rows[0]["distance_m"]), 0.5) and csv_rows[0]["observed_slot_id"] == ids["B"]
    assert as_html.headers["content-type"].startswith("text/html")
    assert "<svg" in as_html.text and ids["OUT"] in as_html.text and "<circle" in as_html.text
    assert bad.status_code == 422 and "format" in bad.json()["detail"]


def test_positions_lists_formats_fields(server, ids):
    with server.client("read") as c:
        rows = c.get("/v1/positions", params={"pass_id": ids["pass"]}).json()
    assert {r["item_id"] for r in rows} == {ids["IN"], ids["OUT"], ids["EDGE"]}
    assert all(
        set(r) >= {"item_id", "position_m", "sigma_m", "slot_id", "plugin", "pass_id", "observed_at"}
        for r in rows
    )
